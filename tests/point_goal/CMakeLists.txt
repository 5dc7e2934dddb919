# PointGoal needs MuJoCo (libmujoco-dev); its tests are built only when it was found.
if(DIAL_HAVE_MUJOCO)
  dial_add_test(test-point-goal SOURCES test_point_goal.cpp LIBRARIES dial_mujoco)
endif()
