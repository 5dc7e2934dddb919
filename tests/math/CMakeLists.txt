dial_add_test(test-math SOURCES allocation_counter.cpp test_special.cpp test_beta.cpp test_beta_accuracy.cpp)
