#!/usr/bin/env bash
# Compiles every translation unit of dial's build (tests, examples, benchmarks, the header check) with
# clang++ -fsyntax-only and the build's own flags, warnings as errors. The test suite checks three of them with
# clang (tests/clang); run this after large changes, since clang rejects constructs g++ accepts (before clang 16:
# lambdas capturing structured bindings). About 4 minutes on 2 cores. Usage: scripts/clang-sweep.sh [build dir]
# (default build/clang-sweep; only configured, nothing is built). DIAL_JOBS sets the parallel compiles.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
"$root/scripts/deps.sh" --tests
clangxx="$(command -v clang++ || true)"
if [ -z "$clangxx" ]; then
  echo "clang-sweep: clang++ not found (Debian package clang)" >&2
  exit 2
fi
build="${1:-build/clang-sweep}"
jobs="${DIAL_JOBS:-$(nproc)}"
mkdir -p "$build"
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DDIAL_WERROR=ON -DCMAKE_EXPORT_COMPILE_COMMANDS=ON > "$build/configure.log"
commands="$(cd "$build" && pwd)/compile_commands.json"
log="$build/clang-sweep.log"
: > "$log"
start=$(date +%s)
status=0
cmake -DCOMMANDS="$commands" -DLIST=ON -P tests/clang/clang_check.cmake |
  xargs -P "$jobs" -I{} sh -c 'cmake -DCLANGXX="$0" -DCOMMANDS="$1" -DFILES="$2" -P "$3" >> "$4" 2>&1 || \
    { echo "clang-sweep: FAILED $2" >> "$4"; exit 1; }' \
    "$clangxx" "$commands" {} "$root/tests/clang/clang_check.cmake" "$log" || status=$?
files=$(grep -c "no error, no warning" "$log" || true)
failed=$(grep -c "clang-sweep: FAILED" "$log" || true)
echo "clang-sweep: $files translation units clean, $failed failed, in $(($(date +%s) - start)) s ($("$clangxx" --version | head -1)); log: $log"
[ "$status" -eq 0 ] && [ "$failed" -eq 0 ]
