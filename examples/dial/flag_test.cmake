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
if(NOT rejected EQUAL 25)
  message(FATAL_ERROR "${rejected} flag cases ran, not 25")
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

# An output folder that cannot be made (its parent is a file): an error naming it, not a crash.
file(MAKE_DIRECTORY "${WORK}")
file(WRITE "${WORK}/a-file" "")
dial_expect_failure("cannot create the output folder '[^']*a-file/out/expert'" "an --out under a file" "${PROGRAM}"
                    --stage all --seed 1 --quiet --out "${WORK}/a-file/out")
