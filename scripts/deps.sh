#!/usr/bin/env bash
# Installs the Debian packages dial's build, tests, examples and benchmarks use. Checked on Debian 12 (bookworm),
# which CI runs; another Debian-based system needs the same package names and Catch2 v2 (the tests use v2's
# single header; Ubuntu 24.04 ships Catch2 v3, Ubuntu 22.04 has no libmujoco-dev).
# Required (the script fails without them): a C++20 toolchain, CMake, Eigen 3.4, Boost.Math, nanoflann, Catch2 v2.
# Optional (examples, tools, opt-in headers; a package the system does not have is reported and skipped, and the
# build then leaves out what needs it): Google Benchmark, CLI11, HDF5 (+ h5py), stb, MuJoCo (+ the qhull and
# OpenGL headers its CMake config needs), ccache. With --tests (scripts/test.sh) also clang, for the test that
# compiles the umbrella header and two programs with clang++ (tests/clang), and libclang-rt-dev (libFuzzer and
# clang's sanitizer runtimes) for the fuzz stage (tests/fuzz).
set -euo pipefail

required=(
  build-essential cmake g++ pkg-config
  libeigen3-dev libboost-math-dev libboost-dev libnanoflann-dev catch2
)
optional=(
  libbenchmark-dev libcli11-dev libhdf5-dev libstb-dev python3-h5py
  libmujoco-dev libqhull-dev libgl-dev
  ccache
)
if [ "${1:-}" = "--tests" ]; then
  optional+=(clang libclang-rt-dev)
elif [ $# -gt 0 ]; then
  echo "usage: $0 [--tests]" >&2
  exit 2
fi

missing_of() {  # prints the packages among "$@" that are not installed
  for p in "$@"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || echo "$p"
  done
}
mapfile -t missing_required < <(missing_of "${required[@]}")
mapfile -t missing_optional < <(missing_of "${optional[@]}")
if [ ${#missing_required[@]} -eq 0 ] && [ ${#missing_optional[@]} -eq 0 ]; then
  echo "deps: all $((${#required[@]} + ${#optional[@]})) packages present"
  exit 0
fi

if [ "$(id -u)" -eq 0 ]; then sudo=(); else sudo=(sudo); fi
install=("${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends)
"${sudo[@]}" apt-get update -qq
if [ ${#missing_required[@]} -gt 0 ]; then
  echo "deps: installing ${missing_required[*]}"
  "${install[@]}" "${missing_required[@]}"
fi
if [ ${#missing_optional[@]} -gt 0 ]; then
  echo "deps: installing ${missing_optional[*]}"
  if ! "${install[@]}" "${missing_optional[@]}"; then
    # One unavailable name makes apt refuse the whole set: install what exists, one package at a time.
    for p in "${missing_optional[@]}"; do
      "${install[@]}" "$p" || echo "deps: optional package $p is not available here; skipping it"
    done
  fi
fi
