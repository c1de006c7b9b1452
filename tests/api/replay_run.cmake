# replay_run.cmake -- the replay.* tests: runs insitu_replay on saved data and checks its frames.
#
# cmake -DREPLAY=... -DCHECK=... -DWORK=... -DPARAMS=file.ini -DINPUTS="a|b" -DFRAMES="f0|f1"
#       [-DSTEPS="0|1"] [-DARGS="--knn|16"] [-DLAYERS=1] [-DREPLACE="from=>to|..."]
#       [-DREFERENCE=rmse_tolerance] [-DEXPECT_FAILED=n] -P replay_run.cmake
#
# PARAMS is copied into WORK (its relative [output] directory, frames/, lands there), with each
# REPLACE pair applied to its text. insitu_replay must exit 0 and report every frame; each
# frame in FRAMES (names under WORK/frames) is then checked by `replay_check frame` (finite,
# non-empty, header step from STEPS, the grid.* and points.* layers with LAYERS=1), and no
# temporary file may be left.
# With REFERENCE set, the run is made twice: once as given (the GPU path) and once with
# "quality = reference" in the params (the double-precision CPU reference renderer, through
# the same public API), and the first frame of each is compared: RMSE <= REFERENCE.
# With EXPECT_FAILED=n, n of the inputs are bad: insitu_replay must exit 1, name each, report
# "inputs failed: n of N", and still write the frames of the good inputs (checked as above).
foreach(v REPLAY CHECK WORK PARAMS INPUTS FRAMES)
  if(NOT DEFINED ${v})
    message(FATAL_ERROR "replay_run.cmake: -D${v}=... is required")
  endif()
endforeach()
string(REPLACE "|" ";" inputs "${INPUTS}")
# Inputs under DATA_DIR (the real data sets, ../shared/data) and the files in NEEDS must be
# there: when one is absent the test skips (the add_test's SKIP_REGULAR_EXPRESSION matches the
# line below) rather than fails. Inputs elsewhere may be absent on purpose (bad_inputs_skipped).
cmake_policy(SET CMP0057 NEW) # if(... IN_LIST ...) in a script
string(REPLACE "|" ";" needs "${NEEDS}")
foreach(f IN LISTS inputs needs)
  if(DEFINED DATA_DIR AND NOT DATA_DIR STREQUAL "")
    string(FIND "${f}" "${DATA_DIR}/" at)
    if((at EQUAL 0 OR f IN_LIST needs) AND NOT EXISTS "${f}")
      message("insitu-test-skip: needs data: ${f} is absent. The real data sets live in "
              "../shared/data beside the project (../shared/data/README.md says what each is and "
              "where it comes from); configure with -DINSITU_DATA_DIR=FOLDER to read them from elsewhere")
      return()
    endif()
  endif()
endforeach()
string(REPLACE "|" ";" frames "${FRAMES}")
string(REPLACE "|" ";" steps "${STEPS}")
string(REPLACE "|" ";" args "${ARGS}")
string(REPLACE "|" ";" replaces "${REPLACE}")

file(REMOVE_RECURSE "${WORK}")
file(MAKE_DIRECTORY "${WORK}")
file(READ "${PARAMS}" text)
foreach(pair IN LISTS replaces)
  string(REPLACE "=>" ";" ft "${pair}")
  list(GET ft 0 from)
  list(GET ft 1 to)
  string(FIND "${text}" "${from}" at)
  if(at LESS 0)
    message(FATAL_ERROR "replay_run.cmake: '${from}' is not in ${PARAMS}")
  endif()
  string(REPLACE "${from}" "${to}" text "${text}")
endforeach()
get_filename_component(params_name "${PARAMS}" NAME)
set(params "${WORK}/${params_name}")
file(WRITE "${params}" "${text}")

function(run_replay params_file label)
  set(command "${REPLAY}" ${args} "${params_file}" ${inputs})
  string(REPLACE ";" " " command_text "${command}")
  message(STATUS "running (${label}): ${command_text}")
  execute_process(COMMAND ${command} WORKING_DIRECTORY "${WORK}"
    RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  message(STATUS "stdout:\n${out}")
  if(NOT err STREQUAL "")
    message(STATUS "stderr:\n${err}")
  endif()
  set(want_rc 0)
  set(want_failed 0)
  if(DEFINED EXPECT_FAILED)
    set(want_rc 1)
    set(want_failed ${EXPECT_FAILED})
  endif()
  if(NOT rc STREQUAL "${want_rc}")
    message(FATAL_ERROR "insitu_replay exited with '${rc}', want ${want_rc} (stderr above)")
  endif()
  list(LENGTH inputs n)
  if(NOT out MATCHES "frames written: [0-9]+, inputs failed: ${want_failed} of ${n}")
    message(FATAL_ERROR "insitu_replay did not report 'inputs failed: ${want_failed} of ${n}'")
  endif()
  if(DEFINED EXPECT_FAILED AND NOT err MATCHES "insitu_replay: ")
    message(FATAL_ERROR "insitu_replay named no failed input on stderr")
  endif()
endfunction()

run_replay("${params}" "GPU")
list(LENGTH frames nframes)
math(EXPR last "${nframes} - 1")
set(problems "")
foreach(i RANGE ${last})
  list(GET frames ${i} f)
  set(check_args frame "${WORK}/frames/${f}")
  if(steps)
    list(GET steps ${i} s)
    list(APPEND check_args --step ${s})
  endif()
  if(LAYERS)
    list(APPEND check_args --layers)
  endif()
  execute_process(COMMAND "${CHECK}" ${check_args} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  message(STATUS "${out}${err}")
  if(NOT rc STREQUAL "0")
    string(APPEND problems "  ${f}: ${err}\n")
  endif()
endforeach()
file(GLOB_RECURSE temporaries "${WORK}/*.tmp*")
if(temporaries)
  string(APPEND problems "  temporary files left behind: ${temporaries}\n")
endif()

if(DEFINED REFERENCE AND NOT problems)
  list(GET frames 0 f0)
  file(RENAME "${WORK}/frames/${f0}" "${WORK}/gpu_${f0}")
  string(REGEX REPLACE "quality = [a-z]+" "quality = reference" reftext "${text}")
  if(reftext STREQUAL text)
    message(FATAL_ERROR "replay_run.cmake: ${PARAMS} has no 'quality = ...' line to switch")
  endif()
  file(WRITE "${WORK}/reference_${params_name}" "${reftext}")
  run_replay("${WORK}/reference_${params_name}" "reference renderer")
  execute_process(COMMAND "${CHECK}" compare "${WORK}/gpu_${f0}" "${WORK}/frames/${f0}" ${REFERENCE}
    RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  message(STATUS "${out}${err}")
  if(NOT rc STREQUAL "0")
    string(APPEND problems "  GPU frame vs reference renderer: ${err}\n")
  endif()
endif()

if(NOT problems STREQUAL "")
  message(FATAL_ERROR "replay test failed:\n${problems}")
endif()
message(STATUS "replay: ${nframes} frames checked")
