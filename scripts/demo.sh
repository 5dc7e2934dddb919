#!/usr/bin/env bash
# Installs dependencies, builds dial in Release and runs the main job: DIAL end to end on Safe MountainCar
# (dial-mountain-car --stage all): a TASE expert with the true cost writes demonstrations, safe IL learns the
# Beta constraint distribution and the exploration policy from 10 of them, safe TL adapts to the goal-reaching
# task with the learned constraint at lambda = 0.5, and the final table (RR, CR, CV, SE) is printed.
# The paper's MountainCar budgets (50k steps for safe IL and safe TL) and the preset's 1M expert steps take about
# 4 minutes on 2 cores (the expert about 3.5). The run uses every core (--threads $(nproc), or DIAL_THREADS);
# the results are the same bit for bit for any thread count.
# Usage: scripts/demo.sh [arguments passed to the program, e.g. --seed 3 --out my_run]; --help lists them.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
"$root/scripts/deps.sh"
export CCACHE_BASEDIR="$root"
cmake -S . -B build/release -DCMAKE_BUILD_TYPE=Release
cmake --build build/release -j "${DIAL_JOBS:-$(nproc)}" --target dial-mountain-car
threads=(--threads "${DIAL_THREADS:-$(nproc)}")
for arg in "$@"; do
  case "$arg" in --threads | --threads=*) threads=() ;; esac  # the caller's own --threads wins
done
exec build/release/examples/dial/dial-mountain-car --stage all "${threads[@]}" "$@"
