#!/usr/bin/env bash
# Builds the app for the browser into web/pkg (serve web/ with any static server, then open
# index.html). Needs the wasm32 target and wasm-bindgen-cli of the version in Cargo.lock:
#   rustup target add wasm32-unknown-unknown
#   cargo install wasm-bindgen-cli --version 0.2.130
# and, to shrink the module, wasm-opt (Debian: binaryen; scripts/install-system-deps.sh --web).
# Uses the `web` profile of Cargo.toml (no debug info, size-optimised, LTO).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build -p panel-flutter-web --profile web --target wasm32-unknown-unknown
module=target/wasm32-unknown-unknown/web/panel_flutter_web.wasm
if command -v wasm-opt >/dev/null; then
  # Before wasm-bindgen, not after: Debian's binaryen 108 breaks the externref table that
  # wasm-bindgen adds ("WebAssembly.Table.set(): Argument 1 is invalid for table").
  # --flatten --rereloop first (the control flow rebuilt before the size passes), then -Oz twice
  # as measured (with --converge the second is probably redundant): 0.5 % smaller gzipped, about
  # 10 s more. --converge repeats the passes until the module stops shrinking:
  # 0.2 % smaller, about a minute more.
  wasm-opt --flatten --rereloop -Oz -Oz --converge --enable-bulk-memory --enable-nontrapping-float-to-int --enable-sign-ext \
    --enable-mutable-globals --enable-reference-types --enable-multivalue --enable-simd \
    --strip-debug --strip-producers -o "$module.opt" "$module"
  module="$module.opt"
else
  echo "note: wasm-opt not found (Debian package binaryen): the module is not shrunk further"
fi
wasm-bindgen --target web --no-typescript --remove-name-section --remove-producers-section \
  --out-name panel_flutter_web --out-dir web/pkg "$module"
wasm=web/pkg/panel_flutter_web_bg.wasm
raw=$(stat -c %s "$wasm")
gz=$(gzip -9 -c "$wasm" | wc -c)
echo "built web/pkg: wasm $((raw / 1024)) KiB, $((gz / 1024)) KiB gzipped"
echo "serve it with e.g.: python3 -m http.server -d web 8080"
