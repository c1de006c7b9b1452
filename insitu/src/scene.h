/* scene.h -- a step's grid and particles as the renderers see them, made by scene.c from
 * what insitu_set_grid / insitu_set_particles were handed. Never installed. */
#ifndef INSITU_SCENE_H
#define INSITU_SCENE_H

#include "util.h"

/* A grid as the renderers see it. */
typedef struct insitu__grid_view {
    int64_t dims[3];
    double origin[3];
    double spacing[3];
    insitu_dtype dtype;
    const void *values;
} insitu__grid_view;

/* Particles resolved to what the model needs, in double, world coordinates. Built by
 * scene.c from insitu_particles + [particles] (radius_scale, sigma * opacity attribute,
 * colour from the colour attribute through the particle colormap, sRGB-decoded). */
typedef struct insitu__particle_set {
    size_t count;
    double *pos;               /* 3 * count */
    double *radius;            /* count, > 0 */
    double *sigma;             /* count, peak extinction per unit length */
    double *rgb;               /* 3 * count, linear RGB */
    int64_t *ids;              /* count or NULL */
    double kappa;
    bool ids_unsigned;         /* ids were uint64_t: messages print them so */
} insitu__particle_set;

/* scene.c, for context.c: a due step's scene, from the context's borrowed arrays. */
/* The grid view of ctx's grid; [grid] range = auto sets ctx's grid transfer range from the
 * data. Fills st's grid_invalid and grid_range. */
void insitu__scene_grid(insitu_context *ctx, int64_t step, insitu__grid_view *gv, insitu_step_stats *st);
/* Resolves ctx's particles into ctx->pset ([particles] normalize_by and sigma = auto:
 * extinction.c). On failure the error is recorded on ctx (insitu__set_error). */
insitu_result insitu__scene_particles(insitu_context *ctx, int64_t step);

#endif /* INSITU_SCENE_H */
