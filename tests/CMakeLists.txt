# The tests, in folders by what they need (the CTest names say what is checked):
#   support/  check.h (the CHECK macros and main), scene_util.h (a GL renderer, transfer
#             functions, image metrics), octree_update_util.h, exr_read.c/.h (reads frames
#             back: the insitu_test_support library every test program links)
#   unit/     one subsystem each, no GL: util, params, exr, colormap, transfer, camera, reference
#   octree/   the point octree on the CPU alone: octree, octree_build/_threads, octree_update
#   gl/       through the GL renderer (EGL, llvmpipe on CI): render, particles, farfield,
#             extremes, robust, threads, octree_update (its GL cases)
#   api/      the public API and its clients: api, Fortran, VTK adapter, headers as C/C++,
#             install/ (installed package consumers), replay_* and run_example.cmake (examples)
#   bench/    insitu_bench (its quick forms run as tests)
#   fuzz/     libFuzzer targets (-DINSITU_FUZZ=ON, tools/ci_extra.sh)
#   cmake/    each topic's registrations (TOPIC.cmake, included at the end)

# Real simulation data (Enzo, Gadget-2, VTK's samples; ../shared/data/README.md says what and
# whence): the replay tests, the readers' tests and the tradeoff bench's Enzo scene read it from
# here. Where it is absent those tests skip, naming the data (CTest's skip code 77).
set(INSITU_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data" CACHE PATH
    "Folder of the real simulation data sets the replay tests read (../shared/data beside the project)")
if(NOT EXISTS "${INSITU_DATA_DIR}/README.md")
  message(STATUS "insitu: no test data in ${INSITU_DATA_DIR}: the tests that read it will skip")
endif()

# Groups of tests left out at configure time, and why: insitu_left_out(GROUP REASON) records
# one; the list is written to tests/left_out.txt in the build folder, which tests/run.sh prints
# after ctest (and fails on in CI).
set_property(GLOBAL PROPERTY INSITU_LEFT_OUT "")
function(insitu_left_out group reason)
  set_property(GLOBAL APPEND PROPERTY INSITU_LEFT_OUT "${group}: ${reason}")
  message(STATUS "insitu: tests left out: ${group}: ${reason}")
endfunction()

# Test support: the EXR reader (tests/support/exr_read.c) the tests and replay_check read
# frames back with, and the shared test headers (check.h, scene_util.h).
add_library(insitu_test_support STATIC support/exr_read.c)
target_include_directories(insitu_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/support)
target_link_libraries(insitu_test_support PUBLIC insitu_internal OpenEXR::OpenEXRCore)
target_compile_options(insitu_test_support PRIVATE -Wall -Wextra -Wpedantic)

# One CTest entry per case, each in its own process, with a timeout.
# insitu_test_program(NAME SOURCE [PREFIX P] CASES...) builds tests/SOURCE (a path relative to
# tests/, e.g. unit/test_util.c) as test_NAME and adds NAME.CASE for each case, or P.CASE with
# PREFIX (two programs, one prefix: octree_update's CPU and GL cases); a source that does not
# exist yet is skipped at configure time.
function(insitu_test_program name source)
  if(NOT EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${source})
    return()
  endif()
  cmake_parse_arguments(T "" "PREFIX" "" ${ARGN})
  set(prefix ${name})
  if(DEFINED T_PREFIX)
    set(prefix ${T_PREFIX})
  endif()
  add_executable(test_${name} ${source})
  target_link_libraries(test_${name} PRIVATE insitu_test_support)
  target_compile_options(test_${name} PRIVATE -Wall -Wextra)
  target_compile_definitions(test_${name} PRIVATE
    INSITU_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    INSITU_DATA_DIR="${INSITU_DATA_DIR}"
    INSITU_TEST_TMP="${CMAKE_CURRENT_BINARY_DIR}/tmp")
  foreach(c IN LISTS T_UNPARSED_ARGUMENTS)
    add_test(NAME ${prefix}.${c} COMMAND test_${name} ${c})
    set_tests_properties(${prefix}.${c} PROPERTIES TIMEOUT 300 SKIP_RETURN_CODE 77)
  endforeach()
endfunction()
file(MAKE_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/tmp)

insitu_test_program(util unit/test_util.c overflow join_path)
insitu_test_program(params unit/test_params.c
  roundtrip unknown_section unknown_key bad_value missing_required duplicate_camera
  line_too_long defaults presets pattern_safety limits)
insitu_test_program(exr unit/test_exr.c
  roundtrip_half roundtrip_float attributes compressions layers temp_file_and_rename
  unwritable_dir)
insitu_test_program(colormap unit/test_colormap.c
  builtins_exist builtin_endpoints paraview_preset paraview_named paraview_errors srgb)
