#!/usr/bin/env bash
# End-to-end check of the Slurm recipe (scripts/slurm/) on a real single-node Slurm: installs
# Debian's slurm-wlm and munge (as root, or with sudo), starts munged, slurmctld and slurmd on
# this machine, submits a small lambda_max map as an array of 3 shards plus the merge job that
# depends on it (scripts/slurm/submit.sh), waits for the merge, and compares the merged study
# with the same study run unsharded: they must be equal number for number. Stops the daemons
# it started. Writes its files to target/slurm-test/. Exit 1 when a check fails.
#   bash scripts/slurm-test.sh
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
out=$root/target/slurm-test
start_s=$(date +%s)
if [ "$(id -u)" -eq 0 ]; then as_root=(); else as_root=(sudo); fi
# The daemons of an earlier run (as root) left files of theirs in it.
"${as_root[@]}" rm -rf "$out"
mkdir -p "$out"

if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
  "${as_root[@]}" apt-get update -q
  DEBIAN_FRONTEND=noninteractive "${as_root[@]}" apt-get install -y -q --no-install-recommends slurm-wlm munge
fi
cargo build --release
bin=$root/target/release/panel-flutter

host=$(hostname -s)
cpus=$(nproc)
memory_mb=$(awk '/MemTotal/ {print int($2 / 1024 * 0.9)}' /proc/meminfo)
conf=$out/slurm.conf
cat >"$conf" <<CONF
ClusterName=panel-flutter-test
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$out/state
SlurmdSpoolDir=$out/spool
SlurmctldPidFile=$out/slurmctld.pid
SlurmdPidFile=$out/slurmd.pid
SlurmctldLogFile=$out/slurmctld.log
SlurmdLogFile=$out/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
JobAcctGatherType=jobacct_gather/none
MpiDefault=none
ReturnToService=2
NodeName=$host CPUs=$cpus RealMemory=$memory_mb State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
mkdir -p "$out/state" "$out/spool"
export SLURM_CONF=$conf

started=()
cleanup() {
  for pidfile in "${started[@]}"; do
    [ -f "$pidfile" ] && "${as_root[@]}" kill "$(cat "$pidfile")" 2>/dev/null || true
  done
}
trap cleanup EXIT
# munged: the key Debian's package made, else a new one.
if ! pgrep -x munged >/dev/null; then
  [ -f /etc/munge/munge.key ] || "${as_root[@]}" mungekey --create
  "${as_root[@]}" mkdir -p /run/munge
  "${as_root[@]}" chown munge:munge /run/munge 2>/dev/null || true
  if [ "$(id -u)" -eq 0 ]; then
    runuser -u munge -- munged 2>/dev/null || munged --force
  else
    sudo -u munge munged 2>/dev/null || sudo munged --force
  fi
  started+=(/run/munge/munged.pid)
fi
"${as_root[@]}" env SLURM_CONF="$conf" slurmctld
started+=("$out/slurmctld.pid")
"${as_root[@]}" env SLURM_CONF="$conf" slurmd
started+=("$out/slurmd.pid")
for _ in $(seq 60); do
  sinfo -h -o %t 2>/dev/null | grep -q idle && break
  sleep 1
done
if ! sinfo -h -o %t | grep -q idle; then
  echo "slurm-test: the node did not come up:" >&2
  sinfo >&2 || true
  tail -20 "$out/slurmctld.log" "$out/slurmd.log" >&2 || true
  exit 1
fi
echo "slurm-test: $(sinfo -V) up on $host ($cpus CPUs)"

# A 2 x 2 map (4 cells) in 3 shards: shard 0 gets two cells, 1 and 2 one each.
study=(--view map --v-max 100,200 --t0-ratio 0,0.5)
submitted_s=$(date +%s)
PANEL_FLUTTER=$bin bash scripts/slurm/submit.sh 3 "$out/run" "${study[@]}" | tee "$out/submit.log"
merge_job=$(sed -n 's/.*merge job \([0-9]*\).*/\1/p' "$out/submit.log")
for _ in $(seq 600); do
  state=$(scontrol show job "$merge_job" 2>/dev/null | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p')
  case $state in
    COMPLETED) break ;;
    FAILED | CANCELLED | TIMEOUT | NODE_FAIL | OUT_OF_MEMORY)
      # CANCELLED: an array task failed and the merge's dependency can never be met.
      echo "slurm-test: merge job $merge_job $state; the tasks' logs:" >&2
      cat "$out"/run/pf-*.log >&2 || true
      exit 1
      ;;
  esac
  sleep 1
done
if [ "${state:-}" != COMPLETED ]; then
  echo "slurm-test: merge job $merge_job still ${state:-unknown} after 10 min" >&2
  squeue >&2 || true
  exit 1
fi
cluster_s=$(($(date +%s) - submitted_s))
local_start=$(date +%s)
"$bin" study run "${study[@]}" --out "$out/unsharded.json"
local_s=$(($(date +%s) - local_start))
if ! cmp -s "$out/run/study.json" "$out/unsharded.json"; then
  echo "slurm-test: the merged study differs from the unsharded run:" >&2
  diff "$out/run/study.json" "$out/unsharded.json" | head -20 >&2
  exit 1
fi
# Resubmitting a complete shard does nothing.
"$bin" study run "${study[@]}" --shard 1/3 --out "$out/run/part-1.json" 2>&1 | tee "$out/resubmit.log"
grep -q "already complete" "$out/resubmit.log"
echo "slurm-test: passed: 3 array tasks and the merge in ${cluster_s} s (the unsharded run: ${local_s} s); merged == unsharded byte for byte; total $(($(date +%s) - start_s)) s"
