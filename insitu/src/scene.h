/* scene.h -- a step's grid and particles as the renderers see them. Never installed. */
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

/* Particles resolved to what the model needs, in double, world coordinates. Built by the
 * context from insitu_particles + [particles] (radius_scale, sigma * opacity attribute,
 * colour from the colour attribute through the particle colormap, sRGB-decoded). */
typedef struct insitu__particle_set {
    size_t count;
    double *pos;               /* 3 * count */
    double *radius;            /* count, > 0 */
    double *sigma;             /* count, peak extinction per unit length */
    double *rgb;               /* 3 * count, linear RGB */
    int64_t *ids;              /* count or NULL */
    double kappa;
} insitu__particle_set;

#endif /* INSITU_SCENE_H */