insitu_test_program(transfer unit/test_transfer.c scale_linear scale_log curve data_range)
insitu_test_program(camera unit/test_camera.c basis orbit pixel_rays matrices)
insitu_test_program(reference unit/test_reference.c
  constant_cube single_particle_closed_form particle_partial_chord ordering nan_transparent
  tolerance_converges)
insitu_test_program(octree octree/test_octree.c
  invariants_random coincident_max_depth root_box_fits encode_decode far_from_origin
  empty_and_single auto_threshold)
insitu_test_program(render gl/test_render.c
  analytic_cube gl_vs_reference orientation nan_inf_transparent step_independence)
insitu_test_program(particles gl/test_particles.c
  single_exact seam ordering modes_vs_reference edge_cases gpu_buffers_decode layers_sum
  shader_features list_overflow multipass)
insitu_test_program(api api/test_api.c
  bad_arguments step_before_grid create_errors result_strings version dims_overflow
  frame_files every_n nan_counted_in_log no_display_message locale_decimal_comma)

# The public header compiles as C11 and as C++ with -Wall -Wextra -Werror.
add_library(test_header_c OBJECT api/header_c.c)
target_compile_options(test_header_c PRIVATE -std=c11 -Wall -Wextra -Wpedantic -Werror)
target_include_directories(test_header_c PRIVATE ${PROJECT_SOURCE_DIR}/insitu/include)
add_library(test_header_cxx OBJECT api/header_cxx.cpp)
target_compile_options(test_header_cxx PRIVATE -Wall -Wextra -Wpedantic -Werror)
target_include_directories(test_header_cxx PRIVATE ${PROJECT_SOURCE_DIR}/insitu/include)

# Installed package: build a tiny program against it with find_package and with pkg-config.
add_test(NAME install.consumers
  COMMAND ${CMAKE_COMMAND} -DSRC=${PROJECT_SOURCE_DIR} -DBIN=${PROJECT_BINARY_DIR}
          -DWORK=${CMAKE_CURRENT_BINARY_DIR}/install_check
          -DTOOLS=$<$<TARGET_EXISTS:insitu_replay>:insitu_replay> -DDATA=${INSITU_DATA_DIR}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/api/install/check_install.cmake)
set_tests_properties(install.consumers PROPERTIES TIMEOUT 600)

# The examples run as tests so they never rot.
if(NOT TARGET insitu_example_blast)
  insitu_left_out("example.*, replay.*" "the examples and the replay tool are not built (-DINSITU_BUILD_EXAMPLES=OFF)")
endif()
if(TARGET insitu_example_blast)
  add_test(NAME example.blast COMMAND ${CMAKE_COMMAND}
    -DEXE=$<TARGET_FILE:insitu_example_blast> -DWORK=${CMAKE_CURRENT_BINARY_DIR}/example_blast
    -DPARAMS=${PROJECT_SOURCE_DIR}/examples/blast/blast_test.ini
    -P ${CMAKE_CURRENT_SOURCE_DIR}/api/run_example.cmake)
  set_tests_properties(example.blast PROPERTIES TIMEOUT 600)
endif()

# The benchmark: a program (built by default); CTest only runs its quick form.
file(GLOB INSITU_BENCH_SCENES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench/scene_*.c)
add_executable(insitu_bench bench/bench_main.c ${INSITU_BENCH_SCENES})
target_link_libraries(insitu_bench PRIVATE insitu_internal)
target_compile_options(insitu_bench PRIVATE -Wall -Wextra)
# Installed beside the library too: a user's own machine (a GPU, tools/gpu_check.sh) measured
# the same way. It links libinsitu statically; the rpath is for the day it does not.
set_target_properties(insitu_bench PROPERTIES INSTALL_RPATH "${INSITU_TOOL_RPATH}")
install(TARGETS insitu_bench RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
add_test(NAME bench.paper_quick COMMAND insitu_bench --scene paper --quick --frames 2
         --csv ${CMAKE_CURRENT_BINARY_DIR}/bench_paper_quick.csv)
set_tests_properties(bench.paper_quick PROPERTIES TIMEOUT 600)


# Each topic registers its tests in tests/cmake/TOPIC.cmake (robustness, incremental octree,
# adapters, ...), so topics do not edit one list.
file(GLOB INSITU_TEST_TOPICS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cmake/*.cmake)
list(SORT INSITU_TEST_TOPICS)
foreach(topic IN LISTS INSITU_TEST_TOPICS)
  include(${topic})
endforeach()

get_property(left_out GLOBAL PROPERTY INSITU_LEFT_OUT)
list(JOIN left_out "\n" left_out_text)
if(left_out_text)
  string(APPEND left_out_text "\n")
endif()
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/left_out.txt "${left_out_text}")
