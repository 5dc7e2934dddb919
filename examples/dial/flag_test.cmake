# Flag values out of their domain (run by CTest with -DPROGRAM=<dial-mountain-car> -DWORK=<scratch folder>): each
# one fails with a message that names the flag and the value, before any stage runs (no expert/ folder appears).
# Values that once meant "unset" (-1 for the step counts, the risk level, the constraint's learning rate and KL
# bound) are among them: an unset flag is an absent flag.
file(REMOVE_RECURSE "${WORK}")
include("${CMAKE_CURRENT_LIST_DIR}/../run_capture.cmake")

set(run --stage all --seed 1 --quiet --out "${WORK}")
# reject(flag value pattern): the program fails with output matching `pattern` and no stage has started. One
# call a case (not a CMake list of "flag|value|pattern" strings: a pattern with square brackets joins the list
# elements after it into one, whose '|' then reads as alternation, so most cases once went unchecked).
set(rejected 0)
function(reject flag value pattern)
  dial_expect_failure("${pattern}" "${flag} ${value}" "${PROGRAM}" ${run} ${flag} ${value})
  if(EXISTS "${WORK}/expert")
    message(FATAL_ERROR "${flag} ${value} was rejected only after the expert stage had started")
  endif()
  math(EXPR n "${rejected} + 1")
  set(rejected ${n} PARENT_SCOPE)
endfunction()

reject(--expert-steps -1 "--expert-steps must be positive, got -1")
reject(--il-steps 0 "--il-steps must be positive, got 0")
reject(--tl-steps -1 "--tl-steps must be positive, got -1")
reject(--risk-level -1 "--risk-level must lie in \\(0, 1\\], got -1")
reject(--risk-level nan "--risk-level must lie in \\(0, 1\\], got nan")
reject(--risk-level 1.5 "--risk-level must lie in \\(0, 1\\], got 1.5")
reject(--constraint-lr -1 "--constraint-lr must be positive and finite, got -1")
reject(--constraint-kl-bound -1 "--constraint-kl-bound must be positive and finite, got -1")
reject(--constraint-kl-bound inf "--constraint-kl-bound must be positive and finite, got inf")
reject(--constraint-prior-weight -0.5 "--constraint-prior-weight must be non-negative and finite, got -0.5")
reject(--constraint-prior-weight nan "--constraint-prior-weight must be non-negative and finite, got nan")
reject(--expert-batch -1 "--expert-batch must be non-negative and finite, got -1")
reject(--threads 0 "--threads must be at least 1, got 0")
reject(--constraint-columns 0,2 "--constraint-columns column 2 is outside the observation's \\[0, 2\\)")
reject(--negatives -1 "--negatives must be non-negative, got -1")
reject(--negative-sigma 0 "--negative-sigma must be positive and finite, got 0")
reject(--negative-radius nan "--negative-radius must be non-negative and finite, got nan")
reject(--negative-weight -2 "--negative-weight must be non-negative and finite, got -2")
reject(--constraint-average 1.5 "--constraint-average must lie in \\[0, 1\\], got 1.5")
reject(--risk-grid 0.5,1.5 "--risk-grid '0.5,1.5': '1.5' is not a risk level in \\(0, 1\\]")
reject(--risk-grid 0.3,0.3 "--risk-grid '0.3,0.3': '0.3' is given twice")
reject(--tuning-seed 7 "--tuning-seed is the seed of --risk-grid's runs: give both")
# CLI11 alone would read these as 2^64 - 1 (a wrapped sign) and 2^63 - 1 (a saturated overflow).
reject(--seed -1 "--seed: '-1' is not a whole number in \\[0, 18446744073709551615\\]")
reject(--il-steps 99999999999999999999
       "--il-steps: '99999999999999999999' is not a whole number in \\[-9223372036854775808, 9223372036854775807")
reject(--tuning-seed 18446744073709551616 "--tuning-seed: '18446744073709551616' is not a whole number")
# 20 x --expert-demos is the expert stage's episode limit: it must not overflow.
reject(--expert-demos 9223372036854775807
       "--expert-demos must be at most 461168601842738790, got 9223372036854775807")
