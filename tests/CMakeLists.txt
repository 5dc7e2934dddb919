find_package(Catch2 2.13 REQUIRED)
include(Catch)

# dial_add_test(<name> SOURCES <files...> [LIBRARIES <targets...>])
# One executable per module, a few source files each; every Catch2 test case becomes a CTest test.
function(dial_add_test name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBRARIES" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  # One translation unit per test program (CMake's unity build): the sources of a module instantiate the same
  # heavy templates (Eigen's products, the networks, the constraint models), so compiling them together does that
  # work once. Every test program, g++ 12 Release, -j2 on 2 cores, no ccache: 279 s, against 410 s source by
  # source. The sources of a module therefore must not define the same names at file scope (shared helpers go
  # in a header of the module). DIAL_UNITY_TESTS=OFF compiles each source on its own (the same tests).
  if(DIAL_UNITY_TESTS)
    set_target_properties(${name} PROPERTIES UNITY_BUILD ON UNITY_BUILD_MODE BATCH UNITY_BUILD_BATCH_SIZE 0)
  endif()
  target_link_libraries(${name} PRIVATE dial::dial dial_warnings Catch2::Catch2WithMain ${ARG_LIBRARIES})
  target_compile_definitions(${name} PRIVATE DIAL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  # tests/support: the temporary files of every module (temp_path.hpp) and the allocation counter.
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
  set(spec "")
  if(DIAL_SKIP_HEAVY_TESTS)
    # ~[.] too: a test spec replaces Catch2's default one, so "~[heavy]" alone also listed the hidden [.] test
    # cases (the [timing] runs, 240 s of the sanitizer tree).
    set(spec "~[heavy]~[.]")
  endif()
  # --warn NoTests: a CTest test whose filter matches no test case fails instead of passing with nothing run.
  # Catch2's discovery splits a test case name at ';' (a CMake list separator) into two filters that match
  # nothing: eleven test cases named with ';' were reported as passed without being run before this flag
  # (their names now use ',').
  catch_discover_tests(${name} TEST_SPEC ${spec} EXTRA_ARGS --warn NoTests TEST_PREFIX "${name}: "
                       PROPERTIES LABELS "${name}")
  # The discovery above cannot tell a program that lists no test case (one that stops at start-up) from one
  # that has none: this test can (list_check.cmake).
  add_test(NAME "${name}: starts and lists its test cases"
           COMMAND ${CMAKE_COMMAND} -DPROGRAM=$<TARGET_FILE:${name}> -P ${PROJECT_SOURCE_DIR}/tests/list_check.cmake)
  set_tests_properties("${name}: starts and lists its test cases" PROPERTIES LABELS "${name}")
endfunction()

# The one allocation counter of the no-allocation tests (tests/support/allocation_counter.hpp): an object library,
# so that its replacements of operator new/delete (and, on glibc without sanitizers, malloc) are linked into every
# test binary that names it in LIBRARIES, and compiled with that build's flags.
add_library(dial_test_allocations OBJECT support/allocation_counter.cpp)
target_include_directories(dial_test_allocations PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/support)
target_compile_features(dial_test_allocations PUBLIC cxx_std_20)
target_link_libraries(dial_test_allocations PRIVATE dial_warnings)

# Every module keeps its tests in tests/<module>/ with its own CMakeLists.txt.
file(GLOB dial_test_dirs LIST_DIRECTORIES true RELATIVE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/*)
list(SORT dial_test_dirs)
foreach(dir IN LISTS dial_test_dirs)
  if(IS_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/${dir} AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
