#!/usr/bin/env bash
# Submits a panel-flutter study to Slurm as an array of N shards and a merge job that runs when
# they have all succeeded:
#   bash scripts/slurm/submit.sh N OUT_DIR STUDY_FLAGS...
# e.g. bash scripts/slurm/submit.sh 16 runs/map --view map --set modes.count=24
# OUT_DIR must be on a file system every node sees. Extra sbatch options (partition, account,
# time limit) go in SBATCH_* environment variables, e.g. SBATCH_PARTITION=short.
# PANEL_FLUTTER names the binary (default: panel-flutter on PATH, else target/release/).
# Prints the two job ids; the result is OUT_DIR/study.json (draw it with
# `panel-flutter render --from OUT_DIR/study.json --out map.png`). A failed shard cancels the
# merge: resubmit it (sbatch --array=K scripts/slurm/study-array.sbatch OUT_DIR N BINARY; it
# resumes its part), then the merge (sbatch scripts/slurm/study-merge.sbatch OUT_DIR N BINARY).
set -euo pipefail
if [ $# -lt 3 ]; then
  echo "usage: $0 N OUT_DIR STUDY_FLAGS... (e.g. $0 8 runs/map --view map)" >&2
  exit 2
fi
shards=$1
out_dir=$2
shift 2
if ! [[ $shards =~ ^[1-9][0-9]*$ ]]; then
  echo "$0: N = '$shards': expected a whole number >= 1" >&2
  exit 2
fi
here=$(cd "$(dirname "$0")" && pwd)
bin=${PANEL_FLUTTER:-$(command -v panel-flutter || echo "$here/../../target/release/panel-flutter")}
if ! [ -x "$bin" ]; then
  echo "$0: no panel-flutter binary at '$bin': build it (cargo build --release) or set PANEL_FLUTTER" >&2
  exit 2
fi
bin=$(cd "$(dirname "$bin")" && pwd)/$(basename "$bin")
mkdir -p "$out_dir"
out_dir=$(cd "$out_dir" && pwd)
# A bad flag fails here, before anything is queued.
"$bin" study run "$@" --shard "0/$shards" --dry-run --count-only >/dev/null
printf '%s\n' "$@" >"$out_dir/study-args"
array=$(sbatch --parsable --chdir="$out_dir" --array="0-$((shards - 1))" \
  "$here/study-array.sbatch" "$out_dir" "$shards" "$bin")
# --kill-on-invalid-dep: a failed shard cancels the merge instead of leaving it pending.
merge=$(sbatch --parsable --chdir="$out_dir" --dependency="afterok:${array%%;*}" --kill-on-invalid-dep=yes \
  "$here/study-merge.sbatch" "$out_dir" "$shards" "$bin")
echo "array job ${array%%;*} ($shards shards), merge job ${merge%%;*}: $out_dir/study.json"
