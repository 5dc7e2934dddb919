# PointGoal's safe TL clips PPO's cost term by default (Preset::tl_clip_cost_term, docs/algorithms.md, "The cost
# term on PointGoal") and --tl-cost-term unclipped overrides it (run by CTest with -DPROGRAM=<dial-point-goal>
# -DWORK=<scratch folder>; tiny budgets: one epoch per stage).
file(REMOVE_RECURSE "${WORK}")
set(tiny --seed 1 --eval-episodes 1 --quiet --out "${WORK}" --tl-steps 1000)

include("${CMAKE_CURRENT_LIST_DIR}/../run_capture.cmake")

dial_expect_success(output "the tiny PointGoal run failed" "${PROGRAM}" --stage all --expert-steps 1000
                    --il-steps 1000 --demos 2 --expert-demos 2 ${tiny})
file(READ "${WORK}/tl/metrics.json" metrics)
dial_expect_json_string("${metrics}" "PointGoal's default tl/metrics.json" cost_term clipped)

dial_expect_success(output "tl with --tl-cost-term unclipped failed" "${PROGRAM}" --stage tl --demos 2
                    --tl-cost-term unclipped ${tiny})
file(READ "${WORK}/tl/metrics.json" metrics)
dial_expect_json_string("${metrics}" "tl/metrics.json with --tl-cost-term unclipped" cost_term unclipped)
