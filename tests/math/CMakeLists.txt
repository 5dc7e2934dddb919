dial_add_test(test-math SOURCES test_special.cpp test_beta.cpp test_beta_accuracy.cpp LIBRARIES dial_test_allocations)
# Eigen's own allocations go through malloc, not operator new: with this definition (in every TU of the binary,
# so no ODR split) a test can forbid them; the check is an eigen_assert, active in the Debug/sanitizer pass.
target_compile_definitions(test-math PRIVATE EIGEN_RUNTIME_NO_MALLOC)
