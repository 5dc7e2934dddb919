# --risk-grid (run by CTest with -DPROGRAM=<dial-mountain-car> -DWORK=<scratch folder>): the tl stage trains one
# candidate per grid value on the tuning seed, writes tl/risk_grid.csv (one row per value, exactly one chosen),
# each candidate's curve under tl/risk_grid/lambda<value>/ and the search into tl/metrics.json, then trains the
# chosen lambda on --seed. The candidates touch none of the run's random streams: a one-value grid writes the
# same tl/policy.bin as a run with --risk-level set to that value.
# At the end: a --tl-snapshots far beyond the number of epochs snapshots every epoch, without delay.
file(REMOVE_RECURSE "${WORK}")
set(tiny --seed 1 --eval-episodes 1 --quiet --out "${WORK}")

include("${CMAKE_CURRENT_LIST_DIR}/../run_capture.cmake")

dial_expect_success(output "the expert stage failed"
                    "${PROGRAM}" --stage expert --expert-steps 2000 --expert-demos 12 ${tiny})
dial_expect_success(output "the il stage failed" "${PROGRAM}" --stage il --il-steps 2000 ${tiny})

dial_expect_success(output "the tl stage with --risk-grid failed"
                    "${PROGRAM}" --stage tl --tl-steps 1600 --risk-grid 0.3,0.7 --tuning-seed 5 ${tiny})
if(NOT output MATCHES "risk grid: lambda = (0.3|0.7) chosen")
  message(FATAL_ERROR "the tl stage did not report its choice:\n${output}")
endif()
file(STRINGS "${WORK}/tl/risk_grid.csv" rows)
list(LENGTH rows n)
if(NOT n EQUAL 3)
  message(FATAL_ERROR "tl/risk_grid.csv has ${n} lines, expected a header and 2 rows")
endif()
list(GET rows 0 header)
if(NOT header STREQUAL "risk_level,reward_return,cost_return,chosen")
  message(FATAL_ERROR "tl/risk_grid.csv header: ${header}")
endif()
set(chosen 0)
foreach(row IN LISTS rows)
  if(row MATCHES ",1$")
    math(EXPR chosen "${chosen} + 1")
  endif()
endforeach()
if(NOT chosen EQUAL 1)
  message(FATAL_ERROR "tl/risk_grid.csv marks ${chosen} rows as chosen, expected 1")
endif()
foreach(l 0.3 0.7)
  if(NOT EXISTS "${WORK}/tl/risk_grid/lambda${l}/curve.csv")
    message(FATAL_ERROR "no learning curve of the lambda = ${l} candidate")
  endif()
endforeach()
file(READ "${WORK}/tl/metrics.json" metrics)
string(JSON tuning GET "${metrics}" risk_grid tuning_seed)
string(JSON candidates LENGTH "${metrics}" risk_grid candidates)
if(NOT tuning EQUAL 5 OR NOT candidates EQUAL 2)
  message(FATAL_ERROR "tl/metrics.json risk_grid: tuning seed ${tuning}, ${candidates} candidates")
endif()

# A one-value grid trains the final policy exactly as --risk-level does.
dial_expect_success(output "the tl stage with --risk-grid 0.7 failed"
                    "${PROGRAM}" --stage tl --tl-steps 1600 --risk-grid 0.7 ${tiny})
file(SHA256 "${WORK}/tl/policy.bin" grid_policy)
dial_expect_success(output "the tl stage with --risk-level 0.7 failed"
                    "${PROGRAM}" --stage tl --tl-steps 1600 --risk-level 0.7 ${tiny})
file(SHA256 "${WORK}/tl/policy.bin" level_policy)
if(NOT grid_policy STREQUAL level_policy)
  message(FATAL_ERROR "--risk-grid 0.7 and --risk-level 0.7 trained different tl policies")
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
