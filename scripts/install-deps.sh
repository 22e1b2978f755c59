#!/usr/bin/env bash
# Installs the Debian packages hyperskin needs to build and test. Installs only what is missing.
set -euo pipefail
packages=(cmake g++ make pkg-config libeigen3-dev libcli11-dev nlohmann-json3-dev libgtest-dev coinor-libclp-dev
  libtinygltf-dev libassimp-dev libzstd-dev zlib1g-dev)
# The Python module, for Debian's own Python (also Blender's), and its tests.
packages+=(python3-dev pybind11-dev python3-numpy python3-pytest)
# The tests: Blender makes scene files with its own exporters and plays back our glTF exports; script(1) (bsdutils)
# gives the CLI a terminal.
packages+=(blender bsdutils)
# scripts/fuzz.sh: clang with its libFuzzer/sanitizer runtimes and its OpenMP runtime.
packages+=(clang-14 libclang-rt-14-dev libomp-14-dev)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
# Node.js (npm packages pinned by lock files): tools/gltf-validate runs the Khronos glTF validator in the tests;
# tools/report bundles the HTML report's viewer (three.js, esbuild) into the build, and its test drives Debian's
# Chromium headless (playwright-core, which downloads no browser). Any node/npm will do: Debian's, or one that came
# with the machine.
if ! command -v node >/dev/null || ! command -v npm >/dev/null; then missing+=(nodejs npm); fi
command -v chromium >/dev/null || missing+=(chromium)
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing: ${missing[*]}"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
# npm ci again only where package-lock.json changed since the last install.
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
for dir in "$root/tools/gltf-validate" "$root/tools/report"; do
  if [ ! -f "$dir/node_modules/.package-lock.json" ] ||
     [ "$dir/package-lock.json" -nt "$dir/node_modules/.package-lock.json" ]; then
    echo "installing the npm packages of ${dir#"$root"/} (npm ci)"
    (cd "$dir" && npm ci --no-audit --no-fund --loglevel=error)
  fi
done
