# Every public header compiles on its own: one generated translation unit per header, the header included first.
# A header that needs an optional dependency says so on a line "// dial-requires: <name>" (name in
# mujoco, hdf5, stb); it is checked only when that dependency was found.
add_test(NAME "headers: dial.hpp includes every header without a dial-requires line"
         COMMAND ${CMAKE_COMMAND} -DINCLUDE_DIR=${PROJECT_SOURCE_DIR}/include
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/umbrella_test.cmake)
if(NOT DIAL_HEADER_CHECK)
  return()
endif()

file(GLOB_RECURSE dial_headers RELATIVE ${PROJECT_SOURCE_DIR}/include ${PROJECT_SOURCE_DIR}/include/dial/*.hpp)
list(SORT dial_headers)
set(sources "")
set(extra_libs "")
foreach(header IN LISTS dial_headers)
  file(STRINGS ${PROJECT_SOURCE_DIR}/include/${header} requires REGEX "^// dial-requires: ")
  set(skip OFF)
  foreach(line IN LISTS requires)
    string(REGEX REPLACE "^// dial-requires: *" "" dep "${line}")
    string(TOUPPER "${dep}" dep_upper)
    if(NOT DIAL_HAVE_${dep_upper})
      set(skip ON)
    else()
      list(APPEND extra_libs dial_${dep})
    endif()
  endforeach()
  if(skip)
    continue()
  endif()
  string(MAKE_C_IDENTIFIER "${header}" id)
  set(tu ${CMAKE_CURRENT_BINARY_DIR}/generated/${id}.cpp)
  file(CONFIGURE OUTPUT ${tu} CONTENT "#include <${header}>  // first: the header must be self-contained\n#include <${header}>  // twice: the include guard must hold\n")
  list(APPEND sources ${tu})
endforeach()
list(REMOVE_DUPLICATES extra_libs)

add_library(dial-header-check OBJECT ${sources})
target_link_libraries(dial-header-check PRIVATE dial::dial dial_warnings ${extra_libs})
