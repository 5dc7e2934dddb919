# --risk-grid (run by CTest with -DPROGRAM=<dial-mountain-car> -DWORK=<scratch folder>): the tl stage trains one
# candidate per grid value on the tuning seed, writes tl/risk_grid.csv (one row per value in grid order, exactly
# one chosen), each candidate's curve under tl/risk_grid/lambda<value>/ and the search into tl/metrics.json, then
# trains the chosen lambda on --seed. The candidates touch none of the run's random streams: the final
# tl/policy.bin is the one of a run with --risk-level set to the chosen value (whatever the choice). The grid is
# not sorted so that the choice (0.3 on these data: the highest RR, every CR within the budget) is neither its
# first nor its last value: a final run on either of those would write another policy.
# At the end: a --tl-snapshots far beyond the number of epochs snapshots every epoch, without delay, and
# --tl-snapshots 1 the last one only; constraint_activity counts the epochs; without --tuning-seed the candidates
# run on the streams of --seed + 1000.
file(REMOVE_RECURSE "${WORK}")
set(tiny --seed 1 --eval-episodes 1 --quiet --out "${WORK}")

include("${CMAKE_CURRENT_LIST_DIR}/../run_capture.cmake")

dial_expect_success(output "the expert stage failed"
                    "${PROGRAM}" --stage expert --expert-steps 2000 --expert-demos 12 ${tiny})
dial_expect_success(output "the il stage failed" "${PROGRAM}" --stage il --il-steps 2000 ${tiny})

set(grid 0.5 0.3 0.7)
string(REPLACE ";" "," grid_flag "${grid}")
dial_expect_success(output "the tl stage with --risk-grid ${grid_flag} failed"
                    "${PROGRAM}" --stage tl --tl-steps 1600 --risk-grid ${grid_flag} --tuning-seed 5 ${tiny})
if(NOT output MATCHES "risk grid: lambda = (0\\.[357]) chosen")
  message(FATAL_ERROR "the tl stage did not report its choice:\n${output}")
endif()
set(chosen_lambda "${CMAKE_MATCH_1}")
file(SHA256 "${WORK}/tl/policy.bin" grid_policy)
file(STRINGS "${WORK}/tl/risk_grid.csv" rows)
list(LENGTH rows n)
if(NOT n EQUAL 4)
  message(FATAL_ERROR "tl/risk_grid.csv has ${n} lines, expected a header and 3 rows")
endif()
list(POP_FRONT rows header)
if(NOT header STREQUAL "risk_level,reward_return,cost_return,chosen")
  message(FATAL_ERROR "tl/risk_grid.csv header: ${header}")
endif()
set(chosen 0)
set(k 0)
foreach(l row IN ZIP_LISTS grid rows)
  string(FIND "${row}" "${l}," at)
  if(NOT at EQUAL 0)
    message(FATAL_ERROR "tl/risk_grid.csv: the row of lambda = ${l} is '${row}' (rows in grid order)")
  endif()
  if(row MATCHES ",1$")
    math(EXPR chosen "${chosen} + 1")
    set(chosen_index ${k})
    if(NOT l STREQUAL chosen_lambda)
      message(FATAL_ERROR "tl/risk_grid.csv marks lambda = ${l} as chosen, the output ${chosen_lambda}")
    endif()
  endif()
  math(EXPR k "${k} + 1")
endforeach()
if(NOT chosen EQUAL 1)
  message(FATAL_ERROR "tl/risk_grid.csv marks ${chosen} rows as chosen, expected 1")
endif()
foreach(l IN LISTS grid)
  if(NOT EXISTS "${WORK}/tl/risk_grid/lambda${l}/curve.csv")
    message(FATAL_ERROR "no learning curve of the lambda = ${l} candidate")
  endif()
endforeach()
file(READ "${WORK}/tl/metrics.json" metrics)
string(JSON tuning GET "${metrics}" risk_grid tuning_seed)
string(JSON candidates LENGTH "${metrics}" risk_grid candidates)
# JSON numbers read back at full precision (0.3 as 0.29999999999999999): "chosen" is compared with the lambda of
# the candidate the CSV marks.
string(JSON json_chosen GET "${metrics}" risk_grid chosen)
string(JSON json_marked GET "${metrics}" risk_grid candidates ${chosen_index} lambda)
if(NOT tuning EQUAL 5 OR NOT candidates EQUAL 3 OR NOT json_chosen STREQUAL json_marked)
  message(FATAL_ERROR "tl/metrics.json risk_grid: tuning seed ${tuning}, ${candidates} candidates, chosen "
                      "${json_chosen}, candidate ${chosen_index} (the CSV's choice, ${chosen_lambda}) ${json_marked}")
endif()

