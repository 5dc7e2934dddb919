# dial-plot-curves (run by CTest with -DPROGRAM=<dial-plot-curves> -DWORK=<scratch folder>): two small curve files
# give one SVG with both panels, both files' lines (the second column dashed), the reference line and the legend;
# malformed specifications and missing columns fail with a message naming the value, and write nothing.
file(REMOVE_RECURSE "${WORK}")
file(MAKE_DIRECTORY "${WORK}")
include("${CMAKE_CURRENT_LIST_DIR}/../run_capture.cmake")

file(WRITE "${WORK}/a.csv" "environment_steps,cost_return,learned_cost,expert_cost\n1000,12,0.5,0.4\n2000,8,0.4,nan\n3000,3,0.3,0.35\n")
file(WRITE "${WORK}/b.csv" "environment_steps,cost_return,learned_cost,expert_cost\n1000,20,0.7,0.6\n2000,15,0.6,0.5\n3000,9,0.5,0.45\n")
set(out "${WORK}/fig.svg")
dial_expect_success(output "the two-panel figure" "${PROGRAM}" --out "${out}" --title "A & B"
                    --curve "seed 1=${WORK}/a.csv" --curve "seed 2=${WORK}/b.csv"
                    --panel "y=cost_return|title=training CR|hline=5:d = 5"
                    --panel "y=learned_cost,expert_cost|title=learned cost|ymin=0|ymax=1")
if(NOT output MATCHES "wrote .*fig.svg \\(2 panels, 2 curves\\)")
  message(FATAL_ERROR "unexpected output: ${output}")
endif()
file(READ "${out}" svg)
foreach(needle IN ITEMS "<svg xmlns=\"http://www.w3.org/2000/svg\"" "A &amp; B" ">training CR<" ">learned cost<"
                        ">d = 5<" ">seed 1<" ">seed 2<" "stroke-dasharray=\"6 4\""
                        "learned_cost (solid), expert_cost (dashed)" "</svg>")
  string(FIND "${svg}" "${needle}" at)
  if(at EQUAL -1)
    message(FATAL_ERROR "fig.svg lacks '${needle}'")
  endif()
endforeach()
# Panel 1: a's and b's lines. Panel 2: a's and b's solid lines, b's dashed line, and a's dashed column broken by
# its nan into two single points, drawn as dots: 5 polylines and 2 dots.
string(REGEX MATCHALL "<polyline" lines "${svg}")
list(LENGTH lines polylines)
string(REGEX MATCHALL "<circle" dots "${svg}")
list(LENGTH dots circles)
if(NOT polylines EQUAL 5 OR NOT circles EQUAL 2)
  message(FATAL_ERROR "expected 5 polylines and 2 dots, got ${polylines} and ${circles}")
endif()
find_program(xmllint_program xmllint)
if(xmllint_program)
  dial_expect_success(lint "xmllint --noout fig.svg" "${xmllint_program}" --noout "${out}")
endif()

set(base --out "${WORK}/bad.svg" --curve "seed 1=${WORK}/a.csv")
dial_expect_failure("--panel 'title=x' needs y=COLUMN" "a panel without y" "${PROGRAM}" ${base} --panel "title=x")
dial_expect_failure("unknown field 'colour'" "an unknown field" "${PROGRAM}" ${base} --panel "y=cost_return|colour=red")
dial_expect_failure("hline: 'five' is not a number" "a bad hline" "${PROGRAM}" ${base} --panel "y=cost_return|hline=five")
dial_expect_failure("--curve 'seed 1' \\(.*a.csv\\): CsvTable: no column 'kappa' \\(columns: environment_steps"
                    "a missing column" "${PROGRAM}" ${base} --panel "y=kappa")
dial_expect_failure("the y range \\[1, 0\\] is empty or reversed" "a reversed range" "${PROGRAM}" ${base}
                    --panel "y=cost_return|ymin=1|ymax=0")
dial_expect_failure("--curve label 'seed 1' twice" "a repeated label" "${PROGRAM}" ${base}
                    --curve "seed 1=${WORK}/b.csv" --panel "y=cost_return")
dial_expect_failure("--curve 'b.csv' must be LABEL=FILE" "a curve without label" "${PROGRAM}" ${base}
                    --curve "b.csv" --panel "y=cost_return")
dial_expect_failure("cannot open" "a missing file" "${PROGRAM}" --out "${WORK}/bad.svg"
                    --curve "x=${WORK}/missing.csv" --panel "y=cost_return")
# A column with no finite point names the column and the files (write_svg_plot's message named only the panel's
# index), and an --out in a folder that does not exist fails before any CSV is read (here: a missing one).
file(WRITE "${WORK}/nan.csv" "environment_steps,kappa\n1000,nan\n2000,inf\n")
dial_expect_failure("the --panel of y=kappa: no finite point against 'environment_steps' in [^ ]*/nan.csv, and no \
hline to draw" "a column without a finite point" "${PROGRAM}" --out "${WORK}/bad.svg" --curve "x=${WORK}/nan.csv"
                    --panel "y=kappa")
dial_expect_failure("--out '[^']*/no-folder/fig.svg': the folder '[^']*/no-folder' does not exist"
                    "an --out in a missing folder" "${PROGRAM}" --out "${WORK}/no-folder/fig.svg"
                    --curve "x=${WORK}/missing.csv" --panel "y=cost_return")
if(EXISTS "${WORK}/bad.svg")
  message(FATAL_ERROR "a rejected run wrote bad.svg")
endif()
# A non-finite y bound (PlotPanel once took nan as "automatic") or reference line, and --columns / --width /
# --height out of write_svg_plot's limits, fail in the parser naming the field or flag and the value.
dial_expect_failure("--panel 'y=cost_return\\|ymin=nan': ymin must be a finite number, got 'nan'" "ymin=nan"
                    "${PROGRAM}" ${base} --panel "y=cost_return|ymin=nan")
dial_expect_failure("ymax must be a finite number, got 'inf'" "ymax=inf" "${PROGRAM}" ${base}
                    --panel "y=cost_return|ymax=inf")
dial_expect_failure("hline must be a finite number, got '-inf'" "hline=-inf" "${PROGRAM}" ${base}
                    --panel "y=cost_return|hline=-inf:x")
dial_expect_failure("--columns must be at least 1, got 0" "--columns 0" "${PROGRAM}" ${base} --columns 0
                    --panel "y=cost_return")
dial_expect_failure("--width must be at least 160 pixels, got 159" "--width 159" "${PROGRAM}" ${base} --width 159
                    --panel "y=cost_return")
dial_expect_failure("unknown flag '--bogus'" "an unknown last flag" "${PROGRAM}" ${base} --bogus)
dial_expect_failure("--width is given twice" "--width twice" "${PROGRAM}" ${base} --width 400 --width 500)
dial_expect_failure("--height must be at least 120 pixels, got 0" "--height 0" "${PROGRAM}" ${base} --height 0
                    --panel "y=cost_return")
if(EXISTS "${WORK}/bad.svg")
  message(FATAL_ERROR "a rejected run wrote bad.svg")
endif()
