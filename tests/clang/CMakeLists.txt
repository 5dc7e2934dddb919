# dial is built and tested with g++; users also compile it with clang. This test compiles the umbrella header
# and two example programs (together they instantiate the DIAL pipeline, the baselines and the JSON reader) with
# clang++ -fsyntax-only, using the flags of the build's own compile commands, so that a construct clang rejects
# (such as a lambda capturing a structured binding, which clang accepts only from version 16) fails the suite.
# It is registered when clang++ was found (DIAL_CLANGXX, top-level CMakeLists.txt) and the examples are built.
if(NOT DIAL_CLANG_CHECK OR NOT DIAL_CLANGXX OR NOT DIAL_BUILD_EXAMPLES)
  return()
endif()

set(files ${PROJECT_SOURCE_DIR}/examples/dial/cart_pole.cpp ${PROJECT_SOURCE_DIR}/examples/reproduce/reproduce.cpp)
if(DIAL_HEADER_CHECK)
  list(APPEND files ${PROJECT_BINARY_DIR}/tests/headers/generated/dial_dial_hpp.cpp)
endif()
string(REPLACE ";" "|" files_arg "${files}")
add_test(NAME "clang: dial.hpp, dial-cart-pole and dial-reproduce compile with clang++ -fsyntax-only"
         COMMAND ${CMAKE_COMMAND} -DCLANGXX=${DIAL_CLANGXX} -DCOMMANDS=${PROJECT_BINARY_DIR}/compile_commands.json
                 "-DFILES=${files_arg}" -P ${CMAKE_CURRENT_SOURCE_DIR}/clang_check.cmake)
