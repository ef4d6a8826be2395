#!/usr/bin/env bash
# Retakes the guide's screenshots of the desktop app (docs/screenshots/*.png) from the current
# build: each shot starts the app under Xvfb at 1280 x 800 on Mesa's lavapipe, waits, presses
# F12 (the app's own screenshot; xdotool, as there is no window manager) and closes it. Needs xvfb and xdotool
# (apt-get install xvfb xdotool) and a release build (cargo build --release).
#   bash scripts/app-screenshots.sh
set -euo pipefail
cd "$(dirname "$0")/.."
for tool in xvfb-run xdotool; do
  command -v $tool >/dev/null || { echo "$0: $tool not found: apt-get install xvfb xdotool" >&2; exit 2; }
done
bin=target/release/panel-flutter
[ -x $bin ] || { echo "$0: $bin missing: cargo build --release" >&2; exit 2; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# shot NAME SECONDS ARGS...: the app with ARGS, F12 after SECONDS, the PNG to docs/screenshots/NAME.
shot() {
  local name=$1 wait=$2
  shift 2
  (cd "$work" && rm -rf screenshots && xvfb-run -a -s "-screen 0 1280x800x24" bash -c '
      "$0" app --fresh "$@" >/dev/null 2>&1 & app=$!
      sleep '"$wait"'
      timeout 60 xdotool search --sync --name panel-flutter windowfocus --sync key F12 >/dev/null 2>&1 || true
      sleep 2
      kill $app; wait $app 2>/dev/null || true' "$OLDPWD/$bin" "$@")
  local png
  png=$(find "$work/screenshots" -name "*.png" 2>/dev/null | head -1 || true)
  [ -n "$png" ] || { echo "$0: no screenshot for $name (did the app start? try: $bin app --fresh $*)" >&2; exit 1; }
  mv "$png" "docs/screenshots/$name"
  echo "docs/screenshots/$name"
}
lambda900=(--set aero.lambda=900 --playback 0.2 --plot-window-tau 10)
# The README's picture: the default panel. The guide's controller shots are at the note's
# operating point in the note's basis, where LQR suppresses lambda = 900.
shot open-loop-lambda-900.png 14 "${lambda900[@]}"
lambda900=(--preset paper-note-basis "${lambda900[@]}")
shot lqr-lambda-900.png 9 "${lambda900[@]}" --set 'control.controller="lqr"' --set control.switch_on_tau=50
shot fl-lambda-900.png 9 "${lambda900[@]}" --set 'control.controller="fl"' --set control.switch_on_tau=50
shot presentation.png 14 "${lambda900[@]}" --presentation
shot app-observer.png 10 "${lambda900[@]}" --set 'control.controller="lqr"' --set control.switch_on_tau=50 \
  --sensor displacement:0.75,0.5:0.001 --sensor displacement:0.25,0.5:0.001 --observer ekf \
  --set control.sample_rate_hz=10000
