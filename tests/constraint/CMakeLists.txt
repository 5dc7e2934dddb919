# Tests of include/dial/constraint: gradients by central differences, importance weights, the synthetic
# inverse-learning check, no allocation, bad input, parameter files and seeded determinism.
dial_add_test(test-constraint SOURCES test_constraint_models.cpp test_inverse_update.cpp
              LIBRARIES dial_test_allocations)
# Eigen's own allocations go through malloc, not operator new: with this definition (in every TU of the binary,
# so no ODR split) the no-allocation test forbids them; the check is an eigen_assert, active in the Debug/sanitizer
# pass, where malloc itself is not counted.
target_compile_definitions(test-constraint PRIVATE EIGEN_RUNTIME_NO_MALLOC)
