# dial-ppo: PPO-Lagrangian with the true cost on CartPole swing-up and MountainCar (issue 5 acceptance runs).
dial_add_example(dial-ppo SOURCES main.cpp)
if(DIAL_BUILD_TESTS)
  # Flag values out of their domain are rejected, naming flag and value, before any training (under a second).
  add_test(NAME "dial-ppo: bad flag values are rejected"
           COMMAND ${CMAKE_COMMAND} -DPROGRAM=$<TARGET_FILE:dial-ppo> -P ${CMAKE_CURRENT_SOURCE_DIR}/flag_test.cmake)
  set_tests_properties("dial-ppo: bad flag values are rejected" PROPERTIES TIMEOUT 120)
endif()
