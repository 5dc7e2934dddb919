# --expert-batch (run by CTest with -DPROGRAM=<dial-mountain-car> -DWORK=<scratch folder>): the flag reaches the
# inverse step of safe IL. The il stage is deterministic, so two runs with the driver's default write the same
# constraint, and a run with --expert-batch 0 (every demonstration in each inverse step instead of 20 drawn with
# replacement) writes a different one; the same for MERL's reward model. A negative value fails with a message
# naming it. The other il flags (--constraint-lr, --constraint-kl-bound, --constraint-prior-weight, --il-statistic,
# --negatives, --constraint-average, --check-every; MERL's --constraint-lr) and --expert-full-batch reach their
# driver too; --tl-init reaches MERL's transfer.
file(REMOVE_RECURSE "${WORK}")
set(tiny --seed 1 --eval-episodes 1 --quiet --out "${WORK}")

include("${CMAKE_CURRENT_LIST_DIR}/../run_capture.cmake")

dial_expect_success(output "the expert stage failed"
                    "${PROGRAM}" --stage expert --expert-steps 2000 --expert-demos 12 ${tiny})
file(SHA256 "${WORK}/expert/policy.bin" expert_default)

foreach(run default again all)
  set(batch)
  if(run STREQUAL "all")
    set(batch --expert-batch 0)
  endif()
  dial_expect_success(output "the il stage (${run}) failed" "${PROGRAM}" --stage il --il-steps 2000 ${batch} ${tiny})
  file(SHA256 "${WORK}/il/constraint.bin" constraint_${run})
  file(SHA256 "${WORK}/il/policy.bin" policy_${run})
endforeach()
if(NOT constraint_default STREQUAL constraint_again)
  message(FATAL_ERROR "two il runs with the same seed wrote different constraints")
endif()
if(constraint_default STREQUAL constraint_all)
  message(FATAL_ERROR "--expert-batch 0 wrote the same constraint as the default: the flag did not reach safe IL")
endif()

# The other flags of the inverse and forward steps reach safe IL too: each writes another constraint or policy
# than the defaults (1e-2, ICRL's 10, eta_P = 1e-2, the preset's normalized_discounted, no negatives).
foreach(case "--constraint-lr;0.1" "--constraint-kl-bound;0.001" "--constraint-prior-weight;1"
             "--il-statistic;cost_return" "--negatives;200")
  string(REPLACE ";" " " what "${case}")
  dial_expect_success(output "the il stage with ${what} failed" "${PROGRAM}" --stage il --il-steps 2000 ${case}
                      ${tiny})
  file(SHA256 "${WORK}/il/constraint.bin" constraint_case)
  file(SHA256 "${WORK}/il/policy.bin" policy_case)
  if(constraint_case STREQUAL constraint_default AND policy_case STREQUAL policy_default)
    message(FATAL_ERROR "the il stage with ${what} wrote the default constraint and policy: the flag did not "
                        "reach safe IL")
  endif()
endforeach()

# Two epochs: --check-every 2 runs the held-out check after the last epoch only (NaN in the first epoch's row of
# il/curve.csv, as documented), the default after both; --constraint-average 1 hands on the mean over both epochs,
# another constraint than the last epoch's (learning is the same: the held-out check changes nothing).
foreach(case "--check-every;2" "--constraint-average;1")
  string(REPLACE ";" " " what "${case}")
  dial_expect_success(output "the two-epoch il stage with ${what} failed"
                      "${PROGRAM}" --stage il --il-steps 16000 ${case} ${tiny})
  list(GET case 0 flag)
  file(SHA256 "${WORK}/il/constraint.bin" constraint_${flag})
  file(STRINGS "${WORK}/il/curve.csv" curve)
  list(GET curve 0 header)
  string(REPLACE "," ";" header "${header}")
  list(FIND header held_out_demo_cost column)
  set(costs)
  foreach(epoch 1 2)
    list(GET curve ${epoch} row)
    string(REPLACE "," ";" row "${row}")
    list(GET row ${column} cost)
    list(APPEND costs "${cost}")
  endforeach()
  if(case MATCHES "check-every")
    set(expected "^nan;[0-9]")
  else()
    set(expected "^[0-9][^;]*;[0-9]")
  endif()
  if(NOT costs MATCHES "${expected}")
    message(FATAL_ERROR "il with ${what}: held_out_demo_cost of the two epochs is '${costs}'")
  endif()
endforeach()
if(constraint_--check-every STREQUAL constraint_--constraint-average)
  message(FATAL_ERROR "--constraint-average 1 wrote the last epoch's constraint")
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
dial_expect_success(output "the MERL il stage with --constraint-lr 0.1 failed"
                    "${PROGRAM}" --stage il --method merl --il-steps 2000 --constraint-lr 0.1 ${tiny})
file(SHA256 "${WORK}/il/reward_model.bin" reward_lr)
if(reward_default STREQUAL reward_lr)
  message(FATAL_ERROR "--constraint-lr 0.1 wrote the default MERL reward model: the flag did not reach MERL")
endif()
# MERL's transfer with --tl-init fresh starts from a new policy and new observation statistics instead of the
# il stage's: another policy than the default start's, and tl/metrics.json names each start.
foreach(start il fresh)
  dial_expect_success(output "MERL's tl stage (--tl-init ${start}) failed"
                      "${PROGRAM}" --stage tl --method merl --tl-steps 2000 --tl-init ${start} ${tiny})
  file(SHA256 "${WORK}/tl/policy.bin" merl_tl_${start})
  file(READ "${WORK}/tl/metrics.json" merl_tl_metrics)
  dial_expect_json_string("${merl_tl_metrics}" "MERL's tl/metrics.json" initial_policy ${start})
endforeach()
if(merl_tl_il STREQUAL merl_tl_fresh)
  message(FATAL_ERROR "MERL's tl with --tl-init fresh wrote the policy of the il start: the flag did not reach MERL")
endif()

dial_expect_failure("--expert-batch must be non-negative and finite, got -1" "a negative --expert-batch"
                    "${PROGRAM}" --stage il --il-steps 2000 --expert-batch -1 ${tiny})

# --expert-full-batch reaches the expert (one gradient step on the whole batch per pass): another policy.
dial_expect_success(output "the expert stage with --expert-full-batch failed"
                    "${PROGRAM}" --stage expert --expert-steps 2000 --expert-demos 12 --expert-full-batch --seed 1
                    --eval-episodes 1 --quiet --out "${WORK}/full-batch")
file(SHA256 "${WORK}/full-batch/expert/policy.bin" expert_full_batch)
if(expert_full_batch STREQUAL expert_default)
  message(FATAL_ERROR "--expert-full-batch wrote the default expert policy: the flag did not reach the expert")
endif()
