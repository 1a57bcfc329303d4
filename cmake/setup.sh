#!/usr/bin/env bash
# Installs what is missing (Debian 12 packages only), builds, and runs the default
# experiment; with --test, then runs the whole test suite through ctest.
#   bash cmake/setup.sh [--test]
set -euo pipefail
cd "$(dirname "$0")/.."

packages=(cmake g++ make ccache libtorch-dev libgloo-dev libopenblas0-openmp libeigen3-dev libcli11-dev
          nlohmann-json3-dev catch2 libfmt-dev zlib1g-dev python3 python3-numpy python3-matplotlib)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing: ${missing[*]}"
  sudo=""
  [ "$(id -u)" = 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j2
./build/utopia run experiments/quickstart.json

if [ "${1:-}" = "--test" ]; then
  ctest --test-dir build --output-on-failure -j2
fi
