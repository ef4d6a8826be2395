#!/usr/bin/env bash
# Regenerates assets/fonts/: egui's default proportional font (Ubuntu Light) cut down to the
# characters the app can show, for every egui surface (crates/render/src/fonts.rs).
# egui's fonts were 675 KB of the browser module (320 KB gzipped); the app's text is ASCII, and
# egui itself draws a few symbols (the ellipsis, its minus sign). The
# app shows no monospaced text, so egui's Hack is left out, and no brand logos, so egui's icon
# font is too. The TrueType hinting is dropped (two thirds of the subset): egui's rasteriser
# (skrifa) then uses its automatic hinter. The test `the_subset_fonts_cover_the_apps_text`
# (crates/app) fails when a string in the app needs a character outside these ranges.
# Needs fontTools (pip install fonttools); run from anywhere:
#   bash scripts/subset-fonts.sh
set -euo pipefail
cd "$(dirname "$0")/.."
command -v pyftsubset >/dev/null || { echo "$0: pyftsubset not found: pip install fonttools" >&2; exit 2; }
# The fonts of the epaint in Cargo.lock, from crates.io (through a throw-away manifest: the
# build itself no longer depends on epaint_default_fonts).
version=$(grep -A1 '^name = "epaint"$' Cargo.lock | sed -n 's/^version = "\(.*\)"/\1/p')
[ -n "$version" ] || { echo "$0: no epaint in Cargo.lock" >&2; exit 2; }
fetch=$(mktemp -d)
trap 'rm -rf "$fetch"' EXIT
mkdir "$fetch/src" && touch "$fetch/src/lib.rs"
printf '[package]\nname = "fonts"\nversion = "0.0.0"\nedition = "2021"\n[dependencies]\nepaint_default_fonts = "=%s"\n' "$version" >"$fetch/Cargo.toml"
cargo fetch --quiet --manifest-path "$fetch/Cargo.toml"
src=$(ls -d "${CARGO_HOME:-$HOME/.cargo}"/registry/src/*/epaint_default_fonts-"$version"/fonts | head -1)
# Basic Latin, Latin-1, general punctuation (the ellipsis of cut text), arrows, egui's minus
# sign (negative numbers in drag values), miscellaneous technical symbols and geometric
# shapes, as far as Ubuntu Light has them. Greek and the mathematical operators would cost
# 6 KB gzipped more.
ranges="U+0020-007E,U+00A0-00FF,U+2000-206F,U+2190-21FF,U+2212,U+2300-23FF,U+25A0-25FF"
mkdir -p assets/fonts
pyftsubset "$src/Ubuntu-Light.ttf" --unicodes="$ranges" --layout-features='kern,liga' \
  --no-hinting --desubroutinize --output-file=assets/fonts/Ubuntu-Light-subset.ttf
# The Ubuntu Font Licence travels with the font.
cp "$src/UFL.txt" assets/fonts/UFL.txt
ls -l assets/fonts
