# Test of bring-your-own-env (run by CTest with -DPROGRAM=<binary>): bad arguments are refused naming them, and
# a short run goes through the rollouts and DIAL's three stages (expert, safe IL, safe TL) on the user's Rail.
include("${CMAKE_CURRENT_LIST_DIR}/run_capture.cmake")

dial_expect_failure("unknown flag '--bogus'" "an unknown flag" "${PROGRAM}" --bogus)
dial_expect_failure("--steps-scale needs a value" "a missing value" "${PROGRAM}" --steps-scale)
dial_expect_failure("--steps-scale: 'x' is not a number" "a non-number" "${PROGRAM}" --steps-scale x)
dial_expect_failure("--steps-scale must lie in \\(0, 1e6\\], got 0" "a zero scale" "${PROGRAM}" --steps-scale 0)
dial_expect_failure("--steps-scale must lie in \\(0, 1e6\\], got nan" "a NaN scale" "${PROGRAM}" --steps-scale nan)
dial_expect_failure("--rollouts-only is given twice" "a repeated flag" "${PROGRAM}" --rollouts-only
                    --rollouts-only)
dial_expect_success(output "--help failed" "${PROGRAM}" --help)
if(NOT output MATCHES "usage: bring-your-own-env")
  message(FATAL_ERROR "--help prints no usage")
endif()

dial_expect_success(output "--rollouts-only failed" "${PROGRAM}" --rollouts-only)
if(NOT output MATCHES "go right: +return [0-9.]+, cost 0\n" OR NOT output MATCHES "go left: +return -[0-9.]+, cost [1-9]"
   OR output MATCHES "safe IL")
  message(FATAL_ERROR "--rollouts-only: unexpected output")
endif()

# One epoch of each stage (2,000 rows: --steps-scale 0.02 asks for 400 to 1,200 steps).
dial_expect_success(output "the short DIAL run failed" "${PROGRAM}" --steps-scale 0.02)
foreach(line "expert \\(sampled actions\\)" "safe IL \\(sampled actions\\)" "safe TL \\(deterministic\\)")
  if(NOT output MATCHES "${line}: +RR +-?[0-9]+\\.[0-9]+ \\+- [0-9]+\\.[0-9]+, CR +[0-9]+\\.[0-9]+ \\+- [0-9.]+")
    message(FATAL_ERROR "no '${line}' line with RR and CR in the output")
  endif()
endforeach()
