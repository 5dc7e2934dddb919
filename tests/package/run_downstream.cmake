# Installs dial from BUILD_DIR into a fresh prefix, then configures, builds and runs the downstream projects:
# one through find_package(dial 0.1) on the installed copy, one through add_subdirectory of the source tree.
foreach(var BUILD_DIR SOURCE_DIR WORK_DIR)
  if(NOT DEFINED ${var})
    message(FATAL_ERROR "run_downstream.cmake needs -D${var}=...")
  endif()
endforeach()

file(REMOVE_RECURSE "${WORK_DIR}")
set(prefix "${WORK_DIR}/prefix")

function(run)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    string(REPLACE ";" " " cmd "${ARGN}")
    message(FATAL_ERROR "failed (${rc}): ${cmd}\n${out}\n${err}")
  endif()
  message(STATUS "${out}")
endfunction()

run(${CMAKE_COMMAND} --install "${BUILD_DIR}" --prefix "${prefix}")
if(NOT EXISTS "${prefix}/include/dial/dial.hpp")
  message(FATAL_ERROR "install did not put the headers under ${prefix}/include")
endif()
file(GLOB_RECURSE config "${prefix}/*/dialConfig.cmake")
file(GLOB_RECURSE config_version "${prefix}/*/dialConfigVersion.cmake")
if(NOT config OR NOT config_version)
  message(FATAL_ERROR "install did not produce dialConfig.cmake and dialConfigVersion.cmake")
endif()

# find_package on the installed copy.
run(${CMAKE_COMMAND} -S "${SOURCE_DIR}/tests/package/downstream" -B "${WORK_DIR}/downstream"
    -DCMAKE_BUILD_TYPE=Release "-DCMAKE_PREFIX_PATH=${prefix}")
run(${CMAKE_COMMAND} --build "${WORK_DIR}/downstream")
run("${WORK_DIR}/downstream/app")

# A version dial does not satisfy must be refused.
file(MAKE_DIRECTORY "${WORK_DIR}/too_new")
file(WRITE "${WORK_DIR}/too_new/CMakeLists.txt"
     "cmake_minimum_required(VERSION 3.21)\nproject(too_new NONE)\nfind_package(dial 9.0 QUIET)\n"
     "if(dial_FOUND)\n  message(FATAL_ERROR \"find_package(dial 9.0) accepted version \${dial_VERSION}\")\nendif()\n")
run(${CMAKE_COMMAND} -S "${WORK_DIR}/too_new" -B "${WORK_DIR}/too_new/build" "-DCMAKE_PREFIX_PATH=${prefix}")

# add_subdirectory of the source tree.
run(${CMAKE_COMMAND} -S "${SOURCE_DIR}/tests/package/subproject" -B "${WORK_DIR}/subproject"
    -DCMAKE_BUILD_TYPE=Release "-DDIAL_SOURCE_DIR=${SOURCE_DIR}")
run(${CMAKE_COMMAND} --build "${WORK_DIR}/subproject")
run("${WORK_DIR}/subproject/app")
