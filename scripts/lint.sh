#!/usr/bin/env bash
# What CI checks besides the tests: formatting, and clippy with warnings as errors on every
# crate and target natively and on the web crate for wasm32 (the browser build).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo fmt --all --check
# --release: the proc macros and build scripts (and the C libraries some of them build) are
# then the ones `cargo test --release` uses, compiled once instead of twice.
cargo clippy --release --workspace --all-targets -- -D warnings
rustup target list --installed | grep -q wasm32-unknown-unknown || rustup target add wasm32-unknown-unknown
cargo clippy -p panel-flutter-web --target wasm32-unknown-unknown -- -D warnings
echo "lint: fmt and clippy clean"
