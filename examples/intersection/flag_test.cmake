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
file(MAKE_DIRECTORY "${WORK}")
file(WRITE "${WORK}/a-file" "")
dial_expect_failure("cannot create the output folder '[^']*a-file/out'" "an --out under a file" "${PROGRAM}"
                    --experts 1 --out "${WORK}/a-file/out")
