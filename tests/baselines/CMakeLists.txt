# Tests of include/dial/algorithms/baselines: the MERL reward loss (central differences, a synthetic expert
# region), MERL and MECL drivers on a tiny BasicNav (seeded, bit-identical), configuration errors, the MERL
# parameter files (reward model, observation statistics) and the strict JSON reader of dial-reproduce.
dial_add_test(test-baselines SOURCES test_baselines.cpp test_baselines_io.cpp test_json_reader.cpp
              LIBRARIES dial_test_allocations)
