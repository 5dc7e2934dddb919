# Smoke test of dial-reproduce (run by CTest with -DREPRODUCE=<binary> -DWORK=<scratch folder>).
file(REMOVE_RECURSE "${WORK}")
set(args --envs mountain-car --seeds 1 --demos 1 --tl-demos 1 --methods merl,mecl,dial --steps-scale 0.0001
         --eval-episodes 2 -j 2)

include("${CMAKE_CURRENT_LIST_DIR}/../run_capture.cmake")

# 1. The run: 7 jobs (expert, il and tl of the three methods), tables written.
dial_expect_success(output "the smoke run failed" "${REPRODUCE}" ${args} --out "${WORK}/run")
if(NOT output MATCHES "7 ran, 0 skipped")
  message(FATAL_ERROR "expected 7 jobs to run")
endif()
if(NOT EXISTS "${WORK}/run/tables.md")
  message(FATAL_ERROR "no tables.md")
endif()
file(READ "${WORK}/run/tables.md" tables)
foreach(expected "Table 1: safe IL" "Table 2: safe TL" "| MountainCar | 1 | mecl |" "| MountainCar (0.5) | dial |"
        "NOT the paper's budget" "MECL's SE is the lowest")
  string(FIND "${tables}" "${expected}" at)
  if(at EQUAL -1)
    message(FATAL_ERROR "tables.md lacks '${expected}'")
  endif()
endforeach()
foreach(f mountain-car/seed1/expert/done mountain-car/seed1/merl-d1/il/reward_model.bin
        mountain-car/seed1/mecl-d1/tl/metrics.json mountain-car/seed1/dial-d1/tl/log.txt)
  if(NOT EXISTS "${WORK}/run/${f}")
    message(FATAL_ERROR "missing ${f}")
  endif()
endforeach()

# 1b. DIAL's and MECL's TL metrics carry the learned constraint's activity (algorithms::constraint_activity)
#     and the budget's expert reference; MERL's, which has no cost term, do not.
foreach(m dial mecl merl)
  file(READ "${WORK}/run/mountain-car/seed1/${m}-d1/tl/metrics.json" metrics)
  foreach(key constraint_activity expert_reference)
    string(FIND "${metrics}" "\"${key}\"" at)
    if((m STREQUAL "merl" AND NOT at EQUAL -1) OR (NOT m STREQUAL "merl" AND at EQUAL -1))
      message(FATAL_ERROR "${m}'s tl/metrics.json: ${key} present where it should not be, or missing")
    endif()
  endforeach()
endforeach()

# 1c. The IL metrics carry the held-out check (the expert stage writes 50 demonstrations, --demos 1 learns from
#     one: 49 held out): of the learned cost for DIAL and MECL, of the learned reward for MERL.
foreach(m dial mecl merl)
  file(READ "${WORK}/run/mountain-car/seed1/${m}-d1/il/metrics.json" metrics)
  string(FIND "${metrics}" "\"held_out_episodes\": 49" at)
  string(FIND "${metrics}" "\"held_out_cost\"" cost_at)
  string(FIND "${metrics}" "\"held_out_reward\"" reward_at)
  if(at EQUAL -1 OR (m STREQUAL "merl" AND (reward_at EQUAL -1 OR NOT cost_at EQUAL -1))
     OR (NOT m STREQUAL "merl" AND (cost_at EQUAL -1 OR NOT reward_at EQUAL -1)))
    message(FATAL_ERROR "${m}'s il/metrics.json: the held-out check is missing or of the wrong quantity:\n"
                        "${metrics}")
  endif()
endforeach()

# 1d. Table 1 shows the constraints' check as the held-out gap: a number for DIAL and MECL, "-" for MERL.
foreach(m dial mecl)
  if(NOT tables MATCHES "\\| MountainCar \\| 1 \\| ${m} \\|[^\n]*\\| -?[0-9]+\\.[0-9]+ ± [0-9]+\\.[0-9]+ \\| 1/1 \\|")
    message(FATAL_ERROR "Table 1 lacks ${m}'s held-out gap:\n${tables}")
  endif()
