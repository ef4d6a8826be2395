# Builds the site (the browser app and the user guide, scripts/build-site.sh) and publishes it
# on GitHub Pages, at https://OWNER.github.io/REPO/ (a sub-path: every path in the site is
# relative). Enable it once under Settings > Pages > Source: GitHub Actions.
name: pages

on:
  push:
    branches: [main]
  workflow_dispatch:

permissions:
  contents: read
  pages: write
  id-token: write

concurrency:
  group: pages
  cancel-in-progress: true

jobs:
  build:
    runs-on: ubuntu-24.04
    steps:
      - uses: actions/checkout@v4
      - uses: dtolnay/rust-toolchain@stable
        with:
          targets: wasm32-unknown-unknown
      - uses: Swatinem/rust-cache@v2
      - name: Tools
        run: |
          sudo apt-get update
          sudo apt-get install -y binaryen
          cargo install wasm-bindgen-cli --version 0.2.130 --locked
          cargo install mdbook --version 0.5.4 --locked
      - name: Site
        run: bash scripts/build-site.sh _site
      - uses: actions/upload-pages-artifact@v3
        with:
          path: _site

  deploy:
    needs: build
    runs-on: ubuntu-24.04
    environment:
      name: github-pages
      url: ${{ steps.deployment.outputs.page_url }}
    steps:
      - id: deployment
        uses: actions/deploy-pages@v4
