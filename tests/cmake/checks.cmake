# Checks that bite (issue 27): what the params say about particles, rendered through the public
# API against the reference renderer fed by the test (color_by, opacity_by, radius_scale, kappa,
# sigma, color), quality = reference with layers and Z, several cameras where one fails, the
# [grid] field match, the far field over several steps.
insitu_test_program(attributes api/test_attributes.c
  particle_attributes constant_color reference_layers_z grid_field_mismatch cameras_one_fails
  farfield_steps)
