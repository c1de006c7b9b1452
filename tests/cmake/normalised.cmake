# Physically normalised particles and the auto exposure (issue 21, items 3 and 4):
# [particles] normalize_by, sigma = auto, [grid] opacity_scale = auto.
insitu_test_program(normalised gl/test_normalised.c
  kernel_integral params_dir params_keys slab_gl slab_reference lattices_same_image missing_attribute
  sigma_auto_units sigma_auto_fixed sigma_auto_waits grid_opacity_auto gadget4_auto)
if(TARGET test_normalised AND TARGET insitu_replay_readers)
  # gadget4_auto reads the shared Gadget-4 snapshot with insitu_replay's reader
  target_link_libraries(test_normalised PRIVATE insitu_replay_readers)
  target_include_directories(test_normalised PRIVATE ${PROJECT_SOURCE_DIR}/examples/replay)
  target_compile_definitions(test_normalised PRIVATE INSITU_TEST_HAVE_READERS)
endif()

# insitu_replay's default for data with smoothing lengths: the Gadget-4 snapshot's gas gets
# normalize_by = mass (the replay says so), and sigma = auto picks the exposure (logged); the
# frame is checked as every replay frame is (finite, not empty). normalised.gadget4_auto checks
# the same data's exposure (neither empty nor saturated).
if(COMMAND insitu_replay_test AND HDF5_FOUND)
  insitu_replay_test(gadget4_normalised gadget4.ini
    ${PROJECT_SOURCE_DIR}/../shared/data/gadget4_lcdm_gas/snapshot_002.hdf5 gadget4_main_0000.exr
    STEPS 0 REPLACE "width = 128=>width = 64|height = 128=>height = 64")
  set_tests_properties(replay.gadget4_normalised PROPERTIES PASS_REGULAR_EXPRESSION
    "normalize_by = mass added to the params.*sigma = auto picked sigma = [0-9.e+-]+ .*replay: 1 frames checked")
endif()
