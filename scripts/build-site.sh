#!/usr/bin/env bash
# Builds the publishable site into DIR: the browser app at its top (index.html, the Web Worker,
# pkg/) and the user guide under guide/ (mdBook). Every path in it is relative, so DIR works
# from any sub-path of a static host (https://host/panel-flutter/); the GitHub Pages workflow
# (.github/workflows/pages.yml) publishes it.
#   bash scripts/build-site.sh DIR             # the app and the guide (needs mdbook)
#   bash scripts/build-site.sh DIR --no-guide  # the app alone (what the browser test serves)
# Serve it locally with: python3 -m http.server -d DIR 8080, then open http://localhost:8080/
# Installs the wasm32 target and wasm-bindgen-cli 0.2.130 when they are missing; binaryen's
# wasm-opt shrinks the module when present (scripts/install-system-deps.sh --web); the guide
# needs mdbook (cargo install mdbook).
set -euo pipefail
if [ $# -lt 1 ] || [ "${1#-}" != "$1" ]; then
  echo "usage: $0 DIR [--no-guide]" >&2
  exit 2
fi
# DIR as the caller means it, before the script moves to the repository.
case $1 in
  /*) dir=$1 ;;
  *) dir=$(pwd)/$1 ;;
esac
cd "$(dirname "$0")/.."
# DIR is replaced whole: only an earlier site (it has the marker) or a new folder.
if [ -e "$dir" ] && ! [ -f "$dir/.nojekyll" ]; then
  echo "$0: $dir exists and is not a site this script built (no .nojekyll): choose another DIR or remove it" >&2
  exit 2
fi
guide=yes
case ${2:-} in
  "") ;;
  --no-guide) guide=no ;;
  *) echo "$0: unknown option '$2' (expected --no-guide)" >&2; exit 2 ;;
esac
if [ $guide = yes ] && ! command -v mdbook >/dev/null; then
  echo "$0: mdbook not found: install it (cargo install mdbook) or build without the guide (--no-guide)" >&2
  exit 2
fi
rustup target list --installed | grep -q wasm32-unknown-unknown || rustup target add wasm32-unknown-unknown
if ! wasm-bindgen --version 2>/dev/null | grep -q "0.2.130"; then
  cargo install wasm-bindgen-cli --version 0.2.130
fi
bash scripts/build-web.sh
# Into a fresh folder beside DIR, then moved into place: no half-built site is ever served.
mkdir -p "$(dirname "$dir")"
staging=$(mktemp -d "$(dirname "$dir")/.site.XXXXXX")
trap 'rm -rf "$staging"' EXIT
# mktemp makes it private; a static server may run as another user.
chmod 755 "$staging"
cp web/index.html web/study-worker.js "$staging/"
cp -r web/pkg "$staging/pkg"
if [ $guide = yes ]; then
  mdbook build docs --dest-dir "$(cd "$staging" && pwd)/guide"
fi
# GitHub Pages would otherwise run Jekyll over the files.
touch "$staging/.nojekyll"
rm -rf "$dir"
mv "$staging" "$dir"
trap - EXIT
echo "built the site in $dir ($(du -sh "$dir" | cut -f1)): serve it with python3 -m http.server -d $dir 8080"
