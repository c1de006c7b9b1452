# Adapters and real clients (issue 7): the replay tool on every data set in ../shared/data,
# its readers, the VTK adapter, the Fortran module and example, the LAMMPS example.
# The data folder (tests/CMakeLists.txt: INSITU_DATA_DIR, ../shared/data by default); a replay
# test whose input under it is absent skips, naming the data.
set(INSITU_SHARED_DATA ${INSITU_DATA_DIR})
# Imported targets and results of find_package are scoped to the folder that found them.
find_package(HDF5 QUIET COMPONENTS C)
if(TARGET insitu_vtk)
  find_package(VTK 9 QUIET COMPONENTS CommonCore CommonDataModel)
endif()

# ---------------------------------------------------------------- replay readers
if(NOT HDF5_FOUND)
  insitu_left_out("replay.enzo_*, replay.gadget_hdf5, replay_readers' HDF5 cases (skip)"
    "HDF5 (libhdf5-dev) not found")
endif()
if(NOT TARGET insitu_vtk)
  insitu_left_out("vtk_adapter.*, replay.vtk_*" "VTK 9 (libvtk9-dev) not found")
endif()
if(NOT TARGET insitu_fortran)
  insitu_left_out("fortran.*, example.fortran*, install.fortran_consumer" "no Fortran compiler (gfortran)")
endif()
if(NOT TARGET insitu_example_lammps AND TARGET insitu_example_blast)
  insitu_left_out("example.lammps*" "LAMMPS's C library (liblammps-dev) not found")
endif()

if(TARGET insitu_replay_readers)
  insitu_test_program(replay_readers api/test_replay_readers.c
    gadget1_real gadget1_damaged npy_real_and_damaged knn_vs_brute_force enzo_hierarchy_errors
    enzo_real gadget_hdf5_roundtrip deposit_conserves_count random_corruption)
  target_link_libraries(test_replay_readers PRIVATE insitu_replay_readers)
  target_include_directories(test_replay_readers PRIVATE ${PROJECT_SOURCE_DIR}/examples/replay)
  if(HDF5_FOUND)
    target_compile_definitions(test_replay_readers PRIVATE INSITU_REPLAY_HAVE_HDF5)
    target_include_directories(test_replay_readers PRIVATE ${HDF5_C_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS})
    target_link_libraries(test_replay_readers PRIVATE ${HDF5_C_LIBRARIES})
    # replay_readers.gadget_hdf5_roundtrip writes the snapshot replay.gadget_hdf5 renders.
    set_tests_properties(replay_readers.gadget_hdf5_roundtrip PROPERTIES FIXTURES_SETUP gadget_hdf5)
  endif()
endif()

