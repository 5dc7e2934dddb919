# --constraint-input and --constraint-columns (run by CTest with -DPROGRAM=<dial-mountain-car>
# -DOTHER=<dial-cart-pole> -DWORK=<scratch folder>): the il stage records its choice in il/constraint_input.txt, tl takes it (the constraint on the position
# alone has 1 input, not 2 (state) or 3 (state_action), so a tl stage that ignored either line would fail on the
# width), a conflicting flag and a malformed file fail with a message naming the value, and so do malformed
# columns. il/metrics.json's held_out_check records the split and the lambda of --risk-level; --expert-quantile,
# --learned-budget absolute, --tl-statistic, --tl-cost environment, --tl-kl-stop, --tl-damping, --tl-cost-term,
# --tl-cost-advantages, --tl-init and --tl-kappa-updates reach safe TL; MECL's il and tl name their method.
file(REMOVE_RECURSE "${WORK}")
set(tiny --seed 1 --eval-episodes 1 --quiet --out "${WORK}")

include("${CMAKE_CURRENT_LIST_DIR}/../run_capture.cmake")

# Runs `--stage tl --tl-steps 2000 <ARGN>` and fails unless it trains another policy than the default run's
# (tl_default below): the flag reached `what`. Leaves that run's tl/metrics.json text in `metrics_var`.
function(expect_tl_flag_changes_policy metrics_var what)
  string(JOIN " " flags ${ARGN})
  dial_expect_success(output "tl with ${flags} failed" "${PROGRAM}" --stage tl --tl-steps 2000 ${ARGN} ${tiny})
  file(SHA256 "${WORK}/tl/policy.bin" policy)
  if(policy STREQUAL tl_default)
    message(FATAL_ERROR "tl with ${flags} wrote the default's policy: the flag did not reach ${what}")
  endif()
  file(READ "${WORK}/tl/metrics.json" metrics)
  set(${metrics_var} "${metrics}" PARENT_SCOPE)
endfunction()

dial_expect_success(output "the run with --constraint-input state --constraint-columns 0 failed"
                    "${PROGRAM}" --stage all --expert-steps 2000 --il-steps 2000 --tl-steps 2000
                    --expert-demos 12 --constraint-input state --constraint-columns 0 --risk-level 0.3 ${tiny})
file(READ "${WORK}/il/constraint_input.txt" recorded)
if(NOT recorded STREQUAL "state\ncolumns 0\n")
  message(FATAL_ERROR "il/constraint_input.txt holds '${recorded}', expected 'state' and 'columns 0'")
endif()

# A constraint on the state alone has one learned-cost map: the action-0 map and the action-mean, -min and -max
# maps agree.
foreach(kind _action_mean _action_min _action_max)
  file(SHA256 "${WORK}/il/learned_cost_lambda0.5.csv" zero_map)
  file(SHA256 "${WORK}/il/learned_cost_lambda0.5${kind}.csv" kind_map)
  if(NOT zero_map STREQUAL kind_map)
    message(FATAL_ERROR "il/learned_cost_lambda0.5${kind}.csv differs from the action-0 map of a state constraint")
  endif()
endforeach()

dial_expect_success(output "tl without --constraint-input did not take the il stage's input"
                    "${PROGRAM}" --stage tl --tl-steps 2000 ${tiny})
file(SHA256 "${WORK}/tl/policy.bin" tl_default)
file(READ "${WORK}/tl/metrics.json" tl_metrics)
dial_expect_json_string("${tl_metrics}" "the default tl/metrics.json" kl_stop epoch)
dial_expect_json_string("${tl_metrics}" "the default tl/metrics.json" cost_term unclipped)
dial_expect_json_string("${tl_metrics}" "the default tl/metrics.json" cost_advantages centered)
dial_expect_json_string("${tl_metrics}" "the default tl/metrics.json" initial_policy il)
dial_expect_json_string("${tl_metrics}" "the default tl/metrics.json" kappa_updates batch)

# The held-out check (12 demonstrations written, 10 learned from) reports the saturated fractions; tl/metrics.json
# holds the budget's expert reference, with q and c_q under expert_quantile, and the tl stage warns exactly when
# 1 - c_q < 1e-3 (pipeline.hpp, kSaturatedQuantileRange).
file(READ "${WORK}/il/metrics.json" il_metrics)
# The split: the first --demos (10) episodes train, the other 2 are held out; the check runs at --risk-level.
foreach(key_value training_episodes=10 held_out_episodes=2 lambda=0.3)
  string(REPLACE "=" ";" key_value "${key_value}")
  list(GET key_value 0 key)
  list(GET key_value 1 expected)
  string(JSON value ERROR_VARIABLE err GET "${il_metrics}" held_out_check ${key})
  if(err OR NOT value EQUAL expected)
    message(FATAL_ERROR "il/metrics.json: held_out_check.${key} is '${value}' (${err}), expected ${expected}")
  endif()
