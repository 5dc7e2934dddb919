# PointGoal needs MuJoCo (libmujoco-dev); its tests are built only when it was found. The render test also needs stb.
if(DIAL_HAVE_MUJOCO)
  set(libs dial_mujoco dial_test_allocations)
  if(DIAL_HAVE_STB)
    list(APPEND libs dial_stb)
  endif()
  dial_add_test(test-point-goal SOURCES test_point_goal.cpp LIBRARIES ${libs})
endif()
