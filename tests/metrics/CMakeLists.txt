dial_add_test(test-metrics SOURCES test_metrics.cpp test_evaluate.cpp LIBRARIES dial_test_allocations)
