# Tests of include/dial/algorithms: statistics by hand, configuration errors, seeded SafeIL / SafeTL / expert runs.
dial_add_test(test-algorithms SOURCES test_algorithms.cpp LIBRARIES dial_test_allocations)
