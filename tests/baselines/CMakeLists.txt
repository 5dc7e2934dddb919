# Tests of include/dial/algorithms/baselines: the MERL reward loss (central differences, a synthetic expert
# region), MERL and MECL drivers on a tiny BasicNav (seeded, bit-identical), configuration errors.
dial_add_test(test-baselines SOURCES test_baselines.cpp)
