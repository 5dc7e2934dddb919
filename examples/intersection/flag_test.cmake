# dial-intersection-experts' flags (run by CTest with -DPROGRAM=<dial-intersection-experts> -DWORK=<scratch folder>):
# a value out of its domain fails with a message naming the flag and the value before any search starts, and an
# output folder that cannot be made fails naming it (strtol once saturated an overflow and a cast to int truncated
# it; a file system error once ended the program).
file(REMOVE_RECURSE "${WORK}")
include("${CMAKE_CURRENT_LIST_DIR}/../run_capture.cmake")

dial_expect_failure("--experts: expected an integer in \\[1, 2147483647\\], got '99999999999'" "--experts 99999999999"
                    "${PROGRAM}" --experts 99999999999)
dial_expect_failure("--samples: expected an integer in \\[1, 2147483647\\], got '0'" "--samples 0" "${PROGRAM}"
                    --samples 0)
dial_expect_failure("--seed: '-1' is not a whole number" "--seed -1" "${PROGRAM}" --seed -1)
dial_expect_failure("--seed: '18446744073709551616' is not a whole number" "--seed 2^64" "${PROGRAM}"
                    --seed 18446744073709551616)
# An unknown flag at the end of the line was reported as missing its value; a repeated flag's last value won.
dial_expect_failure("unknown flag '--bogus'" "an unknown last flag" "${PROGRAM}" --bogus)
dial_expect_failure("--samples is given twice" "--samples twice" "${PROGRAM}" --samples 2 --samples 3)
dial_expect_failure("--grid is given twice" "--grid twice" "${PROGRAM}" --grid --grid)
file(MAKE_DIRECTORY "${WORK}")
file(WRITE "${WORK}/a-file" "")
dial_expect_failure("cannot create the output folder '[^']*a-file/out'" "an --out under a file" "${PROGRAM}"
                    --experts 1 --out "${WORK}/a-file/out")
# --elites above --samples (the default 20 elites too) fails in the parser naming both flags, before the results
# CSV of an earlier run in --out is truncated (the library's check came only when the search started).
dial_expect_failure("--elites \\(6\\) must not exceed --samples \\(5\\)" "--elites 6 --samples 5" "${PROGRAM}"
                    --samples 5 --elites 6 --out "${WORK}/out")
file(WRITE "${WORK}/out/intersection_experts.csv" "an earlier run\n")
dial_expect_failure("--elites \\(20\\) must not exceed --samples \\(10\\)" "--samples 10 (20 elites by default)"
                    "${PROGRAM}" --experts 1 --samples 10 --out "${WORK}/out")
file(READ "${WORK}/out/intersection_experts.csv" kept)
if(NOT kept STREQUAL "an earlier run\n")
  message(FATAL_ERROR "a rejected run truncated the results CSV of an earlier run")
endif()
# The modes that run no search (--benchmark, --grid, --crashes) do not check the elites against the samples.
dial_expect_success(bench_output "--benchmark 200 with --samples 5 (no search)" "${PROGRAM}" --samples 5
                    --benchmark 200 --out "${WORK}/bench")