endforeach()
if(NOT tables MATCHES "\\| MountainCar \\| 1 \\| merl \\|[^\n]*\\| - \\| 1/1 \\|")
  message(FATAL_ERROR "Table 1 gives MERL a held-out gap:\n${tables}")
endif()

# 2. Resumability: the rerun skips every job.
dial_run_capture(output rc "${REPRODUCE}" ${args} --out "${WORK}/run")
if(NOT rc EQUAL 0 OR NOT output MATCHES "0 ran, 7 skipped")
  message(FATAL_ERROR "the rerun did not skip every job (exit ${rc})")
endif()

# 2a. A marker written by another build of the program (its file fingerprint differs): --keep-other-builds accepts
#     it; without the flag that job (MERL's IL) and the job that needs it (MERL's TL) rerun.
set(marker "${WORK}/run/mountain-car/seed1/merl-d1/il/done")
file(READ "${marker}" text)
string(REGEX REPLACE "\"build\": *\"[0-9a-f]+\"" "\"build\": \"0000000000000000\"" edited "${text}")
if(edited STREQUAL text)
  message(FATAL_ERROR "the done marker records no build fingerprint:\n${text}")
endif()
file(WRITE "${marker}" "${edited}")
dial_run_capture(output rc "${REPRODUCE}" ${args} --out "${WORK}/run" --dry-run --keep-other-builds)
if(NOT rc EQUAL 0 OR NOT output MATCHES "7 jobs: 7 finished, 0 to run")
  message(FATAL_ERROR "--keep-other-builds does not accept the marker of another build")
endif()
dial_run_capture(output rc "${REPRODUCE}" ${args} --out "${WORK}/run")
if(NOT rc EQUAL 0 OR NOT output MATCHES "1 by another build of the program"
   OR NOT output MATCHES "1 after a job they need" OR NOT output MATCHES "2 ran, 5 skipped")
  message(FATAL_ERROR "the job of another build and its dependant did not rerun (exit ${rc})")
endif()

# 2b. --figures: the first seed's DIAL TL reruns with --tl-snapshots (its marker lacks them), DIAL's TL at lambda
#     0.1 and 0.9 runs (3 jobs); the three MountainCar PNGs are valid PNGs of 176 pixels height and the width of
#     their panels (24 x 22 cells, 8 pixels a cell, 8-pixel gaps: 192 per panel + 8 per gap).
dial_run_capture(output rc "${REPRODUCE}" ${args} --out "${WORK}/run" --figures)
if(NOT rc EQUAL 0 OR NOT output MATCHES "3 ran, 6 skipped")
  message(FATAL_ERROR "--figures did not run the 3 figure jobs (exit ${rc})")
endif()
file(GLOB snapshots "${WORK}/run/mountain-car/seed1/dial-d1/tl/visitation_step*.csv")
list(LENGTH snapshots n_snapshots)
if(n_snapshots LESS 1 OR n_snapshots GREATER 3)
  message(FATAL_ERROR "expected 1 to 3 training-batch snapshots, found ${n_snapshots}")
endif()
math(EXPR fig12_width "${n_snapshots} * 192 + (${n_snapshots} - 1) * 8")
foreach(pair "fig9a_visitation:792" "fig9b_constraint:1192" "fig12_tl_training:${fig12_width}")
  string(REPLACE ":" ";" pair "${pair}")
  list(GET pair 0 name)
  list(GET pair 1 expected_width)
  set(png "${WORK}/run/figures/mountain-car_${name}.png")
  if(NOT EXISTS "${png}")
    message(FATAL_ERROR "missing ${png}")
  endif()
  file(READ "${png}" header LIMIT 24 HEX)
  string(SUBSTRING "${header}" 0 16 signature)
  string(SUBSTRING "${header}" 24 8 chunk)
  string(SUBSTRING "${header}" 32 8 width_hex)
  string(SUBSTRING "${header}" 40 8 height_hex)
  math(EXPR width "0x${width_hex}")
  math(EXPR height "0x${height_hex}")
  if(NOT signature STREQUAL "89504e470d0a1a0a" OR NOT chunk STREQUAL "49484452" OR NOT width EQUAL expected_width
     OR NOT height EQUAL 176)
    message(FATAL_ERROR "${png}: not a PNG of ${expected_width}x176 (header ${header}, ${width}x${height})")
  endif()