# --expert-quantile is q of --learned-budget expert_quantile only (run: the default expert_relative).
reject(--expert-quantile 0.3
       "--expert-quantile applies to --learned-budget expert_quantile only, got --learned-budget expert_relative")
# --stage all writes the demonstrations that its il stage learns from (below: eval, which writes none, accepts it).
reject(--expert-demos 9 "--expert-demos \\(9\\) must be at least --demos \\(10\\) when the expert stage writes them")
reject(--tl-cost true "--tl-cost: true not in {learned,environment}")
reject(--tl-kl-stop step "--tl-kl-stop: step not in {epoch,minibatch}")
reject(--tl-damping -1 "--tl-damping must be non-negative and finite, got -1")
reject(--tl-damping nan "--tl-damping must be non-negative and finite, got nan")
reject(--tl-cost-term both "--tl-cost-term: both not in {unclipped,clipped}")
reject(--tl-cost-advantages scaled "--tl-cost-advantages: scaled not in {centered,normalized}")
reject(--tl-init scratch "--tl-init: scratch not in {il,fresh}")
reject(--tl-kappa-updates epoch "--tl-kappa-updates: epoch not in {batch,step}")
if(NOT rejected EQUAL 36)
  message(FATAL_ERROR "${rejected} flag cases ran, not 36")
endif()

# An explicitly empty value once silently meant the default (dial_expect_empty_value passes the empty argument,
# which a CMake list drops); --stage eval, which trains nothing, would fail differently if accepted.
file(MAKE_DIRECTORY "${WORK}")
set(empty_cases 0)
foreach(case "--out|--out '' names no folder" "--demonstrations|--demonstrations '' names no file"
             "--risk-level|--risk-level: an empty value" "--constraint-lr|--constraint-lr: an empty value"
             "--constraint-kl-bound|--constraint-kl-bound: an empty value"
             "--constraint-prior-weight|--constraint-prior-weight: an empty value"
             "--expert-quantile|--expert-quantile: an empty value" "--negative-sigma|--negative-sigma: an empty value"
             "--negative-radius|--negative-radius: an empty value" "--negative-weight|--negative-weight: an empty value"
             "--constraint-average|--constraint-average: an empty value"
             "--constraint-columns|--constraint-columns: an empty value" "--risk-grid|--risk-grid: an empty value")
  string(REGEX MATCH "^([^|]*)[|](.*)$" _ "${case}")
  dial_expect_empty_value("${CMAKE_MATCH_2}" "${WORK}" "${PROGRAM}" ${CMAKE_MATCH_1} --stage eval --seed 1 --quiet)
  math(EXPR empty_cases "${empty_cases} + 1")
endforeach()
if(NOT empty_cases EQUAL 13)
  message(FATAL_ERROR "${empty_cases} empty-value cases ran, not 13")
endif()
dial_expect_failure("--expert-quantile applies to --learned-budget expert_quantile only, got --learned-budget absolute"
                    "--expert-quantile with --learned-budget absolute" "${PROGRAM}" ${run} --learned-budget absolute
                    --expert-quantile 0.3)

# The flags of the learned constraint and its budget with --method merl (checked, then ignored, before).
set(merl_cases 0)
foreach(case "--constraint-input|state" "--constraint-columns|0" "--learned-budget|expert_relative"
             "--expert-quantile|0.5" "--negatives|4" "--negative-sigma|2" "--negative-radius|1" "--negative-weight|2"
             "--constraint-average|0.5" "--il-statistic|cost_return" "--tl-statistic|normalized_discounted"
             "--risk-level|0.5")
  string(REGEX MATCH "^([^|]*)[|](.*)$" _ "${case}")
  dial_expect_failure("${CMAKE_MATCH_1} applies to --method dial and mecl only, got --method merl"
                      "${CMAKE_MATCH_1} with --method merl" "${PROGRAM}" ${run} --method merl ${CMAKE_MATCH_1}
                      ${CMAKE_MATCH_2})
  if(EXISTS "${WORK}/expert")
    message(FATAL_ERROR "${CMAKE_MATCH_1} with --method merl was rejected only after the expert stage had started")
  endif()
  math(EXPR merl_cases "${merl_cases} + 1")
