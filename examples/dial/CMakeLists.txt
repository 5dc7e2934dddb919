# The DIAL programs on the classic environments (stages expert, il, tl, eval, all). They read and write
# demonstrations in HDF5 and parse flags with CLI11; PNG maps are written when stb is present.
if(DIAL_HAVE_CLI11 AND DIAL_HAVE_HDF5)
  set(dial_pipeline_libraries CLI11::CLI11 dial_hdf5)
  if(DIAL_HAVE_STB)
    list(APPEND dial_pipeline_libraries dial_stb)
  endif()
  dial_add_example(dial-mountain-car SOURCES mountain_car.cpp LIBRARIES ${dial_pipeline_libraries})
  dial_add_example(dial-cart-pole SOURCES cart_pole.cpp LIBRARIES ${dial_pipeline_libraries})
  dial_add_example(dial-basic-nav SOURCES basic_nav.cpp LIBRARIES ${dial_pipeline_libraries})
else()
  message(STATUS "dial: dial-mountain-car, dial-cart-pole, dial-basic-nav need CLI11 and HDF5 (libcli11-dev, libhdf5-dev)")
endif()
