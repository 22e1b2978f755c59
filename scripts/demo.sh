#!/usr/bin/env bash
# Fresh machine → a fitted rig: installs the packages, builds, writes the built-in synthetic example (a tube bent by
# 4 bones over 12 poses) and fits a 4-handle rig to it. Results in out/example/rig.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
build/hyperskin example out/example/input --force
build/hyperskin fit --rest out/example/input/rest.obj --handles 4 --out out/example/rig --force out/example/input/poses
build/hyperskin eval --rest out/example/input/rest.obj --rig out/example/rig out/example/input/poses
