# Tests of include/dial/rl: GAE by hand, safety weight, surrogate by central differences, collector, learning.
# The nn tests' Eigen configuration (no_allocation.hpp) is force-included into every TU; the allocation counter is
# tests/support's.
dial_add_test(test-rl SOURCES test_rl.cpp test_rl_learning.cpp test_cart_pole_features.cpp LIBRARIES dial_test_allocations)
target_compile_options(test-rl PRIVATE -include ${PROJECT_SOURCE_DIR}/tests/nn/no_allocation.hpp)