# ---------------------------------------------------------------- replay tool on real data
if(TARGET insitu_replay)
  add_executable(replay_check api/replay_check.c)
  target_link_libraries(replay_check PRIVATE insitu_test_support)
  target_compile_options(replay_check PRIVATE -Wall -Wextra)

  # insitu_replay_test(NAME PARAMS INPUTS FRAMES [STEPS s] [ARGS a] [LAYERS] [REPLACE r]
  #                    [REFERENCE rmse]): lists separated by '|'.
  function(insitu_replay_test name params inputs frames)
    cmake_parse_arguments(R "LAYERS" "STEPS;ARGS;REPLACE;REFERENCE;EXPECT_FAILED;NEEDS" "" ${ARGN})
    set(defs -DREPLAY=$<TARGET_FILE:insitu_replay> -DCHECK=$<TARGET_FILE:replay_check>
             -DDATA_DIR=${INSITU_SHARED_DATA}
             -DWORK=${CMAKE_CURRENT_BINARY_DIR}/replay_${name}
             -DPARAMS=${PROJECT_SOURCE_DIR}/examples/replay/params/${params}
             "-DINPUTS=${inputs}" "-DFRAMES=${frames}")
    if(DEFINED R_STEPS)
      list(APPEND defs "-DSTEPS=${R_STEPS}")
    endif()
    if(DEFINED R_ARGS)
      list(APPEND defs "-DARGS=${R_ARGS}")
    endif()
    if(DEFINED R_REPLACE)
      list(APPEND defs "-DREPLACE=${R_REPLACE}")
    endif()
    if(DEFINED R_REFERENCE)
      list(APPEND defs "-DREFERENCE=${R_REFERENCE}")
    endif()
    if(DEFINED R_EXPECT_FAILED)
      list(APPEND defs "-DEXPECT_FAILED=${R_EXPECT_FAILED}")
    endif()
    if(DEFINED R_NEEDS)
      list(APPEND defs "-DNEEDS=${R_NEEDS}")
    endif()
    if(R_LAYERS)
      list(APPEND defs -DLAYERS=1)
    endif()
    add_test(NAME replay.${name} COMMAND ${CMAKE_COMMAND} ${defs}
             -P ${PROJECT_SOURCE_DIR}/tests/api/replay_run.cmake)
    # replay_run.cmake prints this (and nothing else runs) when an input under DATA_DIR is
    # absent: a CTest script cannot exit 77
    set_tests_properties(replay.${name} PROPERTIES TIMEOUT 300
      SKIP_REGULAR_EXPRESSION "insitu-test-skip: needs data")
  endfunction()

  set(enzo ${INSITU_SHARED_DATA}/enzo_moving7/moving7_0010)
  set(gadget ${INSITU_SHARED_DATA}/gadget2_gassphere/gassphere_littleendian.dat)
  if(HDF5_FOUND)
    # root-grid Density + 9,233 dark-matter particles, radii from the 32nd neighbour
    insitu_replay_test(enzo_moving7 enzo.ini ${enzo} enzo_main_0000.exr STEPS 0 LAYERS)
    # a sequence: three names of the same output give frames for steps 0, 1, 2
    insitu_replay_test(enzo_sequence enzo.ini "${enzo}.cpu0000|${enzo}.hierarchy|${enzo}"
      "enzo_main_0000.exr|enzo_main_0001.exr|enzo_main_0002.exr" STEPS "0|1|2" LAYERS
      ARGS "--knn|16")
    # the file's cycle number as the step
    insitu_replay_test(enzo_cycle_step enzo.ini ${enzo} enzo_main_0010.exr STEPS 10 LAYERS
      ARGS "--step|cycle")
    # against the double-precision reference renderer (quality = reference, same public API):
    # point_mode exact, 64 x 48 pixels; RMSE over RGBA <= 1.3e-4, twice the 6.2e-5 it measures
    # on llvmpipe (README "What the accuracy tests hold").
    insitu_replay_test(enzo_vs_reference enzo.ini ${enzo} enzo_main_0000.exr STEPS 0 LAYERS
      REPLACE "width = 128=>width = 64|height = 96=>height = 48|quality = balanced=>quality = high"
      REFERENCE 1.3e-4)
    if(TEST replay_readers.gadget_hdf5_roundtrip)
      insitu_replay_test(gadget_hdf5 gadget.ini ${CMAKE_CURRENT_BINARY_DIR}/tmp/gadget_hdf5_snapshot.hdf5
        gadget_main_0000.exr STEPS 0 ARGS "--radius|file" NEEDS ${gadget})
      set_tests_properties(replay.gadget_hdf5 PROPERTIES FIXTURES_REQUIRED gadget_hdf5)
      if(INSITU_SANITIZE)
        # LeakSanitizer's own exit-time tracer crashes in this program within the full suite
        # ("Tracer caught signal 11", also run serially; passes when run on its own), so here
        # it runs with ASan and UBSan but without the leak scan. The same reader's leaks are
        # checked by replay_readers.gadget_hdf5_roundtrip, which reads this file back.
        set_property(TEST replay.gadget_hdf5 APPEND PROPERTY ENVIRONMENT "ASAN_OPTIONS=detect_leaks=0")
      endif()
    endif()
  endif()
  insitu_replay_test(gadget2_gassphere gadget.ini ${gadget} gadget_main_0000.exr STEPS 0)
  insitu_replay_test(gadget2_constant_radius gadget.ini ${gadget} gadget_main_0000.exr STEPS 0
    ARGS "--radius|constant")
  # a particle-only input with a deposited density grid: both layers
  insitu_replay_test(gadget2_deposit gadget_deposit.ini ${gadget} gadget_deposit_main_0000.exr
    STEPS 0 LAYERS ARGS "--deposit|32")
  # bad inputs in a sequence (missing, not a snapshot, truncated): named, the others rendered
  insitu_replay_test(bad_inputs_skipped gadget.ini
    "${gadget}|${CMAKE_CURRENT_BINARY_DIR}/no_such_snapshot.dat|${PROJECT_SOURCE_DIR}/README.md|${INSITU_SHARED_DATA}/vtk/halo_low_res.npy|${gadget}"
    "gadget_main_0000.exr|gadget_main_0004.exr" STEPS "0|4" EXPECT_FAILED 3)
  insitu_replay_test(halo_npy halo.ini ${INSITU_SHARED_DATA}/vtk/halo_low_res.npy
    halo_main_0000.exr STEPS 0)
  if(TARGET insitu_vtk)
    insitu_replay_test(vtk_hydrogen hydrogen.ini ${INSITU_SHARED_DATA}/vtk/hydrogen.vti
      hydrogen_main_0000.exr STEPS 0)
    insitu_replay_test(vtk_ironprot ironprot.ini ${INSITU_SHARED_DATA}/vtk/ironProt.vtk
      ironprot_main_0000.exr STEPS 0)
  endif()
endif()

# ---------------------------------------------------------------- VTK adapter
if(TARGET insitu_vtk)
  # The adapter's source is compiled into the test so it runs against the static library
  # the test's internal checks (EXR read-back) come from, never two copies of insitu.
  insitu_test_program(vtk_adapter api/test_vtk_adapter.cxx image_point_float image_cell_uint8 bad_inputs)
  target_sources(test_vtk_adapter PRIVATE ${PROJECT_SOURCE_DIR}/adapters/vtk/insitu_vtk.cxx)
  target_include_directories(test_vtk_adapter PRIVATE ${PROJECT_SOURCE_DIR}/adapters/vtk)
  target_link_libraries(test_vtk_adapter PRIVATE VTK::CommonCore VTK::CommonDataModel)
