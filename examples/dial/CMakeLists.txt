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
  if(DIAL_BUILD_TESTS)
    # --constraint-input through the il and tl stages, and the held-out and expert-reference fields of their
    # metrics.json, --expert-quantile / --learned-budget / --tl-statistic reaching tl, and MECL's il and tl naming
    # their method (tiny budgets, about 35 s); dial-cart-pole refuses the MountainCar demonstrations. Release pass
    # only, as the other example tests.
    add_test(NAME "dial programs: constraint input recorded by il, taken by tl"
             COMMAND ${CMAKE_COMMAND} -DPROGRAM=$<TARGET_FILE:dial-mountain-car> -DOTHER=$<TARGET_FILE:dial-cart-pole>
                     -DWORK=${CMAKE_CURRENT_BINARY_DIR}/constraint-input-test
                     -P ${CMAKE_CURRENT_SOURCE_DIR}/constraint_input_test.cmake)
    set_tests_properties("dial programs: constraint input recorded by il, taken by tl" PROPERTIES TIMEOUT 300)
    # --expert-batch reaches the inverse step of safe IL and MERL, and the other il flags and --expert-full-batch
    # reach their drivers (tiny budgets, about 70 s).
    add_test(NAME "dial programs: --expert-batch reaches the inverse step"
             COMMAND ${CMAKE_COMMAND} -DPROGRAM=$<TARGET_FILE:dial-mountain-car>
                     -DWORK=${CMAKE_CURRENT_BINARY_DIR}/expert-batch-test
                     -P ${CMAKE_CURRENT_SOURCE_DIR}/expert_batch_test.cmake)
    set_tests_properties("dial programs: --expert-batch reaches the inverse step" PROPERTIES TIMEOUT 300)
    # --risk-grid: candidates on the tuning seed, the choice, and the final run as --risk-level; a huge
    # --tl-snapshots (about 45 s).
    add_test(NAME "dial programs: --risk-grid chooses safe TL's lambda on the tuning seed"
             COMMAND ${CMAKE_COMMAND} -DPROGRAM=$<TARGET_FILE:dial-mountain-car>
                     -DWORK=${CMAKE_CURRENT_BINARY_DIR}/risk-grid-test
                     -P ${CMAKE_CURRENT_SOURCE_DIR}/risk_grid_test.cmake)
    set_tests_properties("dial programs: --risk-grid chooses safe TL's lambda on the tuning seed"
                         PROPERTIES TIMEOUT 300)
    # --threads 2 writes the same policies and constraint as --threads 1 (tiny budgets, about 30 s).
    add_test(NAME "dial programs: --threads 2 writes the same files as one thread"
             COMMAND ${CMAKE_COMMAND} -DPROGRAM=$<TARGET_FILE:dial-mountain-car>
                     -DWORK=${CMAKE_CURRENT_BINARY_DIR}/threads-test -P ${CMAKE_CURRENT_SOURCE_DIR}/threads_test.cmake)
    set_tests_properties("dial programs: --threads 2 writes the same files as one thread" PROPERTIES TIMEOUT 300)
    # Flag values out of their domain are rejected before any stage runs (a few seconds).
    add_test(NAME "dial programs: bad flag values are rejected before any stage"
             COMMAND ${CMAKE_COMMAND} -DPROGRAM=$<TARGET_FILE:dial-mountain-car>
                     -DWORK=${CMAKE_CURRENT_BINARY_DIR}/flag-test -P ${CMAKE_CURRENT_SOURCE_DIR}/flag_test.cmake)
    set_tests_properties("dial programs: bad flag values are rejected before any stage" PROPERTIES TIMEOUT 120)
  endif()
else()
  message(STATUS "dial: dial-mountain-car, dial-cart-pole, dial-basic-nav need CLI11 and HDF5 (libcli11-dev, libhdf5-dev)")
endif()
