# SPH-like overlapping kernels (issue 21 items 1 and 2): insitu_bench --scene sph. It takes
# its kNN radii and the Gadget-4 reader from the replay's readers (insitu_replay_readers, built
# with the examples); the gadget4 rows need those readers built with HDF5 and skip, saying so,
# without it.
if(TARGET insitu_replay_readers)
  target_link_libraries(insitu_bench PRIVATE insitu_replay_readers)
  target_include_directories(insitu_bench PRIVATE ${PROJECT_SOURCE_DIR}/examples/replay)
  target_compile_definitions(insitu_bench PRIVATE INSITU_BENCH_READERS=1
    INSITU_BENCH_SPH_DATA="${INSITU_DATA_DIR}")
  # The reduced form: 4096 generated particles (k = 32 and 64) and the snapshot at 160x100,
  # balanced and high, each against the reference, the paper yardstick at its quick size and
  # the --study pass (point modes, leaf thresholds, ray census). Speed is measured, never
  # asserted here; a failed draw fails it.
  add_test(NAME bench.sph_quick COMMAND insitu_bench --scene sph --quick --frames 2 --study
           --csv ${CMAKE_CURRENT_BINARY_DIR}/bench_sph_quick.csv)
  set_tests_properties(bench.sph_quick PROPERTIES TIMEOUT 600)
else()
  insitu_left_out("bench.sph_quick" "the replay's readers are not built (-DINSITU_BUILD_EXAMPLES=OFF)")
endif()
