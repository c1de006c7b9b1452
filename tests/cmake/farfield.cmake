# Far-field splats: the paper's hybrid two-pass mode (splat_gl.c, splat_*.glsl).
insitu_test_program(farfield test_farfield.c
  beyond_all_equals_raycast single_splat_vs_reference near_far_split ordering_grid_slab)
