# Tests of include/dial/rl: GAE by hand, safety weight, surrogate by central differences, collector, learning.
# The nn tests' allocation guards are shared: no_allocation.hpp is force-included into every TU.
dial_add_test(test-rl SOURCES test_rl.cpp test_rl_learning.cpp test_cart_pole_features.cpp ${PROJECT_SOURCE_DIR}/tests/nn/allocation_counter.cpp)
target_compile_options(test-rl PRIVATE -include ${PROJECT_SOURCE_DIR}/tests/nn/no_allocation.hpp)
