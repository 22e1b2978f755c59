#!/usr/bin/env bash
# Fresh machine → the whole test suite: installs the packages, builds, runs every test with CTest.
# Tests that need ../shared/data skip themselves when it is absent.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
cd build
ctest --output-on-failure -j"$(nproc)"
# The unit tests again under ASan + UBSan (clang, build-fuzz/), then every libFuzzer target for 12 s.
cd ..
bash scripts/fuzz.sh
