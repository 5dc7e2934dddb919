# Tests of include/dial/nn: gradients by central differences, Adam by hand, parameter files, no allocation.
# Every TU sees no_allocation.hpp first (EIGEN_RUNTIME_NO_MALLOC and a throwing eigen_assert), so the
# allocation guards work in Release builds as well and all TUs share one Eigen configuration.
dial_add_test(test-nn SOURCES test_nn_layers.cpp test_nn_policy.cpp LIBRARIES dial_test_allocations)
target_compile_options(test-nn PRIVATE -include ${CMAKE_CURRENT_SOURCE_DIR}/no_allocation.hpp)
