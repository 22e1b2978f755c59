#!/usr/bin/env bash
# Installs this build of hyperskin into a fresh prefix, then configures, builds and runs tests/consumer against it.
#   run.sh BUILD_DIR CONSUMER_SOURCE_DIR WORK_DIR
set -euo pipefail
build="$1" source="$2" work="$3"
rm -rf "$work"
mkdir -p "$work"
cmake --install "$build" --prefix "$work/prefix" > "$work/install.log"
# Only the prefix: nothing from this source tree or build tree may leak into the consumer's build.
cmake -S "$source" -B "$work/build" -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH="$work/prefix" > "$work/configure.log" 2>&1 ||
  { cat "$work/configure.log"; exit 1; }
cmake --build "$work/build" > "$work/build.log" 2>&1 || { cat "$work/build.log"; exit 1; }
if grep -q "$(cd "$source/../.." && pwd)/include" "$work/build/CMakeFiles/consumer.dir/flags.make"; then
  echo "the consumer was compiled against the source tree's headers, not the installed ones"; exit 1
fi
"$work/build/consumer" "$work/rig"
for f in weights.npy transforms.npy skin.txt; do
  [ -f "$work/rig/$f" ] || { echo "missing $work/rig/$f"; exit 1; }
done
"$work/prefix/bin/hyperskin" --version
# The Python package, where Debian's Python looks under this prefix (/usr/local/lib/python3.11/dist-packages for the
# default prefix, which is on Debian's sys.path).
site="$work/prefix/lib/python3.11/dist-packages"
if [ -d "$site/hyperskin" ]; then
  PYTHONPATH="$site" /usr/bin/python3 -c "import hyperskin; print('python module', hyperskin.__version__, hyperskin.__file__)"
  /usr/bin/python3 -c "import sys; assert '/usr/local/lib/python3.11/dist-packages' in sys.path, sys.path"
fi
rm -rf "$work"
