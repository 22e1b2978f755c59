#!/usr/bin/env bash
# Configures and builds hyperskin (Release) into build/. The CLI ends up at build/hyperskin.
set -euo pipefail
cd "$(dirname "$0")/.."
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release -DHYPERSKIN_NATIVE=ON "$@" > build.log 2>&1 || { cat build.log; exit 1; }
cmake --build build -j"$(nproc)" >> build.log 2>&1 || { tail -50 build.log; exit 1; }
echo "built build/hyperskin"
