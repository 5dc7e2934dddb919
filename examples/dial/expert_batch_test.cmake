# --expert-batch (run by CTest with -DPROGRAM=<dial-mountain-car> -DWORK=<scratch folder>): the flag reaches the
# inverse step of safe IL. The il stage is deterministic, so two runs with the driver's default write the same
# constraint, and a run with --expert-batch 0 (every demonstration in each inverse step instead of 20 drawn with
# replacement) writes a different one; the same for MERL's reward model. A negative value fails with a message
# naming it.
file(REMOVE_RECURSE "${WORK}")
set(tiny --seed 1 --eval-episodes 1 --quiet --out "${WORK}")

include("${CMAKE_CURRENT_LIST_DIR}/../run_capture.cmake")

dial_expect_success(output "the expert stage failed"
                    "${PROGRAM}" --stage expert --expert-steps 2000 --expert-demos 12 ${tiny})

foreach(run default again all)
  set(batch)
  if(run STREQUAL "all")
    set(batch --expert-batch 0)
  endif()
  dial_expect_success(output "the il stage (${run}) failed" "${PROGRAM}" --stage il --il-steps 2000 ${batch} ${tiny})
  file(SHA256 "${WORK}/il/constraint.bin" constraint_${run})
endforeach()
if(NOT constraint_default STREQUAL constraint_again)
  message(FATAL_ERROR "two il runs with the same seed wrote different constraints")
endif()
if(constraint_default STREQUAL constraint_all)
  message(FATAL_ERROR "--expert-batch 0 wrote the same constraint as the default: the flag did not reach safe IL")
endif()

# MERL's reward update takes the flag too.
foreach(run default all)
  set(batch)
  if(run STREQUAL "all")
    set(batch --expert-batch 0)
  endif()
  dial_expect_success(output "the MERL il stage (${run}) failed"
                      "${PROGRAM}" --stage il --method merl --il-steps 2000 ${batch} ${tiny})
  file(SHA256 "${WORK}/il/reward_model.bin" reward_${run})
endforeach()
if(reward_default STREQUAL reward_all)
  message(FATAL_ERROR "--expert-batch 0 wrote the same MERL reward model as the default: the flag did not reach MERL")
endif()

dial_expect_failure("--expert-batch must be non-negative and finite, got -1" "a negative --expert-batch"
                    "${PROGRAM}" --stage il --il-steps 2000 --expert-batch -1 ${tiny})