endif()

# ---------------------------------------------------------------- Fortran
if(TARGET insitu_fortran)
  add_executable(test_fortran_api api/test_fortran_api.f90 api/fortran_layout.c)
  target_link_libraries(test_fortran_api PRIVATE insitu_fortran)
  if(CMAKE_Fortran_COMPILER_ID STREQUAL "GNU")
    target_compile_options(test_fortran_api PRIVATE $<$<COMPILE_LANGUAGE:Fortran>:-Wall -Wextra -std=f2008>)
  endif()
  foreach(c layout errors render sections)
    add_test(NAME fortran.${c} COMMAND test_fortran_api ${c} WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/tmp)
    set_tests_properties(fortran.${c} PROPERTIES TIMEOUT 300)
  endforeach()
  # a pointer to a freed compiler temporary reads perturbed bytes (0xa5) at the step
  set_property(TEST fortran.sections APPEND PROPERTY ENVIRONMENT "MALLOC_PERTURB_=165")
endif()
if(TARGET insitu_example_fortran)
  add_test(NAME example.fortran COMMAND ${CMAKE_COMMAND}
    -DEXE=$<TARGET_FILE:insitu_example_fortran> -DWORK=${CMAKE_CURRENT_BINARY_DIR}/example_fortran
    -DPARAMS=${PROJECT_SOURCE_DIR}/examples/fortran/swirl_test.ini
    -P ${CMAKE_CURRENT_SOURCE_DIR}/api/run_example.cmake)
  set_tests_properties(example.fortran PROPERTIES TIMEOUT 600 FIXTURES_SETUP fortran_frames)
  # The last frame: finite, non-empty, with both the grid's and the particles' layers.
  if(TARGET replay_check)
    add_test(NAME example.fortran_frames_sensible COMMAND replay_check frame
      ${CMAKE_CURRENT_BINARY_DIR}/example_fortran/frames/swirl_main_000006.exr --step 6 --layers)
    set_tests_properties(example.fortran_frames_sensible PROPERTIES TIMEOUT 60 FIXTURES_REQUIRED fortran_frames)
  endif()
endif()

# ---------------------------------------------------------------- LAMMPS
# The pour runs in-process through LAMMPS's C library; 6 hand-overs of 500 steps each. A
# LAMMPS without the GRANULAR package makes the example print "SKIP: ..." and exit 77, which
# run_example.cmake reports as a failure unless the skip expression below catches it first.
if(TARGET insitu_example_lammps)
  add_test(NAME example.lammps COMMAND ${CMAKE_COMMAND}
    -DEXE=$<TARGET_FILE:insitu_example_lammps> -DWORK=${CMAKE_CURRENT_BINARY_DIR}/example_lammps
    -DPARAMS=${PROJECT_SOURCE_DIR}/examples/lammps/pour_test.ini
    -DFOREIGN_LEAKS_OK=$<BOOL:${INSITU_SANITIZE}>
    -P ${CMAKE_CURRENT_SOURCE_DIR}/api/run_example.cmake)
  set_tests_properties(example.lammps PROPERTIES TIMEOUT 600 FIXTURES_SETUP lammps_frames
    SKIP_REGULAR_EXPRESSION "SKIP: this LAMMPS library was built without")
  if(INSITU_SANITIZE)
    # Open MPI (under LAMMPS) keeps its start-up allocations to the end: see the file
    set_property(TEST example.lammps APPEND PROPERTY ENVIRONMENT
      "LSAN_OPTIONS=suppressions=${PROJECT_SOURCE_DIR}/tests/sanitize/lsan_mpi.supp")
  endif()
  # The last frame shows grains: finite, non-empty, step 6.
  if(TARGET replay_check)
    add_test(NAME example.lammps_frames_sensible COMMAND replay_check frame
      ${CMAKE_CURRENT_BINARY_DIR}/example_lammps/frames/pour_side_0006.exr --step 6)
    set_tests_properties(example.lammps_frames_sensible PROPERTIES TIMEOUT 60 FIXTURES_REQUIRED lammps_frames)
  endif()
endif()

# The README's Fortran recipes against a fresh install: find_package and pkg-config.
if(TARGET insitu_fortran)
  add_test(NAME install.fortran_consumer
    COMMAND ${CMAKE_COMMAND} -DSRC=${PROJECT_SOURCE_DIR} -DBIN=${PROJECT_BINARY_DIR}
            -DWORK=${CMAKE_CURRENT_BINARY_DIR}/install_fortran -DFC=${CMAKE_Fortran_COMPILER}
            -P ${PROJECT_SOURCE_DIR}/tests/api/install/fortran/check_fortran_install.cmake)
  set_tests_properties(install.fortran_consumer PROPERTIES TIMEOUT 600)
endif()
