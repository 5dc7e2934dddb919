#!/usr/bin/env bash
# Installs dependencies, then builds and runs the whole test suite twice:
#   1. Release (-O3), with examples, benchmarks, the header check, the clang check (tests/clang) and the
#      downstream package test;
#   2. ASan + UBSan at -O1 -g (halting on the first report), tests only; tests tagged [heavy] run in 1 only.
# Warnings are errors. Build folders: build/release and build/sanitize. Usage: scripts/test.sh [ctest args...]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
"$root/scripts/deps.sh" --tests

jobs="${DIAL_JOBS:-$(nproc)}"
export CCACHE_BASEDIR="$root"
export CTEST_OUTPUT_ON_FAILURE=1
start=$(date +%s)

echo "== Release build"
cmake -S . -B build/release -DCMAKE_BUILD_TYPE=Release -DDIAL_WERROR=ON
cmake --build build/release -j "$jobs"
echo "== Release tests"
ctest --test-dir build/release -j "$jobs" "$@"

echo "== Sanitizer build (ASan + UBSan, -O1 -g)"
# float-cast-overflow is not part of -fsanitize=undefined: it catches float-to-int casts of NaN or out-of-range values.
# -fno-var-tracking-assignments: full -g debug information (functions, inlined frames, line tables: the reports'
# stack traces are unchanged) without GCC's precise tracking of local variables, a fifth to a quarter of this
# build's compile time; the generated code is the same.
sanitizers="address,undefined,float-cast-overflow"
flags="-O1 -g -fno-var-tracking-assignments"
flags+=" -fsanitize=$sanitizers -fno-sanitize-recover=all -fno-omit-frame-pointer"
cmake -S . -B build/sanitize -DCMAKE_BUILD_TYPE=Debug -DDIAL_WERROR=ON \
  -DCMAKE_CXX_FLAGS_DEBUG="$flags" \
  -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=$sanitizers" \
  -DDIAL_BUILD_EXAMPLES=OFF -DDIAL_BUILD_BENCHMARKS=OFF -DDIAL_HEADER_CHECK=OFF -DDIAL_SKIP_HEAVY_TESTS=ON
cmake --build build/sanitize -j "$jobs"
echo "== Sanitizer tests"
ASAN_OPTIONS="halt_on_error=1:abort_on_error=1:detect_leaks=1" \
UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1" \
  ctest --test-dir build/sanitize -j "$jobs" -LE package "$@"

echo "== all tests passed in $(( $(date +%s) - start )) s"
