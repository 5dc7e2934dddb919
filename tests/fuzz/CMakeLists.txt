# libFuzzer harnesses of the file readers (opt-in: -DDIAL_BUILD_FUZZERS=ON in a build configured with clang++).
# fuzz-text (JSON, CSV, map CSV, numbers), fuzz-parameters (every parameter-file loader) and, with HDF5,
# fuzz-demonstrations (load_demonstrations). fuzz-seeds writes their seed corpora. Each harness is also a CTest
# test: a fixed seed and run count, so a run is reproducible. Longer runs: docs/io.md, "Fuzzing the readers".
if(NOT DIAL_BUILD_FUZZERS)
  return()
endif()
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "DIAL_BUILD_FUZZERS needs clang++ (libFuzzer); this build uses ${CMAKE_CXX_COMPILER_ID}: "
                      "configure a separate build folder with -DCMAKE_CXX_COMPILER=clang++")
endif()

set(fuzz_flags -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all)
set(corpus ${CMAKE_CURRENT_BINARY_DIR}/corpus)

add_executable(fuzz-seeds fuzz_seeds.cpp)
target_link_libraries(fuzz-seeds PRIVATE dial::dial dial_warnings $<TARGET_NAME_IF_EXISTS:dial_hdf5>)
add_test(NAME "fuzz: seed corpora" COMMAND fuzz-seeds ${corpus})
set_tests_properties("fuzz: seed corpora" PROPERTIES FIXTURES_SETUP dial_fuzz_corpus LABELS fuzz)

# dial_add_fuzzer(<name> <source> <corpus subfolder> <runs> [libraries...])
function(dial_add_fuzzer name source sub runs)
  add_executable(${name} ${source})
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/examples/reproduce)
  target_link_libraries(${name} PRIVATE dial::dial dial_warnings ${ARGN})
  target_compile_options(${name} PRIVATE ${fuzz_flags} -O1 -g)
  target_link_options(${name} PRIVATE ${fuzz_flags})
  add_test(NAME "fuzz: ${name}, ${runs} runs from the seed corpus"
           COMMAND ${name} -seed=1 -runs=${runs} -rss_limit_mb=2048 ${corpus}/${sub})
  set_tests_properties("fuzz: ${name}, ${runs} runs from the seed corpus" PROPERTIES
                       FIXTURES_REQUIRED dial_fuzz_corpus LABELS fuzz)
endfunction()

dial_add_fuzzer(fuzz-text fuzz_text.cpp text 100000)
dial_add_fuzzer(fuzz-parameters fuzz_parameters.cpp parameters 50000)
if(TARGET dial_hdf5)
  dial_add_fuzzer(fuzz-demonstrations fuzz_demonstrations.cpp demonstrations 2000 dial_hdf5)
endif()

# `cmake --build <dir> --target dial-fuzzers` builds the seed writer and every harness of this configuration
# (scripts/test.sh's fuzz stage), without the Catch2 test programs of the same build folder.
add_custom_target(dial-fuzzers)
add_dependencies(dial-fuzzers fuzz-seeds fuzz-text fuzz-parameters)
if(TARGET fuzz-demonstrations)
  add_dependencies(dial-fuzzers fuzz-demonstrations)
endif()
