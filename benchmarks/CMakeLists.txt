# Every benchmarks/bench_<name>.cpp becomes the target bench-<name> (Google Benchmark, its own main).
if(NOT DIAL_HAVE_BENCHMARK)
  message(STATUS "Google Benchmark not found (apt-get install libbenchmark-dev): benchmarks are not built")
  return()
endif()
file(GLOB dial_bench_sources RELATIVE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp)
list(SORT dial_bench_sources)
foreach(source IN LISTS dial_bench_sources)
  string(REGEX REPLACE "^bench_(.*)\\.cpp$" "\\1" stem "${source}")
  string(REPLACE "_" "-" stem "${stem}")
  add_executable(bench-${stem} ${source})
  target_link_libraries(bench-${stem} PRIVATE dial::dial dial_warnings benchmark::benchmark_main)
endforeach()
# bench-envs also times PointGoal when MuJoCo is present.
if(TARGET bench-envs AND DIAL_HAVE_MUJOCO)
  target_link_libraries(bench-envs PRIVATE dial_mujoco)
  target_compile_definitions(bench-envs PRIVATE DIAL_BENCH_MUJOCO=1)
endif()

