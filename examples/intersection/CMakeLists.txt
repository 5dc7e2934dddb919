# dial-intersection-experts: constrained cross-entropy experts for the Intersection, demonstrations, a PNG frame.
set(dial_intersection_example_libraries "")
if(DIAL_HAVE_STB)
  list(APPEND dial_intersection_example_libraries dial_stb)
endif()
if(DIAL_HAVE_HDF5)
  list(APPEND dial_intersection_example_libraries dial_hdf5)
endif()
dial_add_example(dial-intersection-experts SOURCES experts.cpp LIBRARIES ${dial_intersection_example_libraries})
if(DIAL_BUILD_TESTS)
  # Bad flag values and an output folder that cannot be made (a second: nothing is trained).
  add_test(NAME "dial-intersection-experts: bad flag values are rejected"
           COMMAND ${CMAKE_COMMAND} -DPROGRAM=$<TARGET_FILE:dial-intersection-experts>
                   -DWORK=${CMAKE_CURRENT_BINARY_DIR}/flag-test -P ${CMAKE_CURRENT_SOURCE_DIR}/flag_test.cmake)
  set_tests_properties("dial-intersection-experts: bad flag values are rejected" PROPERTIES TIMEOUT 60)
endif()