endforeach()
file(READ "${WORK}/run/tables.md" tables)
if(NOT tables MATCHES "mountain-car_fig12_tl_training.png` \\(MountainCar" OR NOT IS_SYMLINK
   "${WORK}/run/mountain-car/seed1/dial-d1/lambda0.9/il")
  message(FATAL_ERROR "tables.md lacks the figure captions, or lambda0.9/il is not a symlink")
endif()

# 3. --dry-run lists the jobs as finished; --tables-only with --write-results replaces only the marker section.
dial_run_capture(output rc "${REPRODUCE}" ${args} --out "${WORK}/run" --dry-run)
if(NOT rc EQUAL 0 OR NOT output MATCHES "7 jobs: 7 finished, 0 to run")
  message(FATAL_ERROR "--dry-run does not list the 7 finished jobs")
endif()
file(WRITE "${WORK}/results.md" "# Results\n\nbefore\n\n<!-- dial-reproduce:begin -->\nold section\n<!-- dial-reproduce:end -->\n\nafter\n")
dial_run_capture(output rc "${REPRODUCE}" ${args} --out "${WORK}/run" --tables-only --write-results "${WORK}/results.md")
file(READ "${WORK}/results.md" results)
if(NOT rc EQUAL 0 OR results MATCHES "old section" OR NOT results MATCHES "^# Results\n\nbefore\n\n<!-- dial-reproduce:begin -->\n## Reproduction"
   OR NOT results MATCHES "<!-- dial-reproduce:end -->\n\nafter\n$")
  message(FATAL_ERROR "--write-results did not replace exactly the marker section:\n${results}")
endif()
if(NOT results MATCHES "\\(7 of 7 jobs finished"
   OR NOT results MATCHES "\\| MountainCar \\| 1 \\| mecl \\|[^\n]*\\| 1/1 \\|"
   OR NOT results MATCHES "\\| MountainCar \\(0.5\\) \\| dial \\|[^\n]*\\| 1/1 \\|")
  message(FATAL_ERROR "--tables-only does not count the 7 finished jobs:\n${results}")
endif()

# 4. A job that fails while the others go on: the TL jobs rerun (their done markers removed), MECL's without its
#    learned constraint (the child exits with status 1); MERL's and DIAL's finish.
foreach(m merl mecl dial)
  file(REMOVE "${WORK}/run/mountain-car/seed1/${m}-d1/tl/done")
endforeach()
file(REMOVE "${WORK}/run/mountain-car/seed1/mecl-d1/il/constraint.bin")
dial_run_capture(output rc "${REPRODUCE}" ${args} --out "${WORK}/run")
if(rc EQUAL 0)
  message(FATAL_ERROR "a failed job must give a non-zero exit")
endif()
if(NOT output MATCHES "failed: mountain-car/seed1/mecl-d1/tl \\(exit status 1" OR NOT output MATCHES "2 ran, 4 skipped")
  message(FATAL_ERROR "the failed TL job is not named with its exit status, or the other jobs did not run")
endif()

# 4b. The expert fails on the folder of finished jobs (--bin-dir names no programs): its 6 dependants are not run
#     and keep their old done markers and metrics.json, which the tables must not count (they once did: n 1/1).
dial_run_capture(output rc "${REPRODUCE}" ${args} --out "${WORK}/run" --bin-dir "${WORK}/no-such-folder")
if(rc EQUAL 0 OR NOT output MATCHES "failed: mountain-car/seed1/expert" OR NOT output MATCHES "6 not run")
  message(FATAL_ERROR "the failed expert is not named, or its dependants ran (exit ${rc})")
endif()
if(NOT EXISTS "${WORK}/run/mountain-car/seed1/merl-d1/il/done")
  message(FATAL_ERROR "the blocked MERL IL lost its old done marker: the check below tests nothing")
