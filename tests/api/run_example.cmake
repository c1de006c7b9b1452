# run_example.cmake -- the test example.blast: runs the blast example and checks its frames.
#
# cmake -DEXE=... -DWORK=... -DPARAMS=.../blast_test.ini [-DSTEPS=6] [-DGRID=32]
#       [-DPARTICLES=2000] -P run_example.cmake
#
# PARAMS is copied into WORK, so its relative output directory puts the frames under WORK.
# The example runs with --require-frames (exit 1 if any insitu call failed). Then: exactly
# the expected frames must exist, one per camera for every step that is a multiple of
# [output] every among steps 1..STEPS, each starting with the EXR magic number, and no
# temporary file (*.tmp*) may be left anywhere under WORK.
foreach(v EXE WORK PARAMS)
  if(NOT DEFINED ${v})
    message(FATAL_ERROR "run_example.cmake: -D${v}=... is required")
  endif()
endforeach()
if(NOT DEFINED STEPS)
  set(STEPS 6)
endif()
if(NOT DEFINED GRID)
  set(GRID 32)
endif()
if(NOT DEFINED PARTICLES)
  set(PARTICLES 2000)
endif()

file(REMOVE_RECURSE "${WORK}")
file(MAKE_DIRECTORY "${WORK}")
get_filename_component(params_name "${PARAMS}" NAME)
file(COPY "${PARAMS}" DESTINATION "${WORK}")
set(params "${WORK}/${params_name}")

# Read what the frames depend on from the params file: [output] directory, pattern, every,
# step_digits, and the [camera NAME] sections in order.
file(READ "${params}" text)
string(REPLACE ";" "<semicolon>" text "${text}")  # a CMake list separator otherwise
string(REPLACE "\r" "" text "${text}")
string(REPLACE "\n" ";" lines "${text}")
set(section "")
set(cameras "")
set(out_directory "")
set(out_pattern "")
set(out_every "")
set(out_digits "")
foreach(line IN LISTS lines)
  string(REGEX REPLACE "(^|[ \t])<semicolon>.*$" "" line "${line}")
  string(REGEX REPLACE "^[ \t]*#.*$" "" line "${line}")
  string(STRIP "${line}" line)
  if(line MATCHES "^\\[([^]]*)\\]$")
    string(STRIP "${CMAKE_MATCH_1}" section)
    if(section MATCHES "^camera[ \t]+(.+)$")
      string(STRIP "${CMAKE_MATCH_1}" cam)
      list(APPEND cameras "${cam}")
    endif()
  elseif(section STREQUAL "output" AND line MATCHES "^([a-z_]+)[ \t]*=[ \t]*(.*)$")
    set(key "${CMAKE_MATCH_1}")
    string(STRIP "${CMAKE_MATCH_2}" value)
    if(key STREQUAL "directory")
      set(out_directory "${value}")
    elseif(key STREQUAL "pattern")
      set(out_pattern "${value}")
    elseif(key STREQUAL "every")
      set(out_every "${value}")
    elseif(key STREQUAL "step_digits")
      set(out_digits "${value}")
    endif()
  endif()
endforeach()
list(LENGTH cameras camera_count)
if(out_directory STREQUAL "" OR out_pattern STREQUAL "" OR NOT out_every MATCHES "^[1-9][0-9]*$"
   OR camera_count EQUAL 0)
  message(FATAL_ERROR "run_example.cmake: ${PARAMS} must set [output] directory, pattern, "
                      "every (a positive integer) and at least one [camera NAME]; read "
                      "directory='${out_directory}' pattern='${out_pattern}' "
                      "every='${out_every}' cameras='${cameras}'")
endif()
if(NOT out_digits MATCHES "^[0-9]+$")
  message(FATAL_ERROR "run_example.cmake: ${PARAMS}: this test needs [output] step_digits set")
endif()
if(IS_ABSOLUTE "${out_directory}")
  set(frames_dir "${out_directory}")
else()
  set(frames_dir "${WORK}/${out_directory}")
endif()

set(command "${EXE}" "${params}" ${STEPS} --grid ${GRID} --particles ${PARTICLES} --require-frames)
string(REPLACE ";" " " command_text "${command}")
message(STATUS "running: ${command_text}")
execute_process(COMMAND ${command}
  WORKING_DIRECTORY "${WORK}"
  RESULT_VARIABLE rc
  OUTPUT_VARIABLE out
  ERROR_VARIABLE err)
message(STATUS "stdout:\n${out}")
if(NOT err STREQUAL "")
  message(STATUS "stderr:\n${err}")
