# --constraint-input (run by CTest with -DPROGRAM=<dial-mountain-car> -DWORK=<scratch folder>): the il stage
# records its choice in il/constraint_input.txt, tl takes it (the state-only constraint has 2 inputs, not 3, so a
# tl stage that ignored the file would fail on the width), a conflicting --constraint-input and a malformed file
# fail with a message naming the value.
file(REMOVE_RECURSE "${WORK}")
set(tiny --seed 1 --eval-episodes 1 --quiet --out "${WORK}")

include("${CMAKE_CURRENT_LIST_DIR}/../run_capture.cmake")

dial_run_capture(output rc "${PROGRAM}" --stage all --expert-steps 2000 --il-steps 2000 --tl-steps 2000
                 --expert-demos 12 --constraint-input state ${tiny})
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "the run with --constraint-input state failed (exit ${rc})")
endif()
file(READ "${WORK}/il/constraint_input.txt" recorded)
if(NOT recorded STREQUAL "state\n")
  message(FATAL_ERROR "il/constraint_input.txt holds '${recorded}', expected 'state'")
endif()

dial_run_capture(output rc "${PROGRAM}" --stage tl --tl-steps 2000 ${tiny})
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "tl without --constraint-input did not take the il stage's input (exit ${rc})")
endif()

dial_run_capture(output rc "${PROGRAM}" --stage tl --tl-steps 2000 --constraint-input state_action ${tiny})
if(rc EQUAL 0 OR NOT output MATCHES "--constraint-input state_action differs from the il stage's state")
  message(FATAL_ERROR "a conflicting --constraint-input was not rejected")
endif()

file(WRITE "${WORK}/il/constraint_input.txt" "sideways\n")
dial_run_capture(output rc "${PROGRAM}" --stage tl --tl-steps 2000 ${tiny})
if(rc EQUAL 0 OR NOT output MATCHES "unknown constraint input 'sideways'")
  message(FATAL_ERROR "a malformed il/constraint_input.txt was not rejected")
endif()
