# [package] The installed package works for a downstream project (find_package) and as a subdirectory.
add_test(NAME "package: downstream find_package and add_subdirectory"
         COMMAND ${CMAKE_COMMAND} -DBUILD_DIR=${PROJECT_BINARY_DIR} -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
                 -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/work -P ${CMAKE_CURRENT_SOURCE_DIR}/run_downstream.cmake)
set_tests_properties("package: downstream find_package and add_subdirectory" PROPERTIES LABELS package TIMEOUT 600)
