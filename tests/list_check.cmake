# cmake -DPROGRAM=<test program> -P list_check.cmake
# The CTest test "<program>: starts and lists its test cases" (tests/CMakeLists.txt). catch_discover_tests lists a
# program's test cases when it is built, and Catch2 v2's --list-test-names-only exits with the number of cases
# listed, so a program that stops at start-up registers no test at all and the suite still "passes": under
# clang++'s AddressSanitizer, the allocation counter once stopped the 10 of the 13 test programs that link it that
# way. This test fails unless the program exits normally, lists at least one test case and writes nothing to
# stderr, and (below) unless every test case has a name CTest can register as one test.
cmake_policy(VERSION 3.21)
if(NOT DEFINED PROGRAM OR NOT EXISTS "${PROGRAM}")
  message(FATAL_ERROR "list_check.cmake: PROGRAM '${PROGRAM}' does not exist")
endif()
execute_process(COMMAND "${PROGRAM}" --list-test-names-only
                OUTPUT_VARIABLE listed ERROR_VARIABLE errors RESULT_VARIABLE result)
if(NOT result MATCHES "^[0-9]+$")
  message(FATAL_ERROR "${PROGRAM} --list-test-names-only did not exit normally (${result}):\n${errors}")
endif()
if(NOT errors STREQUAL "")
  message(FATAL_ERROR "${PROGRAM} --list-test-names-only wrote to stderr:\n${errors}")
endif()
string(STRIP "${listed}" listed)
if(listed STREQUAL "")
  message(FATAL_ERROR "${PROGRAM} lists no test case")
endif()
# A name with ';' or with unbalanced brackets cannot be one CTest test: CMake's lists split at ';' but not inside
# [...], so catch_discover_tests registers filters that match nothing, or one that swallows the names after an
# unclosed '['. Those then fail under --warn NoTests without naming the culprit; this check names it. (Each name
# is taken with string(FIND) and string(SUBSTRING), never as a list element, for the same reason.)
set(rest "${listed}\n")
while(NOT rest STREQUAL "")
  string(FIND "${rest}" "\n" end)
  string(SUBSTRING "${rest}" 0 ${end} name)
  math(EXPR next "${end} + 1")
  string(SUBSTRING "${rest}" ${next} -1 rest)
  string(REGEX REPLACE "[^[]" "" opening "${name}")
  string(REGEX REPLACE "[^]]" "" closing "${name}")
  string(LENGTH "${opening}" opening)
  string(LENGTH "${closing}" closing)
  string(FIND "${name}" ";" semicolon)
  if(NOT semicolon EQUAL -1 OR NOT opening EQUAL closing)
    message(FATAL_ERROR "${PROGRAM}: the test case '${name}' has a ';' or unbalanced brackets in its name, which "
                        "CTest cannot register as one test (use ',' and balanced brackets)")
  endif()
endwhile()
string(REGEX MATCHALL "\n" lines "${listed}")
list(LENGTH lines count)
math(EXPR count "${count} + 1")
message(STATUS "${PROGRAM}: ${count} test cases")
