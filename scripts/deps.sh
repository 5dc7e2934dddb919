#!/usr/bin/env bash
# Installs the Debian packages dial's build, tests, examples and benchmarks use (Debian 12 / Ubuntu 22.04+).
# Required: Eigen 3.4, Boost.Math, nanoflann, Catch2 v2. Optional (examples, tools, opt-in headers):
# Google Benchmark, CLI11, HDF5, stb, MuJoCo (+ qhull and OpenGL headers its CMake config needs), ccache.
set -euo pipefail

packages=(
  build-essential cmake g++ pkg-config
  libeigen3-dev libboost-math-dev libboost-dev libnanoflann-dev catch2
  libbenchmark-dev libcli11-dev libhdf5-dev libstb-dev python3-h5py
  libmujoco-dev libqhull-dev libgl-dev
  ccache
)

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "deps: all ${#packages[@]} packages present"
  exit 0
fi

if [ "$(id -u)" -eq 0 ]; then sudo=(); else sudo=(sudo); fi
echo "deps: installing ${missing[*]}"
"${sudo[@]}" apt-get update -qq
DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
