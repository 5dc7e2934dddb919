# --constraint-input and --constraint-columns (run by CTest with -DPROGRAM=<dial-mountain-car> -DWORK=<scratch
# folder>): the il stage records its choice in il/constraint_input.txt, tl takes it (the constraint on the position
# alone has 1 input, not 2 (state) or 3 (state_action), so a tl stage that ignored either line would fail on the
# width), a conflicting flag and a malformed file fail with a message naming the value, and so do malformed
# columns.
file(REMOVE_RECURSE "${WORK}")
set(tiny --seed 1 --eval-episodes 1 --quiet --out "${WORK}")

include("${CMAKE_CURRENT_LIST_DIR}/../run_capture.cmake")

dial_run_capture(output rc "${PROGRAM}" --stage all --expert-steps 2000 --il-steps 2000 --tl-steps 2000
                 --expert-demos 12 --constraint-input state --constraint-columns 0 ${tiny})
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "the run with --constraint-input state --constraint-columns 0 failed (exit ${rc})")
endif()
file(READ "${WORK}/il/constraint_input.txt" recorded)
if(NOT recorded STREQUAL "state\ncolumns 0\n")
  message(FATAL_ERROR "il/constraint_input.txt holds '${recorded}', expected 'state' and 'columns 0'")
endif()

dial_run_capture(output rc "${PROGRAM}" --stage tl --tl-steps 2000 ${tiny})
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "tl without --constraint-input did not take the il stage's input (exit ${rc})")
endif()

dial_expect_failure("--constraint-input state_action differs from the il stage's state"
                    "a conflicting --constraint-input"
                    "${PROGRAM}" --stage tl --tl-steps 2000 --constraint-input state_action ${tiny})
dial_expect_failure("--constraint-columns 1 differs from the il stage's columns"
                    "a conflicting --constraint-columns"
                    "${PROGRAM}" --stage tl --tl-steps 2000 --constraint-columns 1 ${tiny})
file(WRITE "${WORK}/il/constraint_input.txt" "state\ncolumn 0\n")
dial_expect_failure("malformed second line 'column 0'" "a malformed columns line in il/constraint_input.txt"
                    "${PROGRAM}" --stage tl --tl-steps 2000 ${tiny})

# Columns that are not columns stop il before it trains (columns outside the observation: flag_test.cmake).
dial_expect_failure("'0-' is not a column or a range a-b" "a malformed --constraint-columns"
                    "${PROGRAM}" --stage il --il-steps 2000 --constraint-columns 0- ${tiny})

file(WRITE "${WORK}/il/constraint_input.txt" "sideways\n")
dial_expect_failure("unknown constraint input 'sideways'" "a malformed il/constraint_input.txt"
                    "${PROGRAM}" --stage tl --tl-steps 2000 ${tiny})
