dial_add_test(test-envs SOURCES test_classic_envs.cpp)
