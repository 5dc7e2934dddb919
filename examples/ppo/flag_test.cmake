# dial-ppo's flags (run by CTest with -DPROGRAM=<dial-ppo>): a value out of its domain or not a number fails with a
# message naming the flag and the value, before any training (run_all's header line, "...: d = ..., N steps per
# seed, ...", is not printed). -1 once meant "the default" for most of these; an unset flag is now an absent flag.
include("${CMAKE_CURRENT_LIST_DIR}/../run_capture.cmake")

# dial_expect_failure, and the failure came before training started.
function(expect_rejected_before_training pattern what)
  dial_run_capture(output rc ${ARGN})
  if(rc EQUAL 0 OR NOT output MATCHES "${pattern}")
    message(FATAL_ERROR "${what} was not rejected (exit ${rc})")
  endif()
  if(output MATCHES "steps per seed")
    message(FATAL_ERROR "${what} was rejected only after training had started")
  endif()
endfunction()

set(cases
    "--budget|-3|--budget must be non-negative and finite, got -3"
    "--budget|nan|--budget must be non-negative and finite, got nan"
    "--steps|-1|--steps must be positive, got -1"
    "--steps|10k|--steps: '10k' is not a whole number"
    "--initial-std|0|--initial-std must be positive and finite, got 0"
    "--output-gain|-1|--output-gain must be positive and finite, got -1"
    "--entropy-coef|-0.01|--entropy-coef must be non-negative and finite, got -0.01"
    "--target-kl|-1|--target-kl must be non-negative and finite, got -1"
    "--kappa-lr|x|--kappa-lr: 'x' is not a number"
    "--kappa-lr|0|--kappa-lr must be positive and finite, got 0"
    "--seeds|0|--seeds must be positive, got 0"
    "--first-seed|-2|--first-seed: '-2' is not a whole number"
    "--shaping|-1|--shaping must be non-negative and finite, got -1")
foreach(case IN LISTS cases)
  string(REGEX MATCH "^([^|]*)[|]([^|]*)[|](.*)$" _ "${case}")
  set(steps --steps 4000)
  if(CMAKE_MATCH_1 STREQUAL "--steps")
    set(steps)  # a flag is given once
  endif()
  expect_rejected_before_training("${CMAKE_MATCH_3}" "${CMAKE_MATCH_1} ${CMAKE_MATCH_2}" "${PROGRAM}" ${steps}
                                  ${CMAKE_MATCH_1} ${CMAKE_MATCH_2})
endforeach()

# A flag given twice, or the two settings of one switch together: once the last one won silently.
expect_rejected_before_training("--steps is given twice" "--steps twice" "${PROGRAM}" --steps 4000 --steps 300)
expect_rejected_before_training("--kl-per-minibatch and --kl-per-epoch exclude each other"
                                "--kl-per-minibatch with --kl-per-epoch" "${PROGRAM}" --steps 4000 --kl-per-minibatch
                                --kl-per-epoch)
# An empty --save wrote no policy and exited 0.
dial_expect_empty_value("--save '' names no file prefix" "${CMAKE_CURRENT_BINARY_DIR}" "${PROGRAM}" --save
                        --steps 4000)

# A --save prefix in a folder that does not exist once failed after every seed had trained.
expect_rejected_before_training("--save '[^']*/no-folder/seed': the folder '[^']*/no-folder' does not exist"
                                "--save in a missing folder" "${PROGRAM}" --steps 4000 --save
                                "${CMAKE_CURRENT_BINARY_DIR}/no-folder/seed")
# A flag of the other environment (CartPole is the default --env): once misapplied (--shaping on the cart's state,
# printed as energy shaping) or ignored (--raw-angle with MountainCar).
foreach(case "--shaping;1e5|--shaping applies to --env mountaincar only, got --env cartpole"
             "--energy-gain|--energy-gain applies to --env mountaincar only, got --env cartpole"
             "--env;mountaincar;--raw-angle|--raw-angle applies to --env cartpole only, got --env mountaincar")
  string(REGEX MATCH "^([^|]*)[|](.*)$" _ "${case}")
  expect_rejected_before_training("${CMAKE_MATCH_2}" "${CMAKE_MATCH_1}" "${PROGRAM}" --steps 4000 ${CMAKE_MATCH_1})
endforeach()
