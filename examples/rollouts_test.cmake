# dial-rollouts' flags (run by CTest with -DPROGRAM=<dial-rollouts>): a value out of its type's range or not a
# number fails with a message naming the flag and the value (a 32-bit wrap once turned --episodes 4294967297 into
# one episode and --seed 3000000000 into another seed), and a small valid run prints its seed and episode count.
include("${CMAKE_CURRENT_LIST_DIR}/run_capture.cmake")

foreach(case "--episodes|4294967297|--episodes: '4294967297' is not a whole number in range"
             "--episodes|10k|--episodes: '10k' is not a whole number in range"
             "--episodes|0|--episodes must be positive, got 0"
             "--episodes|-3|--episodes must be positive, got -3"
             "--seed|-1|--seed: '-1' is not a whole number in range"
             "--seed|18446744073709551616|--seed: '18446744073709551616' is not a whole number in range")
  string(REGEX MATCH "^([^|]*)[|]([^|]*)[|](.*)$" _ "${case}")
  dial_expect_failure("${CMAKE_MATCH_3}" "${CMAKE_MATCH_1} ${CMAKE_MATCH_2}" "${PROGRAM}" ${CMAKE_MATCH_1}
                      ${CMAKE_MATCH_2})
endforeach()
dial_expect_failure("unknown flag '--episode'" "an unknown flag" "${PROGRAM}" --episode 2)
dial_expect_failure("--seed needs a value" "a flag without its value" "${PROGRAM}" --seed)
# An unknown flag at the end of the line was reported as missing its value; a repeated flag's last value won.
dial_expect_failure("unknown flag '--bogus'" "an unknown last flag" "${PROGRAM}" --bogus)
dial_expect_failure("--episodes is given twice" "a repeated flag" "${PROGRAM}" --episodes 1 --episodes 2)

# A seed above INT_MAX (once refused) and above 2^32 is taken as given.
dial_expect_success(output "a small run" "${PROGRAM}" --episodes 2 --seed 18446744073709551615)
if(NOT output MATCHES "2 episodes per row, seed 18446744073709551615\n")
  message(FATAL_ERROR "the small run did not report 2 episodes and seed 18446744073709551615")
endif()
foreach(row "MountainCar +uniform random" "CartPole +energy pumping" "BasicNav +around the hazard")
  if(NOT output MATCHES "${row} +-?[0-9]")
    message(FATAL_ERROR "the small run printed no row '${row}'")
  endif()
endforeach()
