/* extinction.h -- normalised particle kernels and the auto exposure (extinction.c, whose top
 * comment has the formulas). Never installed. */
#ifndef INSITU_EXTINCTION_H
#define INSITU_EXTINCTION_H

#include "scene.h"

/* I(kappa): the integral of exp(-kappa |x|^2) over the unit ball. */
double insitu__kernel_integral(double kappa);
/* [particles] normalize_by: scales ctx->pset's sigma_p by q_p / (r_p^3 I(kappa)). Fails
 * (recorded on ctx) when the attribute was not handed over. */
insitu_result insitu__normalize_particles(insitu_context *ctx);
/* [particles] sigma = auto, while still to be picked: picks sigma from ctx->pset, rescales it
 * and logs the value. Fails only when out of memory. */
insitu_result insitu__auto_sigma(insitu_context *ctx, int64_t step);
/* [grid] opacity_scale = auto, while still to be picked: picks it from the grid view. */
void insitu__auto_grid_opacity(insitu_context *ctx, int64_t step, const insitu__grid_view *gv);

#endif /* INSITU_EXTINCTION_H */
