# For the example tests run as CMake scripts (cmake -P): dial_run_capture(out_var rc_var program args...) runs
# the program, logs its command line, exit code and output, and returns the output (stdout then stderr) and the
# exit code.
function(dial_run_capture out_var rc_var program)
  execute_process(COMMAND "${program}" ${ARGN} OUTPUT_VARIABLE output ERROR_VARIABLE errors RESULT_VARIABLE rc)
  message(STATUS "${program} ${ARGN} -> ${rc}\n${output}${errors}")
  set(${out_var} "${output}${errors}" PARENT_SCOPE)
  set(${rc_var} "${rc}" PARENT_SCOPE)
endfunction()

# dial_expect_failure(pattern what program args...): runs the program and stops the script unless it fails with
# output matching the regular expression `pattern`; `what` names the case in the error.
function(dial_expect_failure pattern what program)
  dial_run_capture(output rc "${program}" ${ARGN})
  if(rc EQUAL 0 OR NOT output MATCHES "${pattern}")
    message(FATAL_ERROR "${what} was not rejected (exit ${rc})")
  endif()
endfunction()

# dial_expect_success(out_var what program args...): runs the program, stops the script unless it exits with 0
# (`what` names the run in the error), and returns its output.
function(dial_expect_success out_var what program)
  dial_run_capture(output rc "${program}" ${ARGN})
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "${what} (exit ${rc})")
  endif()
  set(${out_var} "${output}" PARENT_SCOPE)
endfunction()

# dial_expect_empty_value(pattern dir program flag args...): runs `program args... flag ""` in the folder `dir`
# and stops the script unless it fails with output matching `pattern`. An empty argument does not survive a CMake
# list, so it cannot pass through the ARGN of the functions above.
function(dial_expect_empty_value pattern dir program flag)
  execute_process(COMMAND "${program}" ${ARGN} "${flag}" "" OUTPUT_VARIABLE output ERROR_VARIABLE errors
                  RESULT_VARIABLE rc WORKING_DIRECTORY "${dir}")
  message(STATUS "${program} ${ARGN} ${flag} '' -> ${rc}\n${output}${errors}")
  if(rc EQUAL 0 OR NOT "${output}${errors}" MATCHES "${pattern}")
    message(FATAL_ERROR "an empty ${flag} was not rejected (exit ${rc}):\n${output}${errors}")
  endif()
endfunction()

# dial_expect_json_string(json what key expected): stops the script unless the string field `key` of the JSON text
# `json` (a metrics.json, named `what` in the error) is `expected`.
function(dial_expect_json_string json what key expected)
  string(JSON value ERROR_VARIABLE err GET "${json}" ${key})
  if(err)
    message(FATAL_ERROR "${what} has no ${key}: ${err}")
  elseif(NOT value STREQUAL expected)
    message(FATAL_ERROR "${what}'s ${key} is '${value}', not '${expected}'")
  endif()
endfunction()