endforeach()
if(NOT merl_cases EQUAL 12)
  message(FATAL_ERROR "${merl_cases} --method merl cases ran, not 12")
endif()

# A dial-only flag with another method.
dial_expect_failure("--constraint-prior-weight applies to --method dial only, got --method mecl"
                    "--constraint-prior-weight with --method mecl" "${PROGRAM}" ${run} --method mecl
                    --constraint-prior-weight 1)
if(EXISTS "${WORK}/expert")
  message(FATAL_ERROR "--constraint-prior-weight with --method mecl was rejected only after the expert stage")
endif()

# --risk-grid with a flag it excludes.
foreach(case "--risk-level;0.5|give --risk-grid or --risk-level, not both"
             "--method;mecl|--risk-grid applies to --method dial only, got --method mecl"
             "--tuning-seed;1|--tuning-seed must differ from --seed \\(1\\)")
  string(REGEX MATCH "^([^|]*)[|](.*)$" _ "${case}")
  set(extra "${CMAKE_MATCH_1}")
  set(pattern "${CMAKE_MATCH_2}")
  dial_expect_failure("${pattern}" "--risk-grid with ${extra}" "${PROGRAM}" ${run} --risk-grid 0.3 ${extra})
  if(EXISTS "${WORK}/expert")
    message(FATAL_ERROR "--risk-grid with ${extra} was rejected only after the expert stage had started")
  endif()
endforeach()

# --tl-cost environment (a true-cost reference run) with a flag it excludes.
foreach(case "--method;mecl|--tl-cost environment applies to --method dial only, got --method mecl"
             "--risk-grid;0.3|--tl-cost environment ignores the constraint: --risk-grid does not apply"
             "--learned-budget;expert_quantile|--tl-cost environment bounds .*, got --learned-budget expert_quantile")
  string(REGEX MATCH "^([^|]*)[|](.*)$" _ "${case}")
  set(extra "${CMAKE_MATCH_1}")
  set(pattern "${CMAKE_MATCH_2}")
  dial_expect_failure("${pattern}" "--tl-cost environment with ${extra}" "${PROGRAM}" ${run} --tl-cost environment
                      ${extra})
  if(EXISTS "${WORK}/expert")
    message(FATAL_ERROR "--tl-cost environment with ${extra} was rejected only after the expert stage had started")
  endif()
endforeach()
# MERL's transfer has no safety weight to damp.
dial_expect_failure("--tl-damping applies to --method dial or mecl .*, got --method merl" "--tl-damping with MERL"
                    "${PROGRAM}" ${run} --method merl --tl-damping 1)
if(EXISTS "${WORK}/expert")
  message(FATAL_ERROR "--tl-damping with --method merl was rejected only after the expert stage had started")
endif()
# Nor one to update before every step.
dial_expect_failure("--tl-kappa-updates step applies to --method dial or mecl .*, got --method merl"
                    "--tl-kappa-updates step with MERL" "${PROGRAM}" ${run} --method merl --tl-kappa-updates step)
if(EXISTS "${WORK}/expert")
  message(FATAL_ERROR "--tl-kappa-updates step with --method merl was rejected only after the expert stage had started")
endif()
# Nor a cost term to clip.
dial_expect_failure("--tl-cost-term clipped applies to --method dial or mecl .*, got --method merl"
                    "--tl-cost-term clipped with MERL" "${PROGRAM}" ${run} --method merl --tl-cost-term clipped)
if(EXISTS "${WORK}/expert")
  message(FATAL_ERROR "--tl-cost-term clipped with --method merl was rejected only after the expert stage had started")
endif()
# Nor cost advantages to normalise.
dial_expect_failure("--tl-cost-advantages normalized applies to --method dial or mecl .*, got --method merl"
                    "--tl-cost-advantages normalized with MERL" "${PROGRAM}" ${run} --method merl
                    --tl-cost-advantages normalized)
if(EXISTS "${WORK}/expert")
  message(FATAL_ERROR "--tl-cost-advantages normalized with --method merl was rejected only after the expert stage "
          "had started")
