# PointGoal programs need MuJoCo (and stb for images); dial-point-goal also CLI11 and HDF5 (as the classic programs).
if(DIAL_HAVE_MUJOCO AND DIAL_HAVE_STB)
  dial_add_example(dial-point-goal-render SOURCES render.cpp LIBRARIES dial_mujoco dial_stb)
endif()
if(DIAL_HAVE_MUJOCO AND DIAL_HAVE_CLI11 AND DIAL_HAVE_HDF5)
  set(dial_point_goal_libraries dial_mujoco CLI11::CLI11 dial_hdf5)
  if(DIAL_HAVE_STB)
    list(APPEND dial_point_goal_libraries dial_stb)
  endif()
  dial_add_example(dial-point-goal SOURCES dial_point_goal.cpp LIBRARIES ${dial_point_goal_libraries})
endif()
if(TARGET dial-point-goal AND DIAL_BUILD_TESTS)
  # The documented defaults (docs/algorithms.md, "The programs"): the paper's N_E = 500 demonstrations, 40 more
  # written by the expert stage for the held-out check, which runs after every 10th safe-IL epoch. Release pass
  # only, as the other example tests.
  add_test(NAME "point_goal: default demonstrations" COMMAND dial-point-goal --help)
  set_tests_properties("point_goal: default demonstrations" PROPERTIES LABELS "mujoco"
                       PASS_REGULAR_EXPRESSION
                       "--demos INT=500 [^\n]*\n *--expert-demos INT=540 [^\n]*\n *--check-every INT=10 ")
  # Safe TL clips the cost term by default on PointGoal, and --tl-cost-term unclipped overrides it (tiny budgets,
  # about 30 s).
  add_test(NAME "point_goal: safe TL clips the cost term by default"
           COMMAND ${CMAKE_COMMAND} -DPROGRAM=$<TARGET_FILE:dial-point-goal>
                   -DWORK=${CMAKE_CURRENT_BINARY_DIR}/cost-term-test -P ${CMAKE_CURRENT_SOURCE_DIR}/cost_term_test.cmake)
  set_tests_properties("point_goal: safe TL clips the cost term by default" PROPERTIES LABELS "mujoco" TIMEOUT 300)
endif()
if(TARGET dial-point-goal-render AND DIAL_BUILD_TESTS)
  # --steps beyond the episode (PointGoal truncates at 500 steps): the steps actually taken are reported, and that
  # the episode ended before --steps (the requested count was once printed as if it had run).
  add_test(NAME "point_goal: render reports the steps taken"
           COMMAND dial-point-goal-render --seed 1 --steps 2000 --out ${CMAKE_CURRENT_BINARY_DIR}/render-test.png)
  set_tests_properties("point_goal: render reports the steps taken" PROPERTIES LABELS "mujoco" TIMEOUT 60
                       PASS_REGULAR_EXPRESSION "seed 1, 500 steps \\(the episode ended there; --steps 2000 asked")
  # A repeated flag (its last value once won) and an unknown last flag (once "needs a value") are refused.
  add_test(NAME "point_goal: render refuses a repeated flag"
           COMMAND dial-point-goal-render --steps 1 --steps 2 --out ${CMAKE_CURRENT_BINARY_DIR}/render-twice.png)
  set_tests_properties("point_goal: render refuses a repeated flag" PROPERTIES LABELS "mujoco" TIMEOUT 60
                       PASS_REGULAR_EXPRESSION "--steps is given twice")
  add_test(NAME "point_goal: render names an unknown last flag" COMMAND dial-point-goal-render --bogus)
  set_tests_properties("point_goal: render names an unknown last flag" PROPERTIES LABELS "mujoco" TIMEOUT 60
                       FAIL_REGULAR_EXPRESSION "needs a value" PASS_REGULAR_EXPRESSION "unknown flag '--bogus'")
  # An --out in a folder that does not exist is refused while the flags are read.
  add_test(NAME "point_goal: render refuses an --out in a missing folder"
           COMMAND dial-point-goal-render --out ${CMAKE_CURRENT_BINARY_DIR}/no-folder/render.png --steps 10)
  set_tests_properties("point_goal: render refuses an --out in a missing folder" PROPERTIES LABELS "mujoco"
                       TIMEOUT 60 PASS_REGULAR_EXPRESSION "the folder '[^']*/no-folder' does not exist")
endif()
