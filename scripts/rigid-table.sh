#!/usr/bin/env bash
# Prints the README's engine-rig table: `hyperskin fit --rigid -K 4` and `-K 8` on the shared animations
# (../shared/data) next to Dem Bones (../shared/peers/dem-bones: its library defaults, 8 influences, the same rest
# pose and bone count), run interleaved, median of REPEAT runs each (default 3). Needs a built CLI (scripts/build.sh);
# HYPERSKIN_BUILD_DIR picks another build directory, HYPERSKIN_DATA_DIR another data directory, HYPERSKIN_THREADS the
# threads (default 2, as measured in the README). Dem Bones' driver is built on first use into the build directory;
# without ../shared/peers/dem-bones its column says "–". hyperskin's times are end to end (reading included, from
# report.json), Dem Bones' are its driver's (init + compute, reading excluded).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
data="${HYPERSKIN_DATA_DIR:-$root/../shared/data}"
build="${HYPERSKIN_BUILD_DIR:-$root/build}"
cli="$build/hyperskin"
threads="${HYPERSKIN_THREADS:-2}"
repeat="${REPEAT:-3}"
peer="$root/../shared/peers/dem-bones"
[ -x "$cli" ] || { echo "no $cli (run scripts/build.sh, or set HYPERSKIN_BUILD_DIR)" >&2; exit 1; }
driver="$build/dembones-driver"
if [ ! -x "$driver" ] && [ -x "$peer/build.sh" ]; then bash "$peer/build.sh" "$driver" >&2; fi
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
median() { sort -g | awk '{v[NR]=$1} END {print (NR % 2) ? v[(NR+1)/2] : (v[NR/2] + v[NR/2+1]) / 2}'; }
echo "| animation | H | hyperskin \`--rigid -K 4\` | hyperskin \`--rigid -K 8\` | Dem Bones (8 influences) | time ratio K 4, K 8 to Dem Bones |"
echo "|---|---|---|---|---|---|"
for row in "horse-gallop 30" "pcow 18"; do
  read -r name handles <<< "$row"
  [ -d "$data/$name" ] || { echo "skipping $name: not in $data" >&2; continue; }
  : > "$work/k4" && : > "$work/k8" && : > "$work/db"
  for ((r = 0; r < repeat; r++)); do
    for k in 4 8; do
      "$cli" fit "$data/$name/poses" --rest "$data/$name/rest.obj" -H "$handles" --rigid -K "$k" -o "$work/out" --force \
        --threads "$threads" -q 2> /dev/null
      /usr/bin/python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(d['metrics']['e_rms'], d['seconds']['total'])" \
        "$work/out/report.json" >> "$work/k$k"
    done
    if [ -x "$driver" ]; then
      OMP_NUM_THREADS="$threads" "$driver" "$data/$name/rest.obj" "$data/$name/poses" "$handles" 8 2> /dev/null | head -1 |
        /usr/bin/python3 -c "import json,sys; d=json.loads(sys.stdin.read()); print(d['e_rms'], d['seconds'])" >> "$work/db"
    fi
  done
  cell() { [ -s "$1" ] && printf '%.3g in %.1f s' "$(cut -d' ' -f1 "$1" | median)" "$(cut -d' ' -f2 "$1" | median)" || echo "–"; }
  ratio() { [ -s "$work/db" ] && printf '%.2f' "$(echo "$(cut -d' ' -f2 "$1" | median) $(cut -d' ' -f2 "$work/db" | median)" | awk '{print $1 / $2}')" || echo "–"; }
  echo "| $name | $handles | $(cell "$work/k4") | $(cell "$work/k8") | $(cell "$work/db") | $(ratio "$work/k4"), $(ratio "$work/k8") |"
done
echo
echo "$threads threads, median of $repeat runs each, interleaved."
