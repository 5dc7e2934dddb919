# Tests of include/dial/constraint: gradients by central differences, importance weights, the synthetic
# inverse-learning check, no allocation, bad input, parameter files and seeded determinism.
dial_add_test(test-constraint SOURCES test_constraint_models.cpp test_inverse_update.cpp allocation_counter.cpp)
