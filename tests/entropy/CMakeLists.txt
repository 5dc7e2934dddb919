dial_add_test(test-entropy SOURCES test_knn_entropy.cpp test_knn_gradients.cpp)