endif()
file(READ "${WORK}/run/tables.md" tables)
if(NOT tables MATCHES "\\(0 of 7 jobs finished" OR tables MATCHES "1/1 \\|")
  message(FATAL_ERROR "tables.md counts jobs that did not run (blocked, with old markers):\n${tables}")
endif()

# 5. A failing job (the programs are not in --bin-dir): non-zero exit, the job named, its dependants not run.
dial_run_capture(output rc "${REPRODUCE}" ${args} --out "${WORK}/fail" --bin-dir "${WORK}/no-such-folder")
if(rc EQUAL 0)
  message(FATAL_ERROR "a failed job must give a non-zero exit")
endif()
if(NOT output MATCHES "failed: mountain-car/seed1/expert" OR NOT output MATCHES "6 not run")
  message(FATAL_ERROR "the failed job is not named, or its dependants ran")
endif()

# 6. Seeds that are not 64-bit whole numbers, and an output folder that cannot be made, fail naming the value
# (std::stoull once wrapped "-1" and threw on an overflow; a file system error once ended the program).
dial_expect_failure("--seeds: '99999999999999999999' is not a non-negative integer of at most 64 bits"
                    "a seed beyond 64 bits" "${REPRODUCE}" --seeds 99999999999999999999 --dry-run)
dial_expect_failure("--seeds: '' \\(in '-1'\\) is not a non-negative integer" "a negative seed" "${REPRODUCE}"
                    --seeds -1 --dry-run)
file(WRITE "${WORK}/a-file" "")
dial_expect_failure("cannot create the output folder '[^']*a-file/out'" "an --out under a file" "${REPRODUCE}"
                    ${args} --out "${WORK}/a-file/out")

# 7. -j below 1 (once silently all hardware threads), an empty --out (once a file system error not naming the
#    flag) and a --steps-scale whose step counts leave std::llround's range fail naming the flag and value.
dial_expect_failure("-j/--jobs must be at least 1, got 0" "-j 0" "${REPRODUCE}" --envs mountain-car -j 0 --dry-run)
dial_expect_failure("-j/--jobs must be at least 1, got -3" "--jobs -3" "${REPRODUCE}" --envs mountain-car --jobs -3
                    --dry-run)
dial_expect_failure("--steps-scale [0-9.]+e\\+300 gives mountain-car's expert stage [^ ]+ steps, more than 1e15"
                    "--steps-scale 1e300" "${REPRODUCE}" --envs mountain-car --steps-scale 1e300 --dry-run)
dial_expect_empty_value("--out: the output folder must not be empty" "${WORK}" "${REPRODUCE}" --out --dry-run)

# 8. An empty value is refused naming the flag (CLI11 read --demos '' as 0 and --bin-dir '' as "not given"), and
#    --tables-only refuses --dry-run and a folder with no finished job (it wrote a table of "-" cells, exit 0),
#    leaving no folder behind.
set(empty_cases 0)
foreach(flag --demos --tl-demos --steps-scale --eval-episodes --jobs --bin-dir --write-results --figures-dir)
  dial_expect_empty_value("${flag}: (an empty value|'' is not a whole number)" "${WORK}" "${REPRODUCE}" ${flag}
                          --envs mountain-car --dry-run)
  math(EXPR empty_cases "${empty_cases} + 1")
endforeach()
if(NOT empty_cases EQUAL 8)
  message(FATAL_ERROR "${empty_cases} empty-value cases ran, not 8")
endif()
dial_expect_failure("--demos: '10k' is not a whole number" "--demos 10k" "${REPRODUCE}" --demos 10,10k --dry-run)
dial_expect_failure("--dry-run excludes --tables-only" "--tables-only with --dry-run" "${REPRODUCE}" ${args}
                    --out "${WORK}/run" --tables-only --dry-run)
dial_expect_failure("--tables-only: none of the 7 jobs in '[^']*/nothing' is finished" "--tables-only on no job"
                    "${REPRODUCE}" ${args} --out "${WORK}/nothing" --tables-only)
if(EXISTS "${WORK}/nothing")
  message(FATAL_ERROR "--tables-only on no finished job made its output folder")
endif()