endif()
# FOREIGN_LEAKS_OK (the LAMMPS example in the sanitizer build): a run whose only error is
# LeakSanitizer's report of leaks none of whose stack frames is insitu's or the example's
# passes. Open MPI (under LAMMPS) now and then leaks a few bytes in a component it has
# dlclose()d by exit (libmca_common_monitoring was one, found with LD_DEBUG=files): the frame
# then reads "<unknown module>", or the name of whatever was mapped there since, so
# tests/sanitize/lsan_mpi.supp cannot match it (~15% of runs failed). A leak with a frame in
# the example, the library or this source tree still fails.
if(NOT rc STREQUAL "0" AND FOREIGN_LEAKS_OK)
  get_filename_component(source_root "${CMAKE_CURRENT_LIST_DIR}/../.." ABSOLUTE)
  string(FIND "${err}" "=================================================================" report_at)
  set(foreign_only FALSE)
  if(report_at GREATER_EQUAL 0)
    string(SUBSTRING "${err}" 0 ${report_at} before_report)
    string(STRIP "${before_report}" before_report)
    string(REGEX MATCHALL "ERROR: [A-Za-z]+Sanitizer: [^\n]*" sanitizer_errors "${err}")
    string(REGEX MATCHALL "\n +#[0-9]+ [^\n]*" frames "${err}")
    list(LENGTH frames frame_count)
    if(before_report STREQUAL "" AND frame_count GREATER 0 AND
       sanitizer_errors STREQUAL "ERROR: LeakSanitizer: detected memory leaks")
      set(foreign_only TRUE)
      foreach(frame IN LISTS frames)
        string(FIND "${frame}" "${source_root}/" in_tree)
        string(FIND "${frame}" "${EXE}" in_exe)
        if(in_tree GREATER_EQUAL 0 OR in_exe GREATER_EQUAL 0 OR frame MATCHES "insitu")
          set(foreign_only FALSE)
        endif()
      endforeach()
    endif()
  endif()
  if(foreign_only)
    message(STATUS "passing: the only error is LeakSanitizer's report of leaks with no frame "
                   "in insitu or the example (${frame_count} frames; see above)")
    set(rc 0)
  endif()
endif()
if(NOT rc STREQUAL "0")
  message(FATAL_ERROR "example.blast: ${EXE} exited with '${rc}', want 0 (stderr above)")
endif()

# The frames expected: steps 1..STEPS that are multiples of every, each camera.
math(EXPR rendered_steps "${STEPS} / ${out_every}")
math(EXPR expected "${rendered_steps} * ${camera_count}")
set(expected_files "")
if(rendered_steps GREATER 0)
  foreach(i RANGE 1 ${rendered_steps})
    math(EXPR step "${i} * ${out_every}")
    string(LENGTH "${step}" len)
    set(padded "${step}")
    while(len LESS out_digits)
      set(padded "0${padded}")
      math(EXPR len "${len} + 1")
    endwhile()
    foreach(cam IN LISTS cameras)
      string(REPLACE "{camera}" "${cam}" name "${out_pattern}")
      string(REPLACE "{step}" "${padded}" name "${name}")
      list(APPEND expected_files "${name}")
    endforeach()
  endforeach()
endif()

file(GLOB frames RELATIVE "${frames_dir}" "${frames_dir}/*.exr")
list(LENGTH frames frame_count)
set(problems "")
if(NOT frame_count EQUAL expected)
  string(APPEND problems "  ${frame_count} .exr files in ${frames_dir}, want ${expected} "
                         "(${rendered_steps} rendered steps x ${camera_count} cameras): "
                         "found '${frames}'\n")
endif()
foreach(name IN LISTS expected_files)
  set(path "${frames_dir}/${name}")
  if(NOT EXISTS "${path}")
    string(APPEND problems "  missing frame ${path}\n")
    continue()
  endif()
  file(READ "${path}" magic LIMIT 4 HEX)
  if(NOT magic STREQUAL "762f3101")
    string(APPEND problems "  ${path} does not start with the EXR magic number "
                           "(got '${magic}', want 762f3101)\n")
  endif()
endforeach()

file(GLOB_RECURSE temporaries "${WORK}/*.tmp*")
if(temporaries)
  string(APPEND problems "  temporary files left behind: ${temporaries}\n")
endif()

if(NOT out MATCHES "frames written: ${expected} ")
  string(APPEND problems "  the example did not report 'frames written: ${expected}'\n")
endif()

if(NOT problems STREQUAL "")
  message(FATAL_ERROR "example.blast failed:\n${problems}")
endif()
message(STATUS "example.blast: ${frame_count} frames as expected, no temporary files left")
