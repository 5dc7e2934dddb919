# dial_add_example(<target> SOURCES <files...> [LIBRARIES <targets...>])
function(dial_add_example name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBRARIES" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE dial::dial dial_warnings ${ARG_LIBRARIES})
endfunction()

dial_add_example(bring-your-own-env SOURCES bring_your_own_env.cpp)
dial_add_example(dial-rollouts SOURCES rollouts.cpp)
if(DIAL_BUILD_TESTS)
  # Bad arguments are refused naming them; one epoch of each of DIAL's stages runs on the user's environment.
  add_test(NAME "bring-your-own-env: bad arguments are refused, DIAL runs on the user's environment"
           COMMAND ${CMAKE_COMMAND} -DPROGRAM=$<TARGET_FILE:bring-your-own-env>
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/bring_your_own_env_test.cmake)
  set_tests_properties("bring-your-own-env: bad arguments are refused, DIAL runs on the user's environment"
                       PROPERTIES TIMEOUT 300)
  # Bad flag values are rejected naming flag and value; a two-episode run works (under a second).
  add_test(NAME "dial-rollouts: bad flag values are rejected, a small run works"
           COMMAND ${CMAKE_COMMAND} -DPROGRAM=$<TARGET_FILE:dial-rollouts>
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/rollouts_test.cmake)
  set_tests_properties("dial-rollouts: bad flag values are rejected, a small run works" PROPERTIES TIMEOUT 120)
endif()

# Larger programs live in their own folders with their own CMakeLists.txt.
file(GLOB dial_example_dirs LIST_DIRECTORIES true RELATIVE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/*)
list(SORT dial_example_dirs)
foreach(dir IN LISTS dial_example_dirs)
  if(IS_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/${dir} AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
