# --threads (run by CTest with -DPROGRAM=<dial-mountain-car> -DWORK=<scratch folder>): the same run on 1 and on 2
# threads writes the same policies, constraint and demonstration file, bit for bit (dial::set_threads splits the
# large matrix products by output tile and runs the networks of each PPO minibatch as parallel tasks;
# docs/learning.md, "Threads"). The budgets are tiny, but each stage runs one epoch of 8,000 rows through
# 256-wide layers, large enough for its products to be split. Every evaluation runs --eval-episodes episodes.
include("${CMAKE_CURRENT_LIST_DIR}/../run_capture.cmake")

set(files expert/policy.bin il/policy.bin il/constraint.bin tl/policy.bin expert/visitation.csv il/visitation.csv
          expert/demonstrations.h5)
foreach(threads 1 2)
  set(dir "${WORK}/threads${threads}")
  file(REMOVE_RECURSE "${dir}")
  dial_expect_success(output "the run on ${threads} thread(s) failed"
                      "${PROGRAM}" --stage all --seed 3 --expert-steps 4000 --expert-demos 12 --il-steps 4000
                      --tl-steps 4000 --eval-episodes 2 --quiet --threads ${threads} --out "${dir}")
  foreach(f IN LISTS files)
    if(NOT EXISTS "${dir}/${f}")
      message(FATAL_ERROR "the run on ${threads} thread(s) wrote no ${f}")
    endif()
    file(SHA256 "${dir}/${f}" hash_${threads}_${f})
  endforeach()
endforeach()
foreach(f IN LISTS files)
  if(NOT hash_1_${f} STREQUAL hash_2_${f})
    message(FATAL_ERROR "${f} differs between --threads 1 and --threads 2")
  endif()
endforeach()

# Every evaluation runs --eval-episodes episodes: the stages' metrics.json and each row of eval/metrics.json.
foreach(stage expert il tl)
  file(READ "${WORK}/threads2/${stage}/metrics.json" metrics)
  string(JSON episodes ERROR_VARIABLE err GET "${metrics}" summary episodes)
  if(err OR NOT episodes EQUAL 2)
    message(FATAL_ERROR "${stage}/metrics.json: summary.episodes is '${episodes}' (${err}), --eval-episodes 2")
  endif()
endforeach()
file(READ "${WORK}/threads2/eval/metrics.json" metrics)
string(JSON rows LENGTH "${metrics}")
math(EXPR last "${rows} - 1")
foreach(k RANGE ${last})
  string(JSON name MEMBER "${metrics}" ${k})
  if(name STREQUAL "method")
    continue()
  endif()
  string(JSON episodes ERROR_VARIABLE err GET "${metrics}" "${name}" episodes)
  if(err OR NOT episodes EQUAL 2)
    message(FATAL_ERROR "eval/metrics.json: '${name}' ran '${episodes}' episodes (${err}), --eval-episodes 2")
  endif()
endforeach()
if(NOT rows EQUAL 4)
  message(FATAL_ERROR "eval/metrics.json has ${rows} members, expected the method and the expert, il and tl rows")
endif()
