# dial-intersection-experts: constrained cross-entropy experts for the Intersection, demonstrations, a PNG frame.
set(dial_intersection_example_libraries "")
if(DIAL_HAVE_STB)
  list(APPEND dial_intersection_example_libraries dial_stb)
endif()
if(DIAL_HAVE_HDF5)
  list(APPEND dial_intersection_example_libraries dial_hdf5)
endif()
dial_add_example(dial-intersection-experts SOURCES experts.cpp LIBRARIES ${dial_intersection_example_libraries})
