# Physically normalised particles and the auto exposure (issue 21, items 3 and 4):
# [particles] normalize_by, sigma = auto, [grid] opacity_scale = auto.
insitu_test_program(normalised gl/test_normalised.c
  kernel_integral params_keys slab_gl slab_reference lattices_same_image missing_attribute
  sigma_auto_units sigma_auto_fixed grid_opacity_auto gadget4_auto)
if(TARGET test_normalised AND TARGET insitu_replay_readers)
  # gadget4_auto reads the shared Gadget-4 snapshot with insitu_replay's reader
  target_link_libraries(test_normalised PRIVATE insitu_replay_readers)
  target_include_directories(test_normalised PRIVATE ${PROJECT_SOURCE_DIR}/examples/replay)
  target_compile_definitions(test_normalised PRIVATE INSITU_TEST_HAVE_READERS)
endif()
