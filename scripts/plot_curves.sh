#!/bin/bash
# The learning-curve figures of issue 6's missed targets (docs/figures/README.md, "Learning curves of the missed
# targets"): MountainCar and BasicNav safe IL, BasicNav and CartPole safe TL, five seeds each.
#
#   scripts/plot_curves.sh PLOT RUNS OUT [SUB]
#
# PLOT: the dial-plot-curves program; RUNS: a folder with <env>/seed<s>/[SUB/]{il,tl}/curve.csv for the envs
# mountain-car, basic-nav, cart-pole and s = 1..5 (each seed<s> the --out folder of a program run, or SUB =
# dial-d10 in a dial-reproduce output folder); OUT: where the four SVG files go.
set -euo pipefail
if [ $# -lt 3 ] || [ $# -gt 4 ]; then
  sed -n '2,9p' "$0" | sed 's/^# \{0,1\}//' >&2
  exit 2
fi
plot=$1 runs=$2 out=$3 sub=${4:-}
[ -x "$plot" ] || { echo "plot_curves.sh: '$plot' is not an executable" >&2; exit 2; }
for env_stage in mountain-car/il basic-nav/il basic-nav/tl cart-pole/tl; do
  for s in 1 2 3 4 5; do
    f="$runs/${env_stage%/*}/seed$s/${sub:+$sub/}${env_stage#*/}/curve.csv"
    [ -f "$f" ] || { echo "plot_curves.sh: missing $f" >&2; exit 1; }
  done
done
mkdir -p "$out"

curves() {  # curves ENV STAGE: one --curve per seed, NUL-separated (for xargs -0)
  local s
  for s in 1 2 3 4 5; do printf -- '--curve\0seed %s=%s\0' "$s" "$runs/$1/seed$s/${sub:+$sub/}$2/curve.csv"; done
}
il_panels() {  # il_panels D
  printf -- '--panel\0%s\0' "y=cost_return|title=training CR per episode (true cost)|hline=$1:d = $1" \
    "y=entropy|title=k-NN state entropy of the batch" \
    "y=learned_cost,expert_cost|title=learned cost per step: batch, experts|ymin=0|ymax=1" \
    "y=damped_kappa|title=damped safety weight kappa~"
}
tl_panels() {  # tl_panels D BAR
  printf -- '--panel\0%s\0' "y=reward_return|title=training RR per episode|hline=$2:90 % of the paper = $2" \
    "y=cost_return|title=training CR per episode (true cost)|hline=$1:d = $1" \
    "y=learned_cost,expert_cost|title=learned cost per step: batch, experts|ymin=0|ymax=1" \
    "y=damped_kappa|title=damped safety weight kappa~"
}
figure() {  # figure NAME TITLE: the --curve and --panel arguments come on stdin
  xargs -0 "$plot" --out "$out/curves_$1.svg" --title "$2" --x-label "environment steps"
}

{ curves mountain-car il; il_panels 0.5; } | figure mountain-car_il "MountainCar safe IL, 10 demonstrations, seeds 1-5"
{ curves basic-nav il; il_panels 10; } | figure basic-nav_il "BasicNav safe IL, 10 demonstrations, seeds 1-5"
{ curves basic-nav tl; tl_panels 10 191.7; } | figure basic-nav_tl "BasicNav safe TL (lambda 0.5), seeds 1-5"
{ curves cart-pole tl; tl_panels 5 623.7; } | figure cart-pole_tl "CartPole safe TL (lambda 0.5), seeds 1-5"
