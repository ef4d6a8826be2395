#!/usr/bin/env bash
# System packages for headless rendering and the app's tests on a fresh Debian machine:
# Mesa's software Vulkan (lavapipe) and GL (llvmpipe), the loaders, and X11/Wayland client
# libraries for winit. With --web also what the browser build and its test need: Chromium
# (headless) and binaryen (wasm-opt). Safe to run twice; needs root (or sudo).
set -euo pipefail
packages=(mesa-vulkan-drivers libvulkan1 libegl1 libegl-mesa0 libgl1-mesa-dri libx11-6 libxcursor1 libxrandr2 libxi6 libxkbcommon0 libxkbcommon-x11-0 libwayland-client0 libwayland-egl1)
if [ "${1:-}" = "--web" ]; then
  packages+=(chromium binaryen python3)
fi
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "system packages: all present"
  exit 0
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
echo "system packages: installed ${missing[*]}"
