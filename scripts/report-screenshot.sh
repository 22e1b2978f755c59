#!/usr/bin/env bash
# Makes docs/report-horse.png, the README's screenshot of the HTML report: fits horse-gallop (../shared/data, 30
# handles, the default options) with --report and photographs the page at frame 21 in Debian's Chromium (headless,
# tools/report/measure.mjs). Needs a built CLI (scripts/build.sh) and tools/report's npm packages
# (scripts/install-deps.sh); HYPERSKIN_BUILD_DIR picks another build directory. Also prints the page's size and the time to its first frame (median of 5 loads).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
data="${HYPERSKIN_DATA_DIR:-$root/../shared/data}"
[ -d "$data/horse-gallop" ] || { echo "no $data/horse-gallop (set HYPERSKIN_DATA_DIR)" >&2; exit 1; }
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
ln -s "$data/horse-gallop" "$work/horse-gallop"
# Relative paths and the CLI on PATH, so that the page's summary shows the command as a user would type it.
(cd "$work" && PATH="${HYPERSKIN_BUILD_DIR:-$root/build}:$PATH" hyperskin fit horse-gallop/poses --rest horse-gallop/rest.obj -H 30 -o horse \
  --report -q)
node "$root/tools/report/measure.mjs" "$work/horse/report.html" --runs 5 --screenshot "$root/docs/report-horse.png" \
  --frame 20 --size 1280x800
echo "wrote docs/report-horse.png ($(stat -c %s "$root/docs/report-horse.png") bytes)"