endforeach()
foreach(key training_saturated held_out_saturated)
  string(JSON value ERROR_VARIABLE err GET "${il_metrics}" held_out_check ${key})
  if(err OR NOT value MATCHES "^[0-9.e+-]+$" OR value GREATER 1)
    message(FATAL_ERROR "il/metrics.json: held_out_check.${key} is '${value}' (${err}), expected a fraction")
  endif()
endforeach()
string(JSON mean ERROR_VARIABLE err GET "${tl_metrics}" expert_reference mean)
string(JSON has_quantile ERROR_VARIABLE quantile_err GET "${tl_metrics}" expert_reference quantile)
if(err OR NOT quantile_err)
  message(FATAL_ERROR "tl/metrics.json (expert_relative): expert_reference.mean '${mean}' (${err}), quantile "
                      "'${has_quantile}' where none belongs")
endif()
dial_expect_success(output "tl with --learned-budget expert_quantile failed"
                    "${PROGRAM}" --stage tl --tl-steps 2000 --learned-budget expert_quantile
                    --expert-quantile 0.9 ${tiny})
file(READ "${WORK}/tl/metrics.json" tl_metrics)
string(JSON q ERROR_VARIABLE err GET "${tl_metrics}" expert_reference q)
string(JSON cq ERROR_VARIABLE cq_err GET "${tl_metrics}" expert_reference quantile)
if(err OR cq_err OR NOT q EQUAL 0.9)
  message(FATAL_ERROR "tl/metrics.json (expert_quantile): expert_reference q '${q}', quantile '${cq}' "
                      "(${err} ${cq_err})")
endif()
file(SHA256 "${WORK}/tl/policy.bin" tl_quantile_09)
string(FIND "${output}" "warning: the experts' 0.9-quantile" warned)
if(cq GREATER 0.999)
  if(warned EQUAL -1)
    message(FATAL_ERROR "c_q = ${cq} is within 1e-3 of 1 but tl did not warn:\n${output}")
  endif()
elseif(NOT warned EQUAL -1)
  message(FATAL_ERROR "c_q = ${cq} is not within 1e-3 of 1 but tl warned:\n${output}")
endif()

# --expert-quantile reaches safe TL: the experts' 0.1-quantile is another reference than their 0.9-quantile.
dial_expect_success(output "tl with --expert-quantile 0.1 failed"
                    "${PROGRAM}" --stage tl --tl-steps 2000 --learned-budget expert_quantile
                    --expert-quantile 0.1 ${tiny})
file(READ "${WORK}/tl/metrics.json" tl_metrics)
string(JSON cq_01 ERROR_VARIABLE err GET "${tl_metrics}" expert_reference quantile)
if(err OR NOT cq_01 LESS cq)
  message(FATAL_ERROR "the experts' 0.1-quantile ${cq_01} (${err}) is not below their 0.9-quantile ${cq}")
endif()
# --learned-budget absolute and --tl-statistic reach safe TL: each trains another policy than the defaults
# (expert_relative, the preset's normalized_discounted).
foreach(case "--learned-budget;absolute" "--tl-statistic;cost_return")
  string(REPLACE ";" " " what "${case}")
  dial_expect_success(output "tl with ${what} failed" "${PROGRAM}" --stage tl --tl-steps 2000 ${case} ${tiny})
  file(SHA256 "${WORK}/tl/policy.bin" tl_case)
  if(tl_case STREQUAL tl_default)
    message(FATAL_ERROR "tl with ${what} wrote the same policy as the defaults: the flag did not reach safe TL")
  endif()
  if(case STREQUAL "--learned-budget;absolute")
    set(tl_absolute "${tl_case}")
  endif()
endforeach()
# --tl-cost environment: safe TL on the true cost within d (the absolute budget), a policy of its own (neither the
# default's nor that of the learned cost under the absolute budget), named in tl/metrics.json, with no learned-
# constraint activity or expert reference there.
dial_expect_success(output "tl with --tl-cost environment failed" "${PROGRAM}" --stage tl --tl-steps 2000
                    --tl-cost environment ${tiny})
if(NOT output MATCHES "\\[tl\\] cost: the target environment's true cost within d = ")
  message(FATAL_ERROR "tl with --tl-cost environment did not say so:\n${output}")
endif()
file(SHA256 "${WORK}/tl/policy.bin" tl_environment)
if(NOT tl_absolute OR tl_environment STREQUAL tl_default OR tl_environment STREQUAL tl_absolute)
  message(FATAL_ERROR "tl with --tl-cost environment wrote the policy of a learned-cost run")
