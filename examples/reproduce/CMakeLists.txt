# dial-reproduce: runs the classic programs (examples/dial) as child processes to reproduce the paper's Tables 1
# and 2 (docs/baselines.md "Reproducing the paper's tables"). It needs the programs, hence CLI11 and HDF5.
if(DIAL_HAVE_CLI11 AND DIAL_HAVE_HDF5)
  set(dial_reproduce_libraries CLI11::CLI11)
  if(DIAL_HAVE_STB)  # --figures writes PNG
    list(APPEND dial_reproduce_libraries dial_stb)
  endif()
  dial_add_example(dial-reproduce SOURCES reproduce.cpp LIBRARIES ${dial_reproduce_libraries})
  add_dependencies(dial-reproduce dial-mountain-car dial-cart-pole dial-basic-nav)
  if(DIAL_BUILD_TESTS)
    # Smoke test (Release build only: the examples are not built in the sanitizer pass): MountainCar, one seed,
    # one demonstration, the three methods at a tiny --steps-scale, -j 2; tables written, a rerun skips every job,
    # --figures runs its 3 jobs and writes the three MountainCar PNGs (checked: PNG header, width, height), a bogus
    # --bin-dir fails with the job named and a non-zero exit (on the finished folder too, whose tables then count
    # none of the blocked jobs), -j 0, an empty --out and a huge --steps-scale are rejected.
    add_test(NAME "reproduce: smoke run, resume, failure"
             COMMAND ${CMAKE_COMMAND} -DREPRODUCE=$<TARGET_FILE:dial-reproduce>
                     -DWORK=${CMAKE_CURRENT_BINARY_DIR}/reproduce-smoke -P ${CMAKE_CURRENT_SOURCE_DIR}/smoke_test.cmake)
    set_tests_properties("reproduce: smoke run, resume, failure" PROPERTIES LABELS "reproduce" TIMEOUT 300)
  endif()
else()
  message(STATUS "dial: dial-reproduce needs CLI11 and HDF5 (libcli11-dev, libhdf5-dev)")
endif()
