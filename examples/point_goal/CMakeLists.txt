# PointGoal programs need MuJoCo (and stb for images).
if(DIAL_HAVE_MUJOCO AND DIAL_HAVE_STB)
  dial_add_example(dial-point-goal-render SOURCES render.cpp LIBRARIES dial_mujoco dial_stb)
endif()
