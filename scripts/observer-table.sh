#!/usr/bin/env bash
# lambda_max of LQR and FL with the exact state and with each observer and sensor layout of
# README "Observers" (noise-free sensors read at 10 kHz unless the row says otherwise).
# Prints one JSON line per scan: the configuration, lambda_max, the suppressed intervals and the
# wall time. About 30 minutes on 2 cores. Usage: bash scripts/observer-table.sh > table.jsonl
set -euo pipefail
cd "$(dirname "$0")/.."
bin=target/release/panel-flutter
[ -x "$bin" ] || cargo build --release
one="--sensor displacement:0.3,0.5"
two="--sensor displacement:0.3,0.5 --sensor displacement:0.7,0.5"
strain="--sensor strain:0,0.075,0.05,0.25"
noisy="--sensor displacement:0.3,0.5:0.001"
rows=(
  "exact state, continuous|"
  "exact state, 10 kHz|--sample-rate-hz 10000"
  "Kalman, 1 displacement|--sample-rate-hz 10000 --observer kalman $one"
  "Kalman, 2 displacements|--sample-rate-hz 10000 --observer kalman $two"
  "Kalman, 1 strain on the patch|--sample-rate-hz 10000 --observer kalman $strain"
  "EKF, 1 displacement|--sample-rate-hz 10000 --observer ekf $one"
  "EKF, 2 displacements|--sample-rate-hz 10000 --observer ekf $two"
  "EKF, 1 strain on the patch|--sample-rate-hz 10000 --observer ekf $strain"
  "EKF, 1 displacement, noise 0.001 w/h|--sample-rate-hz 10000 --observer ekf $noisy"
)
for controller in lqr fl; do
  for row in "${rows[@]}"; do
    label="${row%%|*}"
    flags="${row#*|}"
    start=$(date +%s.%N)
    # shellcheck disable=SC2086
    result=$("$bin" lambda-max --controller "$controller" $flags --json 2>/dev/null)
    end=$(date +%s.%N)
    python3 -c '
import json, sys
r = json.loads(sys.argv[1])
print(json.dumps({"controller": sys.argv[2], "state": sys.argv[3], "lambda_max": r.get("lambda_max"),
                  "intervals": r.get("intervals"), "wall_s": round(float(sys.argv[5]) - float(sys.argv[4]), 1)}))
' "$result" "$controller" "$label" "$start" "$end"
  done
done
