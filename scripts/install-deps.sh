#!/usr/bin/env bash
# Installs the Debian packages hyperskin needs to build and test. Installs only what is missing.
set -euo pipefail
packages=(cmake g++ make pkg-config libeigen3-dev libcli11-dev nlohmann-json3-dev libgtest-dev coinor-libclp-dev)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing: ${missing[*]}"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
