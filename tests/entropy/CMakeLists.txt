dial_add_test(test-entropy SOURCES test_knn_entropy.cpp test_knn_gradients.cpp LIBRARIES dial_test_allocations)
# Eigen checks its own heap use inside set_is_malloc_allowed(false) (assert builds); defined for the whole program
# so that Eigen's inline functions agree across its sources.
target_compile_definitions(test-entropy PRIVATE EIGEN_RUNTIME_NO_MALLOC)
