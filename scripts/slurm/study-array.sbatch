#!/usr/bin/env bash
#SBATCH --job-name=pf-study
#SBATCH --cpus-per-task=1
#SBATCH --output=pf-study-%A_%a.log
# One shard of a panel-flutter study per array task. Submitted by scripts/slurm/submit.sh as
#   sbatch --array=0-(N-1) study-array.sbatch OUT_DIR N PANEL_FLUTTER
# The study's flags are in OUT_DIR/study-args, one per line (so that commas and spaces in them
# survive). Shard K writes OUT_DIR/part-K.json, checkpointed after every unit: a task that is
# requeued or resubmitted resumes it, and one whose part is complete does nothing.
set -euo pipefail
out_dir=$1
shards=$2
bin=$3
shard=${SLURM_ARRAY_TASK_ID:?not an array task: submit with --array=0-$((shards - 1))}
mapfile -t study_args <"$out_dir/study-args"
exec "$bin" study run "${study_args[@]}" --shard "$shard/$shards" --out "$out_dir/part-$shard.json"
