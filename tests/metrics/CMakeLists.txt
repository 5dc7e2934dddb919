dial_add_test(test-metrics SOURCES test_metrics.cpp test_evaluate.cpp allocation_counter.cpp)
