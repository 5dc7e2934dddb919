dial_add_test(test-core SOURCES test_core.cpp test_concepts.cpp)
