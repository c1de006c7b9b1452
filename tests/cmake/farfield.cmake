# Far-field splats: the paper's hybrid two-pass mode (insitu/src/gl/splat.c, shaders/splat_*.glsl).
insitu_test_program(farfield gl/test_farfield.c
  beyond_all_equals_raycast single_splat_vs_reference near_far_split ordering_grid_slab
  grazing_box_face splats_sorted)

# The benchmark scene in its reduced form (speed is measured by the program, never asserted):
# it must run, write its CSV and PNG, and the distance past every particle must give the
# plain raycast's image bit for bit (--check).
add_test(NAME bench.farfield_quick COMMAND insitu_bench --scene farfield --quick --frames 2 --check
         --csv ${CMAKE_CURRENT_BINARY_DIR}/bench_farfield_quick.csv)
set_tests_properties(bench.farfield_quick PROPERTIES TIMEOUT 600)
