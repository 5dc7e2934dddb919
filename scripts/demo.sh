#!/usr/bin/env bash
# Installs dependencies, builds dial in Release and runs the main job.
# Until the DIAL pipeline (safe IL -> safe TL) lands, the main job is the most complete real thing that exists:
# seeded rollouts of the three classic environments with a random and a hand-written policy (dial-rollouts).
# Usage: scripts/demo.sh [arguments passed to the program, e.g. --episodes 50 --seed 3]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
"$root/scripts/deps.sh"
export CCACHE_BASEDIR="$root"
cmake -S . -B build/release -DCMAKE_BUILD_TYPE=Release
cmake --build build/release -j "${DIAL_JOBS:-$(nproc)}" --target dial-rollouts
exec build/release/examples/dial-rollouts "$@"
