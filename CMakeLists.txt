cmake_minimum_required(VERSION 3.21)
project(dial VERSION 0.1.0 DESCRIPTION "Distributional inverse constraint learning and safe transfer (DIAL)"
        LANGUAGES CXX)

option(DIAL_BUILD_TESTS "Build dial's tests" ${PROJECT_IS_TOP_LEVEL})
option(DIAL_BUILD_EXAMPLES "Build dial's example programs" ${PROJECT_IS_TOP_LEVEL})
option(DIAL_BUILD_BENCHMARKS "Build dial's benchmarks (needs Google Benchmark)" ${PROJECT_IS_TOP_LEVEL})
option(DIAL_HEADER_CHECK "Compile every public header on its own (part of the tests)" ON)
option(DIAL_WERROR "Treat compiler warnings as errors in dial's own targets" OFF)
option(DIAL_NATIVE_ARCH "Compile dial's own targets with -march=native (tests, examples, benchmarks)" OFF)
option(DIAL_SKIP_HEAVY_TESTS "Skip tests tagged [heavy] (used for the sanitizer build)" OFF)
option(DIAL_UNITY_TESTS "Compile each test program as one translation unit (CMake unity build; faster cold builds)" ON)
option(DIAL_CLANG_CHECK "With tests and examples: also compile a few of them with clang++ -fsyntax-only (a test)" ON)
option(DIAL_BUILD_FUZZERS "With tests: build the libFuzzer harnesses of the file readers (clang++ only; tests/fuzz)" OFF)

list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")

if(PROJECT_IS_TOP_LEVEL AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  find_program(DIAL_CCACHE ccache)
  if(DIAL_CCACHE)
    set(CMAKE_CXX_COMPILER_LAUNCHER "${DIAL_CCACHE}")
  endif()
endif()

# Required dependencies (propagated to users through dial::dial).
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Boost 1.74 REQUIRED)
# Debian's nanoflann 1.4.3 reports itself as 1.4.2: ask for no version (DESIGN 6).
find_package(nanoflann REQUIRED)
# dial::set_threads' pool (core/parallel.hpp) uses std::thread.
find_package(Threads REQUIRED)

include(GNUInstallDirs)  # before the target: its install interface uses CMAKE_INSTALL_INCLUDEDIR

add_library(dial INTERFACE)
add_library(dial::dial ALIAS dial)
target_include_directories(dial INTERFACE $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
                                          $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_compile_features(dial INTERFACE cxx_std_20)
target_link_libraries(dial INTERFACE Eigen3::Eigen Boost::headers nanoflann::nanoflann Threads::Threads)

# Warnings for dial's own targets (tests, examples, benchmarks); never imposed on users.
add_library(dial_warnings INTERFACE)
target_compile_options(dial_warnings INTERFACE -Wall -Wextra -Wpedantic $<$<BOOL:${DIAL_WERROR}>:-Werror>
                                               $<$<BOOL:${DIAL_NATIVE_ARCH}>:-march=native>
                                               # g++ 12 reports spurious (maybe-)uninitialized and array-bounds
                                               # warnings inside avx512fintrin.h when Eigen's AVX-512 kernels are
                                               # inlined (the intrinsics' deliberately undefined __Y operand, GCC
                                               # bug 105593; partial packet loads of small fixed-size vectors).
                                               # Only the -march=native build sees them; the default build keeps
                                               # every warning.
                                               $<$<AND:$<BOOL:${DIAL_NATIVE_ARCH}>,$<CXX_COMPILER_ID:GNU>>:-Wno-maybe-uninitialized>
                                               $<$<AND:$<BOOL:${DIAL_NATIVE_ARCH}>,$<CXX_COMPILER_ID:GNU>>:-Wno-uninitialized>
                                               $<$<AND:$<BOOL:${DIAL_NATIVE_ARCH}>,$<CXX_COMPILER_ID:GNU>>:-Wno-array-bounds>)

# Optional dependencies matter only for dial's own programs, never for a project that consumes dial.
if(DIAL_BUILD_TESTS OR DIAL_BUILD_EXAMPLES OR DIAL_BUILD_BENCHMARKS)
  include(dialOptionalDependencies)
endif()

# Installation: headers + dialConfig.cmake + version file.
include(CMakePackageConfigHelpers)
install(DIRECTORY include/dial DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(TARGETS dial EXPORT dialTargets)
install(EXPORT dialTargets NAMESPACE dial:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/dial)
configure_package_config_file(cmake/dialConfig.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/dialConfig.cmake
                              INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/dial)
# 0.x: a minor version may break the API, so only the same minor version is compatible.
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/dialConfigVersion.cmake
                                 COMPATIBILITY SameMinorVersion ARCH_INDEPENDENT)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/dialConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/dialConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/dial)

# The clang test (tests/clang) reads the build's compile commands; clang++ is looked for, never required.
if(DIAL_CLANG_CHECK AND DIAL_BUILD_TESTS AND DIAL_BUILD_EXAMPLES)
  find_program(DIAL_CLANGXX NAMES clang++ clang++-19 clang++-18 clang++-17 clang++-16 clang++-15 clang++-14)
  if(DIAL_CLANGXX)
    set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
  endif()
endif()

if(DIAL_BUILD_TESTS)
  include(CTest)
  add_subdirectory(tests)
endif()
if(DIAL_BUILD_EXAMPLES)
  add_subdirectory(examples)
endif()
if(DIAL_BUILD_BENCHMARKS)
  add_subdirectory(benchmarks)
endif()