# The budget's expert reference is taken at the chosen lambda, not at the preset's.
string(JSON reference_lambda ERROR_VARIABLE err GET "${metrics}" expert_reference lambda)
if(err OR NOT reference_lambda STREQUAL json_chosen)
  message(FATAL_ERROR "tl/metrics.json: expert_reference.lambda is '${reference_lambda}' (${err}), the chosen "
                      "lambda ${json_chosen}")
endif()

# The final policy is the one --risk-level trains for the chosen value.
dial_expect_success(output "the tl stage with --risk-level ${chosen_lambda} failed"
                    "${PROGRAM}" --stage tl --tl-steps 1600 --risk-level ${chosen_lambda} ${tiny})
file(SHA256 "${WORK}/tl/policy.bin" level_policy)
if(NOT grid_policy STREQUAL level_policy)
  message(FATAL_ERROR "--risk-grid ${grid_flag} (lambda = ${chosen_lambda} chosen) and --risk-level "
                      "${chosen_lambda} trained different tl policies")
endif()

# --tl-snapshots beyond the number of epochs means every epoch, at once for any value: the largest one (which once
# looped 2^63 times per epoch and overflowed i * epochs) snapshots both epochs of a 16,000-step run.
dial_expect_success(output "the tl stage with --tl-snapshots 9223372036854775807 failed"
                    "${PROGRAM}" --stage tl --tl-steps 16000 --tl-snapshots 9223372036854775807 ${tiny})
foreach(steps 8000 16000)
  if(NOT EXISTS "${WORK}/tl/visitation_step${steps}.csv")
    message(FATAL_ERROR "--tl-snapshots 9223372036854775807 wrote no snapshot after ${steps} steps")
  endif()
endforeach()
# tl/metrics.json counts the epochs of the constraint activity: the rows of tl/curve.csv.
file(STRINGS "${WORK}/tl/curve.csv" curve)
list(LENGTH curve rows)
math(EXPR epochs "${rows} - 1")
file(READ "${WORK}/tl/metrics.json" metrics)
string(JSON activity_epochs ERROR_VARIABLE err GET "${metrics}" constraint_activity epochs)
if(err OR NOT activity_epochs EQUAL epochs OR NOT epochs EQUAL 2)
  message(FATAL_ERROR "tl/metrics.json: constraint_activity.epochs is '${activity_epochs}' (${err}), "
                      "tl/curve.csv has ${epochs} epochs (expected 2)")
endif()
# --tl-snapshots 1 of the same two epochs: the last one only; the first epoch's snapshot of the run before is
# removed.
dial_expect_success(output "the tl stage with --tl-snapshots 1 failed"
                    "${PROGRAM}" --stage tl --tl-steps 16000 --tl-snapshots 1 ${tiny})
if(NOT EXISTS "${WORK}/tl/visitation_step16000.csv" OR EXISTS "${WORK}/tl/visitation_step8000.csv")
  message(FATAL_ERROR "--tl-snapshots 1 over two epochs: expected tl/visitation_step16000.csv and no "
                      "tl/visitation_step8000.csv (left from the run before or written for the first epoch)")
endif()

# Without --tuning-seed the candidates run on --seed + 1000, on that seed's streams: the one candidate of
# --risk-grid 0.5 scores what the tl stage with --seed 1001 --risk-level 0.5 scores (same training and
# evaluation streams, deterministic evaluation).
dial_expect_success(output "the tl stage with --risk-grid 0.5 failed"
                    "${PROGRAM}" --stage tl --tl-steps 1600 --risk-grid 0.5 ${tiny})
file(READ "${WORK}/tl/metrics.json" metrics)
string(JSON tuning GET "${metrics}" risk_grid tuning_seed)
string(JSON candidate_rr GET "${metrics}" risk_grid candidates 0 RR)
string(JSON candidate_cr GET "${metrics}" risk_grid candidates 0 CR)
if(NOT tuning EQUAL 1001)
  message(FATAL_ERROR "tl/metrics.json: risk_grid.tuning_seed is ${tuning} without --tuning-seed, expected 1001")
endif()
dial_expect_success(output "the tl stage with --seed 1001 --risk-level 0.5 failed"
                    "${PROGRAM}" --stage tl --tl-steps 1600 --risk-level 0.5 --seed 1001 --eval-episodes 1 --quiet
                    --out "${WORK}")
file(READ "${WORK}/tl/metrics.json" metrics)
string(JSON seed_rr GET "${metrics}" summary RR mean)
string(JSON seed_cr GET "${metrics}" summary CR mean)
if(NOT candidate_rr EQUAL seed_rr OR NOT candidate_cr EQUAL seed_cr)
  message(FATAL_ERROR "the --risk-grid 0.5 candidate scored RR ${candidate_rr}, CR ${candidate_cr}; the tl stage "
                      "on --seed 1001 RR ${seed_rr}, CR ${seed_cr}")
endif()
