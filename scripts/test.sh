#!/usr/bin/env bash
# Installs dependencies, then builds and runs the test suite in three build folders:
#   1. Release (-O3), with examples, benchmarks, the header check, the clang check (tests/clang) and the
#      downstream package test;
#   2. ASan + UBSan at -O1 -g (halting on the first report), tests only; tests tagged [heavy] run in 1 only;
#   3. clang++ Release: the whole Catch2 suite a second time, with the other compiler, and the libFuzzer
#      harnesses of the file readers (tests/fuzz; ASan + UBSan), each from its seed corpus with a fixed seed and
#      run count. Skipped, with a message, where clang++ cannot link libFuzzer (Debian: packages clang and
#      libclang-rt-dev, which deps.sh --tests installs). DIAL_CLANG_TESTS=0 builds and runs the harnesses only
#      (with an empty ccache on 2 cores, 77 s against 305 s for the whole stage).
# Warnings are errors. Build folders: build/release, build/sanitize and build/fuzz.
# Usage: scripts/test.sh [ctest args...] (passed to each of the three ctest runs)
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

clang_tests="${DIAL_CLANG_TESTS:-1}"
if [ "$clang_tests" = 1 ]; then what="the whole suite and the fuzz runs"; else what="the fuzz runs"; fi
echo "== clang++ build (Release; the harnesses with libFuzzer + ASan + UBSan): $what"
probe="$(mktemp -d)"
echo 'extern "C" int LLVMFuzzerTestOneInput(const unsigned char*, unsigned long) { return 0; }' > "$probe/probe.cpp"
if command -v clang++ > /dev/null && clang++ -fsanitize=fuzzer "$probe/probe.cpp" -o "$probe/probe" 2> /dev/null; then
  rm -rf "$probe"
  cmake -S . -B build/fuzz -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_COMPILER=clang++ -DDIAL_WERROR=ON \
    -DDIAL_BUILD_FUZZERS=ON -DDIAL_BUILD_EXAMPLES=OFF -DDIAL_BUILD_BENCHMARKS=OFF -DDIAL_HEADER_CHECK=OFF
  if [ "$clang_tests" = 1 ]; then
    cmake --build build/fuzz -j "$jobs"                # every test program and harness
    ctest --test-dir build/fuzz -j "$jobs" "$@"        # the Catch2 suite, built by clang++, and the fuzz runs
  else
    cmake --build build/fuzz -j "$jobs" --target dial-fuzzers
    ctest --test-dir build/fuzz -j "$jobs" -L fuzz "$@"
  fi
else
  rm -rf "$probe"
  echo "test.sh: clang++ cannot link libFuzzer here (Debian: clang libclang-rt-dev); the fuzz runs are skipped"
fi

echo "== all tests passed in $(( $(date +%s) - start )) s"
