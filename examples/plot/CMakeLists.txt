# dial-plot-curves: learning curves (the programs' curve.csv files) as SVG figures (docs/io.md).
dial_add_example(dial-plot-curves SOURCES plot_curves.cpp)
if(DIAL_BUILD_TESTS)
  # A two-file, two-panel figure is written and well formed; bad specifications fail naming the value (a second).
  add_test(NAME "dial-plot-curves: figure written, bad specifications rejected"
           COMMAND ${CMAKE_COMMAND} -DPROGRAM=$<TARGET_FILE:dial-plot-curves>
                   -DWORK=${CMAKE_CURRENT_BINARY_DIR}/plot-test -P ${CMAKE_CURRENT_SOURCE_DIR}/plot_test.cmake)
  set_tests_properties("dial-plot-curves: figure written, bad specifications rejected" PROPERTIES TIMEOUT 60)
endif()