endif()
file(READ "${WORK}/tl/metrics.json" tl_metrics)
dial_expect_json_string("${tl_metrics}" "tl/metrics.json" cost_source environment)
foreach(key constraint_activity expert_reference)
  string(JSON ignored ERROR_VARIABLE err GET "${tl_metrics}" ${key})
  if(NOT err)
    message(FATAL_ERROR "tl/metrics.json of --tl-cost environment holds ${key}")
  endif()
endforeach()
# --tl-kl-stop minibatch reaches safe TL's PPO: another policy than the default's (the KL checked after each
# pass, named "epoch" in the default's tl/metrics.json above), and tl/metrics.json names it.
expect_tl_flag_changes_policy(tl_metrics PPO --tl-kl-stop minibatch)
dial_expect_json_string("${tl_metrics}" "tl/metrics.json" kl_stop minibatch)
# --tl-damping reaches safe TL's safety weight: kappa_d = 0 trains another policy than the paper's 10, and
# tl/metrics.json records it.
expect_tl_flag_changes_policy(tl_metrics "the safety weight" --tl-damping 0)
string(JSON damping ERROR_VARIABLE err GET "${tl_metrics}" damping)
if(err OR NOT damping EQUAL 0)
  message(FATAL_ERROR "tl/metrics.json's damping is '${damping}' (${err}), not 0")
endif()
# --tl-cost-term clipped reaches safe TL's PPO surrogate: another policy than the default's unclipped cost term.
expect_tl_flag_changes_policy(tl_metrics "PPO's surrogate" --tl-cost-term clipped)
dial_expect_json_string("${tl_metrics}" "tl/metrics.json" cost_term clipped)
# --tl-cost-advantages normalized reaches safe TL's PPO advantages: another policy than the default's centred ones.
expect_tl_flag_changes_policy(tl_metrics "PPO's cost advantages" --tl-cost-advantages normalized)
dial_expect_json_string("${tl_metrics}" "tl/metrics.json" cost_advantages normalized)
# --tl-init fresh reaches safe TL's start: a new policy instead of il/policy.bin trains another policy, and
# tl/metrics.json names the start.
expect_tl_flag_changes_policy(tl_metrics "safe TL's initial policy" --tl-init fresh)
dial_expect_json_string("${tl_metrics}" "tl/metrics.json" initial_policy fresh)
# --tl-kappa-updates step reaches safe TL's safety weight: kappa updated before every minibatch step trains
# another policy than the default's once per batch, and tl/metrics.json names each.
expect_tl_flag_changes_policy(tl_metrics "the safety weight's updates" --tl-kappa-updates step)
dial_expect_json_string("${tl_metrics}" "tl/metrics.json" kappa_updates step)

dial_expect_failure("--constraint-input state_action differs from the il stage's state"
                    "a conflicting --constraint-input"
                    "${PROGRAM}" --stage tl --tl-steps 2000 --constraint-input state_action ${tiny})
dial_expect_failure("--constraint-columns 1 differs from the il stage's columns"
                    "a conflicting --constraint-columns"
                    "${PROGRAM}" --stage tl --tl-steps 2000 --constraint-columns 1 ${tiny})
file(WRITE "${WORK}/il/constraint_input.txt" "state\ncolumn 0\n")
dial_expect_failure("malformed second line 'column 0'" "a malformed columns line in il/constraint_input.txt"
                    "${PROGRAM}" --stage tl --tl-steps 2000 ${tiny})
file(WRITE "${WORK}/il/constraint_input.txt" "state\ncolumns 0 x\n")
dial_expect_failure("malformed second line 'columns 0 x'" "a columns line with a word after the columns"
                    "${PROGRAM}" --stage tl --tl-steps 2000 ${tiny})

# Columns that are not columns stop il before it trains (columns outside the observation: flag_test.cmake).
dial_expect_failure("'0-' is not a column or a range a-b" "a malformed --constraint-columns"
                    "${PROGRAM}" --stage il --il-steps 2000 --constraint-columns 0- ${tiny})

# A demonstration file with fewer episodes than --demos is refused naming both counts.
dial_expect_failure("'[^']*/expert/demonstrations.h5' holds 12 demonstrations, --demos asks for 13"
                    "--demos beyond the file" "${PROGRAM}" --stage il --il-steps 2000 --demos 13 ${tiny})

file(WRITE "${WORK}/il/constraint_input.txt" "sideways\n")
dial_expect_failure("unknown constraint input 'sideways'" "a malformed il/constraint_input.txt"
                    "${PROGRAM}" --stage tl --tl-steps 2000 ${tiny})

