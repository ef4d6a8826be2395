#!/usr/bin/env bash
# The browser build, tested in headless Chromium: builds the site (scripts/build-site.sh, the
# app alone), serves it on localhost under the sub-path /panel-flutter/ (where a static host
# such as GitHub Pages puts it), opens a share link and checks that
#   1. the state from the link reached the app (the page title and the body's data-* hook),
#      and the link's bad parameter raised a notice;
#   2. the canvas is drawn: a screenshot is not blank (many colours, the plot and panel areas
#      not one flat colour);
#   3. the first frame comes within WEB_FIRST_FRAME_LIMIT_MS of the page starting to load
#      (wall clock, measured by the page: performance.now() at the first live frame);
#   4. the LQR lambda_max readout, searched in a Web Worker, arrives and agrees within the
#      search's 1 % bisection tolerance with the same search run natively (the command line's
#      scan on the app's grid: 5 % of lambda_cr);
#   5. an explorer view opened by a link (?view=loci) runs its study in a Web Worker, reports
#      progress and finds the same first unstable open-loop lambda as the command line;
#   6. ?lesson=2 opens the built-in lesson's second step: the page title names it, the state
#      hook holds its lambda, and the canvas is drawn;
#   7. S there (the browser's key for the app's screenshot: F12 is its developer tools')
#      makes the page download a PNG (the log line of the download hook: size and type).
# The browser runs on wall-clock time, driven over the DevTools protocol (scripts/web-drive.py).
# Installs what it needs when missing: chromium and binaryen (scripts/install-system-deps.sh
# --web); the site script adds the wasm32 target and wasm-bindgen-cli. Fails (exit 1) when a check fails.
# Writes the screenshot to target/web-test/chromium.png.
set -euo pipefail
cd "$(dirname "$0")/.."
limit_ms=${WEB_FIRST_FRAME_LIMIT_MS:-3000}
out=target/web-test
# Logs of an earlier run would satisfy the waits below before the browser writes anything.
rm -rf "$out"
mkdir -p "$out"

bash scripts/install-system-deps.sh --web
bash scripts/build-site.sh "$out/site/panel-flutter" --no-guide

port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
python3 -m http.server --bind 127.0.0.1 -d "$out/site" "$port" >"$out/server.log" 2>&1 &
server=$!
cleanup() {
  kill "$server" 2>/dev/null || true
}
trap cleanup EXIT
for _ in $(seq 50); do
  python3 -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:$port/panel-flutter/index.html')" 2>/dev/null && break
  sleep 0.1
done

site="http://127.0.0.1:$port/panel-flutter"
url="$site/index.html?lambda=500&controller=lqr&zeta=abc"
# Wall-clock runs driven over the DevTools protocol (scripts/web-drive.py); virtual time is not
# used because it ran out before the wasm had compiled on a slow machine.
# 1-3. The share link: the page logs its first live frame, then the state is read back from the
# DOM; the page logs the LQR lambda_max readout, then the screenshot is taken.
python3 scripts/web-drive.py "$url" --timeout 400 --log "$out/chromium-start.log" --state "$out/state.json" \
  --until "panel-flutter first frame" --until "panel-flutter lambda_max lqr" --screenshot "$out/chromium.png" || true
# 5. An explorer view opened by the link: its job runs in a Web Worker and reports back.
python3 scripts/web-drive.py "$site/index.html?view=loci" --timeout 400 \
  --log "$out/chromium-view.log" --until "panel-flutter view loci" || true
# 6. The lesson, from the sub-path's bare address (`?lesson=2`, no index.html).
# 7. S there: the app's screenshot goes to the page's download hook as a PNG.
python3 scripts/web-drive.py "$site/?lesson=2" --timeout 400 --log "$out/chromium-lesson.log" \
  --state "$out/state-lesson.json" --until "panel-flutter first frame" --press s \
  --until "panel-flutter downloaded panel-flutter.png" \
  --screenshot "$out/chromium-lesson.png" || true

# The same readout natively: the first interval of the scan on the app's grid.
[ -x target/release/panel-flutter ] || cargo build --release
lambda_cr=$(target/release/panel-flutter analyze --json | python3 -c 'import json, sys; print(json.load(sys.stdin)["lambda_cr"])')
resolution=$(python3 -c "print(0.05 * $lambda_cr)")
native=$(target/release/panel-flutter lambda-max --controller lqr --resolution "$resolution" --tolerance 0.01 --json 2>/dev/null \
  | python3 -c 'import json, sys; print(json.load(sys.stdin)["lambda_max"])')

# The same loci natively (the app's default grid, 0:1200:5).
target/release/panel-flutter render --view loci --out "$out/loci.png" --csv "$out/loci.csv" 2>/dev/null

python3 - "$out" "$limit_ms" "$native" <<'EOF'
import json, re, struct, sys, zlib

out, limit_ms, native = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
failures = []

try:
    state = json.load(open(f"{out}/state.json", encoding="utf-8"))
except (OSError, ValueError):
    state = {}
title, attrs = state.get("title", ""), state.get("data", {})
print(f"title: {title!r}; hook: {attrs}")
if title != "panel-flutter - lambda 500 - LQR":
    failures.append(f"the page title is {title!r}, not the link's state")
if attrs.get("lambda") != "500" or attrs.get("controller") != "lqr":
    failures.append(f"the app's state {attrs} is not the link's lambda=500, controller=lqr")
