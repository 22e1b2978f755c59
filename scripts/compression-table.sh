#!/usr/bin/env bash
# Prints the README's compression table: for each budget of the paper's Table 3 on the shared animations
# (../shared/data), `hyperskin compress --bpvf` then `hyperskin decompress` against the original poses, as markdown
# rows next to Luo et al. 2019's and the paper's published errors at that budget. Needs a built CLI
# (scripts/build.sh); HYPERSKIN_BUILD_DIR picks another build directory, HYPERSKIN_DATA_DIR another data directory,
# HYPERSKIN_THREADS the threads (default 2, as measured in the README).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
data="${HYPERSKIN_DATA_DIR:-$root/../shared/data}"
cli="${HYPERSKIN_BUILD_DIR:-$root/build}/hyperskin"
threads="${HYPERSKIN_THREADS:-2}"
[ -x "$cli" ] || { echo "no $cli (run scripts/build.sh, or set HYPERSKIN_BUILD_DIR)" >&2; exit 1; }
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
# animation, budget (bpvf), Luo et al. 2019's E_RMS, the paper's ("–": not published)
rows=(
  "horse-gallop 7.12 33.28 4.536"
  "horse-gallop 14.24 5.585 1.155"
  "horse-gallop 23.50 1.734 –"
  "pcow 2.89 61.57 –"
  "pcow 6.94 11.28 –"
)
echo "| animation | budget (bpvf) | Luo et al. 2019 | paper | hyperskin E_RMS | KG (%) | H | K | bits (weights, transforms) | actual bpvf | ratio to Luo | compress | decompress |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
for row in "${rows[@]}"; do
  read -r name budget luo paper <<< "$row"
  [ -d "$data/$name" ] || { echo "skipping $name: not in $data" >&2; continue; }
  file="$work/$name-$budget.hsk"
  # The last line: "... X bpvf (budget B); decoded E_RMS E, KG G %; H h, K k, bw-bit weights, bt-bit transforms; S s"
  line="$("$cli" compress "$data/$name/poses" --rest "$data/$name/rest.obj" --bpvf "$budget" -o "$file" \
    --threads "$threads" 2>&1 | tail -1)"
  echo "$line" >&2
  dline="$("$cli" decompress "$file" "$data/$name/poses" --rest "$data/$name/rest.obj" -o "$work/decoded" --force \
    --threads "$threads" 2>&1 | tail -1)"
  echo "$dline" >&2
  bpvf="$(sed -E 's/.* ([0-9.]+) bpvf \(budget.*/\1/' <<< "$line")"
  h="$(sed -E 's/.*; H ([0-9]+), K.*/\1/' <<< "$line")"
  k="$(sed -E 's/.*, K ([0-9]+), .*/\1/' <<< "$line")"
  bw="$(sed -E 's/.* ([0-9]+)-bit weights.*/\1/' <<< "$line")"
  bt="$(sed -E 's/.* ([0-9]+)-bit transforms.*/\1/' <<< "$line")"
  secs="$(sed -E 's/.*; ([0-9.]+) s$/\1/' <<< "$line")"
  # The decoded error measured again by decompress against the original poses.
  e="$(sed -E 's/.*against the original now: E_RMS ([0-9.e+-]+), KG.*/\1/' <<< "$dline")"
  kg="$(sed -E 's/.*against the original now: E_RMS [0-9.e+-]+, KG ([0-9.e+-]+) %.*/\1/' <<< "$dline")"
  ratio="$(awk -v l="$luo" -v e="$e" 'BEGIN { printf "%.0f×", l / e }')"
  # decompress's own time to decode the file and write the OBJ files (reading the originals not included)
  dsecs="$(sed -E 's/.* vertices in ([0-9.]+) s;.*/\1/' <<< "$dline")"
  echo "| $name | $budget | $luo | $paper | **$e** | $kg | $h | $k | $bw, $bt | $bpvf | $ratio | $secs s | $dsecs s |"
done
