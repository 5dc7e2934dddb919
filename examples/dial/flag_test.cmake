# Flag values out of their domain (run by CTest with -DPROGRAM=<dial-mountain-car> -DWORK=<scratch folder>): each
# one fails with a message that names the flag and the value, before any stage runs (no expert/ folder appears).
# Values that once meant "unset" (-1 for the step counts, the risk level, the constraint's learning rate and KL
# bound) are among them: an unset flag is an absent flag.
file(REMOVE_RECURSE "${WORK}")
include("${CMAKE_CURRENT_LIST_DIR}/../run_capture.cmake")

set(run --stage all --seed 1 --quiet --out "${WORK}")
set(cases
    "--expert-steps|-1|--expert-steps must be positive, got -1"
    "--il-steps|0|--il-steps must be positive, got 0"
    "--tl-steps|-1|--tl-steps must be positive, got -1"
    "--risk-level|-1|--risk-level must lie in \\(0, 1\\], got -1"
    "--risk-level|nan|--risk-level must lie in \\(0, 1\\], got nan"
    "--risk-level|1.5|--risk-level must lie in \\(0, 1\\], got 1.5"
    "--constraint-lr|-1|--constraint-lr must be positive and finite, got -1"
    "--constraint-kl-bound|-1|--constraint-kl-bound must be positive and finite, got -1"
    "--constraint-kl-bound|inf|--constraint-kl-bound must be positive and finite, got inf"
    "--constraint-prior-weight|-0.5|--constraint-prior-weight must be non-negative and finite, got -0.5"
    "--constraint-prior-weight|nan|--constraint-prior-weight must be non-negative and finite, got nan"
    "--expert-batch|-1|--expert-batch must be non-negative and finite, got -1"
    "--threads|0|--threads must be at least 1, got 0"
    "--constraint-columns|0,2|--constraint-columns column 2 is outside the observation's \\[0, 2\\)"
    "--negatives|-1|--negatives must be non-negative, got -1"
    "--negative-sigma|0|--negative-sigma must be positive and finite, got 0"
    "--negative-radius|nan|--negative-radius must be non-negative and finite, got nan"
    "--negative-weight|-2|--negative-weight must be non-negative and finite, got -2"
    "--constraint-average|1.5|--constraint-average must lie in \\[0, 1\\], got 1.5"
    "--risk-grid|0.5,1.5|--risk-grid '0.5,1.5': '1.5' is not a risk level in \\(0, 1\\]"
    "--risk-grid|0.3,0.3|--risk-grid '0.3,0.3': '0.3' is given twice"
    "--tuning-seed|7|--tuning-seed is the seed of --risk-grid's runs: give both")
foreach(case IN LISTS cases)
  # A case is "flag|value|pattern".
  string(REGEX MATCH "^([^|]*)[|]([^|]*)[|](.*)$" _ "${case}")
  set(flag "${CMAKE_MATCH_1}")
  set(value "${CMAKE_MATCH_2}")
  set(pattern "${CMAKE_MATCH_3}")
  dial_expect_failure("${pattern}" "${flag} ${value}" "${PROGRAM}" ${run} ${flag} ${value})
  if(EXISTS "${WORK}/expert")
    message(FATAL_ERROR "${flag} ${value} was rejected only after the expert stage had started")
  endif()
endforeach()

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
