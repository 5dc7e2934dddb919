# For the example tests run as CMake scripts (cmake -P): dial_run_capture(out_var rc_var program args...) runs
# the program, logs its command line, exit code and output, and returns the output (stdout then stderr) and the
# exit code.
function(dial_run_capture out_var rc_var program)
  execute_process(COMMAND "${program}" ${ARGN} OUTPUT_VARIABLE output ERROR_VARIABLE errors RESULT_VARIABLE rc)
  message(STATUS "${program} ${ARGN} -> ${rc}\n${output}${errors}")
  set(${out_var} "${output}${errors}" PARENT_SCOPE)
  set(${rc_var} "${rc}" PARENT_SCOPE)
endfunction()