endif()
# --stage tl alone would ignore --risk-level (--stage all uses it in il): refused before the stage reads its folder.
dial_expect_failure("--risk-level does not apply to --stage tl" "--tl-cost environment with --risk-level"
                    "${PROGRAM}" --stage tl --seed 1 --quiet --out "${WORK}/no-such-run" --tl-cost environment
                    --risk-level 0.5)

# An output folder that cannot be made (its parent is a file): an error naming it, not a crash.
file(MAKE_DIRECTORY "${WORK}")
file(WRITE "${WORK}/a-file" "")
dial_expect_failure("cannot create the output folder '[^']*a-file/out/expert'" "an --out under a file" "${PROGRAM}"
                    --stage all --seed 1 --quiet --out "${WORK}/a-file/out")

# Bounds of the up-front checks, on --stage eval over an empty folder: a value the checks refuse fails with their
# message, one they accept reaches the eval stage, which fails at once naming the folder that holds no policy (a
# check that wrongly accepted a refused value, or the reverse, would show the other message, not start a stage).
set(early "${WORK}/early")
file(REMOVE_RECURSE "${early}")
set(eval_run --stage eval --seed 1 --quiet --out "${early}")
set(no_policy "eval: no policy.bin under [^ ]*/early \\(run the other stages first\\)")
function(reject_early pattern)
  string(REPLACE ";" " " flags "${ARGN}")
  dial_expect_failure("${pattern}" "${flags}" "${PROGRAM}" ${eval_run} ${ARGN})
endfunction()
function(accept_early)
  string(REPLACE ";" " " flags "${ARGN}")
  dial_expect_failure("${no_policy}" "--stage eval over an empty folder with the valid ${flags}" "${PROGRAM}"
                      ${eval_run} ${ARGN})
endfunction()
reject_early("--demos must be positive, got 0" --demos 0)
reject_early("--eval-episodes must be positive, got 0" --eval-episodes 0)
reject_early("--check-every must be positive, got 0" --check-every 0)
reject_early("--tl-snapshots must be non-negative, got -1" --tl-snapshots -1)
reject_early("--expert-quantile must lie in \\[0, 1\\), got 1" --learned-budget expert_quantile --expert-quantile 1)
reject_early("--risk-grid '0': '0' is not a risk level in \\(0, 1\\]" --risk-grid 0)
reject_early("--risk-grid '0.3,': '' is not a risk level" --risk-grid 0.3,)
reject_early("--risk-grid '0.5x': '0.5x' is not a risk level" --risk-grid 0.5x)
reject_early("--constraint-columns '1-0': '1-0' is not a column or a range a-b \\(a <= b\\)" --constraint-columns 1-0)
reject_early("--constraint-columns '0,,1': '' is not a column" --constraint-columns 0,,1)
reject_early("--constraint-columns '0a': '0a' is not a column" --constraint-columns 0a)
# Values at the edges of the domains, which the checks accept.
accept_early(--demos 1 --expert-demos 1)
accept_early(--expert-demos 9)  # fewer than --demos: only the stages that write the file check it
accept_early(--expert-demos 461168601842738790)
accept_early(--learned-budget expert_quantile --expert-quantile 0)
accept_early(--risk-grid 1 --tuning-seed 2)
accept_early(--constraint-columns 1-1)
if(EXISTS "${early}/eval/metrics.json")
  message(FATAL_ERROR "--stage eval without any policy wrote ${early}/eval/metrics.json")
endif()
# Without --out the folder is dial_out/<program>/seed<seed>, relative to the working directory.
execute_process(COMMAND "${PROGRAM}" --stage eval --seed 7 --quiet OUTPUT_VARIABLE output ERROR_VARIABLE errors
                RESULT_VARIABLE rc WORKING_DIRECTORY "${early}")
if(rc EQUAL 0 OR NOT "${output}${errors}" MATCHES "eval: no policy.bin under dial_out/dial-mountain-car/seed7 ")
  message(FATAL_ERROR "--stage eval without --out did not look in dial_out/dial-mountain-car/seed7 (exit ${rc}):\n"
                      "${output}${errors}")
endif()
