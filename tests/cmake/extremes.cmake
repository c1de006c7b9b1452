# Stability at the extremes (issue 5): each case checks every output channel for NaN/Inf and
# states and bounds its error against the reference renderer.
insitu_test_program(extremes gl/test_extremes.c
  far_offset radii_range coincident kappa_range sigma_huge zero_extinction grid_nonfinite
  log_extreme_range log_nonpositive thin_grids camera_inside grazing image_1x1 image_4096)
