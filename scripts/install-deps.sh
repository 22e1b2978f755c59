#!/usr/bin/env bash
# Installs the Debian packages hyperskin needs to build and test. Installs only what is missing.
set -euo pipefail
packages=(cmake g++ make pkg-config libeigen3-dev libcli11-dev nlohmann-json3-dev libgtest-dev coinor-libclp-dev
  libtinygltf-dev libassimp-dev)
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
# Node.js runs the Khronos glTF validator in the tests (tools/gltf-validate). Any node/npm will do: Debian's, or one
# that came with the machine.
if ! command -v node >/dev/null || ! command -v npm >/dev/null; then missing+=(nodejs npm); fi
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing: ${missing[*]}"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
# The validator and its lock file: npm ci again only when package-lock.json changed since the last install.
validator_dir="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/tools/gltf-validate"
if [ ! -f "$validator_dir/node_modules/.package-lock.json" ] ||
   [ "$validator_dir/package-lock.json" -nt "$validator_dir/node_modules/.package-lock.json" ]; then
  echo "installing the glTF validator (npm ci in tools/gltf-validate)"
  (cd "$validator_dir" && npm ci --no-audit --no-fund --loglevel=error)
fi
