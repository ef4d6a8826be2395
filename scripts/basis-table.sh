#!/usr/bin/env bash
# The table of README "The closed-loop answers in a converged basis": for each modal basis, the
# default case's lambda_cr, where the linear open loop is unstable (a 0:1500:5 sweep), where
# the linearised FL loop is stable (`model --json`, fl.stable_intervals) and, unless
# --linear-only, the nonlinear scans the table lists: LQR's lambda_max (on the default 1 % of
# lambda_cr grid, or the readout's 5 % grid with 1 % bisection where the row says 5) and FL's
# suppressible intervals.
# Prints one JSON line per basis. The linear columns take about 1 minute, the scans about
# 50 minutes on 2 cores. Usage: bash scripts/basis-table.sh [--linear-only] > basis.jsonl
set -euo pipefail
cd "$(dirname "$0")/.."
linear_only=false
[ "${1:-}" = "--linear-only" ] && linear_only=true
bin=target/release/panel-flutter
[ -x "$bin" ] || cargo build --release
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
# selection, count, LQR grid (1 or 5 % of lambda_cr, - = no scan), FL scan (1 or -).
rows=(
  "streamwise 4 - -"
  "streamwise 6 1 1"
  "streamwise 8 1 1"
  "streamwise 10 - -"
  "streamwise 12 - 1"
  "coalescence 8 1 -"
  "coalescence 10 5 1"
  "coalescence 12 5 -"
  "coalescence 16 5 -"
  "coalescence 20 5 -"
  "coalescence 24 5 -"
  "lowest 20 - -"
  "lowest 24 - -"
  "lowest 32 - -"
)
for row in "${rows[@]}"; do
  read -r selection count lqr_grid fl_scan <<<"$row"
  basis=(--set "modes.selection=\"$selection\"" --set "modes.count=$count")
  "$bin" analyze "${basis[@]}" --json --sweep-lambda 0:1500:5 --csv "$scratch/loci.csv" \
    >"$scratch/analyze.json" 2>/dev/null
  "$bin" model "${basis[@]}" --json >"$scratch/model.json" 2>/dev/null
  echo null >"$scratch/lqr.json"
  echo null >"$scratch/fl.json"
  if ! $linear_only; then
    if [ "$lqr_grid" = 5 ]; then
      resolution=$(python3 -c 'import json, sys; print(0.05 * json.load(open(sys.argv[1]))["lambda_cr"])' "$scratch/analyze.json")
      "$bin" lambda-max "${basis[@]}" --controller lqr --resolution "$resolution" --tolerance 0.01 --json \
        >"$scratch/lqr.json" 2>/dev/null
    elif [ "$lqr_grid" = 1 ]; then
      "$bin" lambda-max "${basis[@]}" --controller lqr --json >"$scratch/lqr.json" 2>/dev/null
    fi
    if [ "$fl_scan" = 1 ]; then
      "$bin" lambda-max "${basis[@]}" --controller fl --json >"$scratch/fl.json" 2>/dev/null
    fi
  fi
  python3 - "$scratch" "$selection" "$count" "$lqr_grid" <<'EOF'
import csv, json, sys

scratch, selection, count, lqr_grid = sys.argv[1:]
analysis = json.load(open(f"{scratch}/analyze.json"))
model = json.load(open(f"{scratch}/model.json"))
lqr, fl = json.load(open(f"{scratch}/lqr.json")), json.load(open(f"{scratch}/fl.json"))
growth = {}
with open(f"{scratch}/loci.csv") as f:
    for r in csv.DictReader(l for l in f if not l.startswith("#")):
        lam = float(r["lambda"])
        growth[lam] = max(growth.get(lam, float("-inf")), float(r["re_over_omega0"]))
unstable, start, previous = [], None, None
for lam in sorted(growth):
    if growth[lam] > 1e-6 and start is None:
        start = lam
    if growth[lam] <= 1e-6 and start is not None:
        unstable.append([start, previous])
        start = None
    previous = lam
if start is not None:
    unstable.append([start, previous])
print(json.dumps({
    "basis": f"{count} {selection}",
    "lambda_cr": analysis["lambda_cr"],
    "open_loop_unstable_grid_5": unstable,
    "fl_linear_stable": model["fl"]["stable_intervals"],
    "fl_suppressed": fl and fl["intervals"],
    "lqr_lambda_max": lqr and lqr["lambda_max"],
    "lqr_grid_percent_of_lambda_cr": None if lqr is None else int(lqr_grid),
}))
EOF
done
