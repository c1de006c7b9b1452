# The incremental octree (issue 4): update against a fresh build on the CPU alone
# (octree/test_octree_update.c), then through the renderer: GL buffers, frames
# (gl/test_octree_update_gl.c); both register as octree_update.CASE.
insitu_test_program(octree_update octree/test_octree_update.c
  matches_rebuild update_bad_input reuse_bounds_growth walks_threads_same walk_view_same
  compact_keeps_tree)
insitu_test_program(octree_update_gl gl/test_octree_update_gl.c PREFIX octree_update
  gpu_matches_rebuild gpu_lists_exact coincident_by_index
  duplicate_ids render_after_updates render_shuffled_lists step_log_line auto_threshold
  estimate_reprobe update_lists_setting first_update_in_place find_threads_same
  rebuilt_points_exact grown_buffers_kept
  compacted_in_renderer compaction_log_line rebuild_reprobe rebuild_in_old_memory
  gpu_matches_rebuild_flushed gpu_lists_exact_flushed rebuilt_points_exact_flushed)
add_test(NAME bench.incremental_quick COMMAND insitu_bench --scene incremental --quick
         --csv ${CMAKE_CURRENT_BINARY_DIR}/bench_incremental_quick.csv)
set_tests_properties(bench.incremental_quick PROPERTIES TIMEOUT 600)
# rebuild_reprobe's outcome depends on the update and rebuild times the renderer measures
# (its estimates decide which steps are eligible): in the full suite at -j2 other tests'
# processes skewed them so that no step was eligible (failed in 3 of 4 full runs on the 2-core
# machine, passed every time alone). It runs alone; the timing dependence itself is a defect to
# fix with a hook that sets the estimates (issue 27's report).
if(TEST octree_update.rebuild_reprobe)
  set_tests_properties(octree_update.rebuild_reprobe PROPERTIES RUN_SERIAL TRUE)
endif()
