# A tiny downstream project that vendors dial with add_subdirectory (its tests and examples stay off).
cmake_minimum_required(VERSION 3.21)
project(dial_subproject LANGUAGES CXX)
add_subdirectory(${DIAL_SOURCE_DIR} dial)
if(DIAL_BUILD_TESTS OR DIAL_BUILD_EXAMPLES OR DIAL_BUILD_BENCHMARKS)
  message(FATAL_ERROR "dial's tests/examples/benchmarks must be OFF when dial is not the top-level project")
endif()
add_executable(app ../app.cpp)
target_link_libraries(app PRIVATE dial::dial)
