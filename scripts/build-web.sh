#!/usr/bin/env bash
# Builds the app for the browser into web/pkg (serve web/ with any static server, then open
# index.html). Needs the wasm32 target and wasm-bindgen-cli of the version in Cargo.lock:
#   rustup target add wasm32-unknown-unknown
#   cargo install wasm-bindgen-cli --version 0.2.130
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build -p panel-flutter-web --release --target wasm32-unknown-unknown
wasm-bindgen --target web --no-typescript --out-dir web/pkg target/wasm32-unknown-unknown/release/panel_flutter_web.wasm
echo "built web/pkg; serve it with e.g.: python3 -m http.server -d web 8080"