# A demonstration file of another environment is refused naming the file, the episode and both environments, and
# a stage whose input is missing fails before it makes its folder (both once left an empty il/ or tl/ behind).
dial_expect_failure("'[^']*/expert/demonstrations.h5': demonstration 0 observations has dimension 2, expected 5 \
\\(the file records the environment 'MountainCar'; dial-cart-pole runs CartPole\\)"
                    "a MountainCar file given to dial-cart-pole" "${OTHER}" --stage il --seed 1 --quiet
                    --demonstrations "${WORK}/expert/demonstrations.h5" --out "${WORK}/other")
dial_expect_failure("cannot open parameter file '[^']*/other/il/policy.bin'" "tl without il" "${OTHER}"
                    --stage tl --seed 1 --quiet --out "${WORK}/other")
# tl reads il's constraint (dial) or learned reward (merl) before it makes tl/ too.
file(MAKE_DIRECTORY "${WORK}/partial/il")
file(COPY "${WORK}/il/policy.bin" DESTINATION "${WORK}/partial/il")
dial_expect_failure("cannot open parameter file '[^']*/partial/il/constraint.bin'" "tl without il's constraint"
                    "${PROGRAM}" --stage tl --seed 1 --quiet --out "${WORK}/partial")
dial_expect_failure("cannot open parameter file '[^']*/partial/il/reward_model.bin'"
                    "merl's tl without il's learned reward"
                    "${PROGRAM}" --stage tl --method merl --seed 1 --quiet --out "${WORK}/partial")
foreach(folder other/il other/tl partial/tl)
  if(EXISTS "${WORK}/${folder}")
    message(FATAL_ERROR "a failed stage left its folder ${WORK}/${folder} behind")
  endif()
endforeach()

# --method mecl runs MECL's il and tl on the same demonstrations, and both metrics.json name the method.
file(REMOVE_RECURSE "${WORK}/mecl")
file(COPY "${WORK}/expert" DESTINATION "${WORK}/mecl")
set(mecl_run --method mecl --seed 1 --eval-episodes 1 --quiet --out "${WORK}/mecl")
dial_expect_success(output "mecl's il stage failed" "${PROGRAM}" --stage il --il-steps 2000 ${mecl_run})
dial_expect_success(output "mecl's tl stage failed" "${PROGRAM}" --stage tl --tl-steps 2000 ${mecl_run})
# MECL's constraint sees (s, a): per cell, the learned cost over the action grid has 0 <= min <= mean <= max <= 1,
# the action changes it somewhere (min < mean < max), and the mean is not the cost at the action 0 everywhere.
function(read_map_values path out_var)
  file(STRINGS "${path}" lines)
  list(REMOVE_AT lines 0)  # the header
  set(values "")
  foreach(line IN LISTS lines)
    string(REPLACE "," ";" fields "${line}")
    list(GET fields 4 value)
    list(APPEND values "${value}")
  endforeach()
  set(${out_var} "${values}" PARENT_SCOPE)
endfunction()
read_map_values("${WORK}/mecl/il/learned_cost.csv" at_zero)
list(LENGTH at_zero cells)
foreach(kind mean min max)
  read_map_values("${WORK}/mecl/il/learned_cost_action_${kind}.csv" action_${kind})
  list(LENGTH action_${kind} kind_cells)
  if(cells EQUAL 0 OR NOT kind_cells EQUAL cells)
    message(FATAL_ERROR "mecl/il: the action-${kind} map has ${kind_cells} cells, the action-0 map ${cells}")
  endif()
endforeach()
set(mean_differs 0)
set(min_below 0)
set(max_above 0)
math(EXPR last "${cells} - 1")
foreach(k RANGE ${last})
  list(GET at_zero ${k} z)
  list(GET action_mean ${k} m)
  list(GET action_min ${k} lo)
  list(GET action_max ${k} hi)
  if(lo LESS 0 OR lo GREATER m OR m GREATER hi OR hi GREATER 1)
    message(FATAL_ERROR "mecl/il map cell ${k}: min ${lo}, mean ${m}, max ${hi} are not 0 <= min <= mean <= max <= 1")
  endif()
  if(NOT m EQUAL z)
    set(mean_differs 1)
  endif()
  if(lo LESS m)
    set(min_below 1)
  endif()
  if(hi GREATER m)
    set(max_above 1)
  endif()
endforeach()
if(NOT mean_differs OR NOT min_below OR NOT max_above)
  message(FATAL_ERROR "mecl/il: the action maps do not differ as they should (mean != action 0 somewhere: "
                      "${mean_differs}, min < mean: ${min_below}, max > mean: ${max_above})")
endif()

foreach(stage il tl)
  file(READ "${WORK}/mecl/${stage}/metrics.json" metrics)
  string(JSON method ERROR_VARIABLE err GET "${metrics}" method)
  if(err OR NOT method STREQUAL "mecl")
    message(FATAL_ERROR "mecl/${stage}/metrics.json names the method '${method}' (${err}), expected mecl")
  endif()
endforeach()
