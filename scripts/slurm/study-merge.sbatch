#!/usr/bin/env bash
#SBATCH --job-name=pf-merge
#SBATCH --cpus-per-task=1
#SBATCH --output=pf-merge-%j.log
# Merges the parts of a study once every array task has succeeded (submitted by
# scripts/slurm/submit.sh with --dependency=afterok:ARRAY_JOB):
#   sbatch study-merge.sbatch OUT_DIR N PANEL_FLUTTER
# Writes OUT_DIR/study.json, the file an unsharded `study run` writes.
set -euo pipefail
out_dir=$1
shards=$2
bin=$3
parts=()
for ((k = 0; k < shards; k++)); do
  parts+=("$out_dir/part-$k.json")
done
exec "$bin" study merge "${parts[@]}" --out "$out_dir/study.json"
