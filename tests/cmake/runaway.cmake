# Particles far outside the rest (insitu/src/points/outliers.c): kept out of the octree, drawn
# as far-field splats; through the public API, at 1e3 .. 1e300 box lengths and float64's ends,
# in every point mode.
insitu_test_program(runaway gl/test_runaway.c
  far_out_exact far_out_project far_out_sample in_view_exact in_view_project in_view_sample
  steps_exact steps_project steps_sample)