if attrs.get("linkNotices") != "1":
    failures.append("the bad parameter zeta=abc raised no notice")


def png_pixels(path):
    data = open(path, "rb").read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("not a PNG")
    pos, idat, header = 8, b"", None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind, chunk = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + length]
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", chunk)
        elif kind == b"IDAT":
            idat += chunk
        pos += 12 + length
    width, height, depth, colour = header[:4]
    if depth != 8 or colour not in (2, 6):
        raise ValueError(f"unsupported PNG (depth {depth}, colour type {colour})")
    bpp = 3 if colour == 2 else 4
    raw, stride = zlib.decompress(idat), width * bpp
    rows, prev = [], bytearray(stride)
    for y in range(height):
        kind, line = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1 : (y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - bpp] if i >= bpp else 0
            b = prev[i]
            c = prev[i - bpp] if i >= bpp else 0
            if kind == 1:
                line[i] = (line[i] + a) & 255
            elif kind == 2:
                line[i] = (line[i] + b) & 255
            elif kind == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif kind == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(bytes(line))
        prev = line
    return width, height, bpp, rows


def check_drawn(name):
    try:
        width, height, bpp, rows = png_pixels(f"{out}/{name}")
        colours, counts = set(), {}
        for row in rows[::4]:
            for x in range(0, width * bpp, 4 * bpp):
                px = row[x : x + 3]
                colours.add(px)
                counts[px] = counts.get(px, 0) + 1
        sampled = sum(counts.values())
        flat = max(counts.values()) / sampled
        print(f"{name} {width} x {height}: {len(colours)} colours in {sampled} samples, the commonest {100 * flat:.1f} %")
        if len(colours) < 200 or flat > 0.9:
            failures.append(f"{name} is blank or nearly so: the canvas was not drawn")
    except (OSError, ValueError, TypeError) as e:
        failures.append(f"no usable screenshot {name}: {e}")


check_drawn("chromium.png")

# 6. The lesson's step 2 from ?lesson=2 under the sub-path.
try:
    lesson = json.load(open(f"{out}/state-lesson.json", encoding="utf-8"))
except (OSError, ValueError):
    lesson = {}
print(f"lesson: title {lesson.get('title', '')!r}; hook: {lesson.get('data', {})}")
if lesson.get("title") != "panel-flutter - lesson 2 - Flutter onset":
    failures.append(f"?lesson=2: the page title is {lesson.get('title')!r}, not the lesson's step 2")
if lesson.get("data", {}).get("lambda") != "300":
    failures.append(f"?lesson=2: the app's state {lesson.get('data')} is not step 2's lambda = 300")
check_drawn("chromium-lesson.png")

# 7. The screenshot (S): a PNG handed to the download hook.
log = open(f"{out}/chromium-lesson.log", encoding="utf-8", errors="replace").read()
m = re.search(r"panel-flutter downloaded panel-flutter.png \((\d+) bytes, ([^)]*)\)", log)
if m:
    size, kind = int(m.group(1)), m.group(2)
    print(f"screenshot (S): {size} bytes, {kind}")
    if kind != "image/png" or size < 10000:
        failures.append(f"the screenshot (S) is {size} bytes of {kind}, not a PNG of the window")
else:
    failures.append("S gave no PNG download")

log = open(f"{out}/chromium-start.log", encoding="utf-8", errors="replace").read()
m = re.search(r"panel-flutter first frame at (\d+) ms", log)
if m:
    ms = float(m.group(1))
    print(f"first frame {ms:.0f} ms after the page started loading (limit {limit_ms:.0f} ms)")
    if ms > limit_ms:
        failures.append(f"the first frame took {ms:.0f} ms, over {limit_ms:.0f} ms")
else:
    failures.append("the page never logged its first frame")

m = re.search(r"panel-flutter lambda_max lqr = ([0-9.eE+-]+)", log)
if m:
    web = float(m.group(1))
    print(f"lambda_max (LQR) from the Web Worker {web:.1f}, natively {native:.1f}")
    if abs(web - native) > 0.01 * native:
        failures.append(f"lambda_max in the browser {web:.1f} differs from the native {native:.1f} by more than 1 %")
else:
    failures.append("the LQR lambda_max readout never arrived from the Web Worker")

rows = [l.split(",") for l in open(f"{out}/loci.csv") if not l.startswith("#")][1:]
unstable = sorted(float(r[4]) for r in rows if r[0] == "open loop" and float(r[5]) > 1e-9)
native_unstable = unstable[0] if unstable else None
log = open(f"{out}/chromium-view.log", encoding="utf-8", errors="replace").read()
m = re.search(r"panel-flutter view loci = first unstable open loop at ([0-9.]+|none) after (\d+) progress reports", log)
if m:
    print(f"root loci from the Web Worker: first unstable at {m.group(1)} after {m.group(2)} progress reports, natively {native_unstable}")
    if m.group(1) == "none" or float(m.group(1)) != native_unstable:
        failures.append(f"the browser's loci ({m.group(1)}) differ from the native ones ({native_unstable})")
    if int(m.group(2)) == 0:
        failures.append("the loci job reported no progress")
else:
    failures.append("the loci view opened by ?view=loci never reported its job")

if failures:
    print("web test FAILED:\n  " + "\n  ".join(failures))
    sys.exit(1)
print("web test passed")
EOF
