#!/usr/bin/env bash
# Sanitizers and fuzzing: builds everything with clang, AddressSanitizer and UBSan into build-fuzz/ (HYPERSKIN_FUZZ=ON,
# HYPERSKIN_SANITIZE=ON), runs the unit tests there, then runs each libFuzzer target for SECONDS (default 12) over its
# seed corpus in fuzz/corpus/<target>/, as many targets at a time as there are cores. Fails on a failing test or on any
# fuzzer finding (crash, sanitizer report, broken postcondition, timeout, out-of-memory), whose input and log are kept
# in build-fuzz/findings/<target>/.
#
#   scripts/fuzz.sh [--no-tests] [SECONDS [TARGET...]]
#   scripts/fuzz.sh                            what scripts/test.sh runs: the tests, then 12 s per target
#   scripts/fuzz.sh --no-tests 600 fuzz_fit    a long run of one target, without the unit tests
#
# New inputs that a run finds go to a temporary folder, so the committed corpora stay as they are. The real-data tests
# (../shared/data) are skipped here: under ASan they take many minutes, and the normal build runs them.
set -euo pipefail
cd "$(dirname "$0")/.."

run_tests=1
if [ "${1:-}" = "--no-tests" ]; then
  run_tests=0
  shift
fi
seconds="${1:-12}"
shift || true
targets=("$@")
# fuzz_assimp_scene is not in the default list: it finds memory exhaustion and leaks inside Assimp 5.2 itself on
# malformed files within a minute (README, Fuzzing), which would fail every bounded run. Run it by name.
[ ${#targets[@]} -gt 0 ] || targets=(fuzz_obj fuzz_npy fuzz_dmat fuzz_skin_txt fuzz_rig fuzz_point_cache fuzz_gltf_scene fuzz_fit fuzz_html_report fuzz_hsk)

build=build-fuzz
cxx="${HYPERSKIN_FUZZ_CXX:-clang++-14}"
# -O1 -g1: quick to compile, still fast, and line numbers in every report; no -DNDEBUG, so Eigen's own assertions
# (sizes, indices) stay on. No Python module: an ASan-instrumented extension cannot load into Debian's Python.
mkdir -p "$build"
cmake -S . -B "$build" -DCMAKE_CXX_COMPILER="$cxx" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1" -DHYPERSKIN_FUZZ=ON -DHYPERSKIN_SANITIZE=ON -DHYPERSKIN_BUILD_BENCH=OFF -DHYPERSKIN_BUILD_PYTHON=OFF \
  -DHYPERSKIN_DATA_DIR="$PWD/$build/no-shared-data" > "$build/build.log" 2>&1 || { cat "$build/build.log"; exit 1; }
cmake --build "$build" -j"$(nproc)" >> "$build/build.log" 2>&1 || { tail -50 "$build/build.log"; exit 1; }
echo "built $build (clang, ASan + UBSan, libFuzzer)"

export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=1:strict_string_checks=1}"
# Leaks inside third-party libraries that we cannot fix (fuzz/lsan.supp says which, and why).
export LSAN_OPTIONS="${LSAN_OPTIONS:-suppressions=$PWD/fuzz/lsan.supp:print_suppressions=0}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"

if [ "$run_tests" = 1 ]; then
  (cd "$build" && ctest --output-on-failure -j"$(nproc)")
fi

work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

# One target: the first folder receives the new inputs (the temporary one), the seed folder is only read. -timeout:
# one input taking more than 10 s is a finding; -rss_limit_mb: so is more than 2 GiB.
fuzz_one() {
  local target="$1" rc=0
  rm -rf "${build:?}/findings/$target"
  mkdir -p "$work/$target/corpus" "$work/$target/artifacts"
  "$build/fuzz/$target" "$work/$target/corpus" "fuzz/corpus/${target#fuzz_}" -max_total_time="$seconds" -timeout=10 \
    -rss_limit_mb=2048 -print_final_stats=1 -artifact_prefix="$work/$target/artifacts/" > "$work/$target/log" 2>&1 ||
    rc=$?
  echo "$rc" > "$work/$target/rc"
}

# As many targets at a time as there are cores (HYPERSKIN_FUZZ_JOBS to change it).
jobs="${HYPERSKIN_FUZZ_JOBS:-$(nproc)}"
for target in "${targets[@]}"; do
  [ -x "$build/fuzz/$target" ] || { echo "no fuzz target $target" >&2; exit 2; }
done
echo "fuzzing ${targets[*]} for ${seconds}s each, $jobs at a time"
for target in "${targets[@]}"; do
  while [ "$(jobs -rp | wc -l)" -ge "$jobs" ]; do wait -n || true; done
  fuzz_one "$target" &
done
wait

failed=()
for target in "${targets[@]}"; do
  log="$work/$target/log"
  rc="$(cat "$work/$target/rc")"
  runs="$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)"
  # libFuzzer's last status line, e.g. "#18762 DONE cov: 7337 ft: 30588 corp: 725/4363b ...".
  status="$(grep -E '^#[0-9]+' "$log" | tail -1)"
  cov="$(sed -n 's/.* cov: \([0-9]*\).*/\1/p' <<< "$status")"
  corpus="$(sed -n 's/.* corp: \([0-9]*\).*/\1/p' <<< "$status")"
  if [ "$rc" -ne 0 ]; then
    failed+=("$target")
    mkdir -p "$build/findings/$target"
    cp "$work/$target/artifacts/"* "$log" "$build/findings/$target/" 2>/dev/null || true
    grep -v -E '^#[0-9]+|NEW_FUNC' "$log" | tail -60
    echo "$target: FINDING (exit $rc) after ${runs:-?} runs; its input and log are in $build/findings/$target/"
  else
    echo "$target: ${runs:-?} runs in ${seconds}s, corpus ${corpus:-?} inputs, coverage ${cov:-?} edges, no findings"
  fi
done
if [ ${#failed[@]} -gt 0 ]; then
  echo "fuzzing found problems in: ${failed[*]}" >&2
  exit 1
fi
