/* reference.h -- the double-precision CPU reference renderer (reference.c; its particles:
 * reference_particles.c). Never installed. */
#ifndef INSITU_REFERENCE_H
#define INSITU_REFERENCE_H

#include "scene.h"
#include "transfer.h"
#include "camera.h"

/* The reference renderer's version: bump it with any change to reference.c or
 * reference_particles.c that can change an image, so that saved reference images (the
 * benchmark's `--ref` cache is keyed by it) are made again rather than reused. */
#define INSITU__REFERENCE_VERSION 1

/* The independent double-precision CPU renderer. It integrates
 *   dT/ds = -(xi_g + sum_p xi_p) T,   dC/ds = (xi_g c_g + sum_p xi_p c_p) T
 * along each ray to `tolerance`, with no code shared with the GPU path's integration. */
typedef struct insitu__ref_scene {
    const insitu__grid_view *grid;         /* NULL: no grid layer */
    const insitu__transfer *grid_tf;       /* with its range set */
    const insitu__particle_set *particles; /* NULL or count 0: no particles */
    double tolerance;                      /* absolute, on each RGBA component; e.g. 1e-6 */
} insitu__ref_scene;

/* Integrates one ray (origin o, unit direction d, from s = 0 to infinity).
 * rgba: premultiplied colour and opacity. grid_rgba (may be NULL): the grid's share of it
 * (the points' share is rgba - grid_rgba). depth (may be NULL): distance along the ray where
 * the opacity first exceeds 0.5, or INFINITY. */
void insitu__reference_ray(const insitu__ref_scene *scene, const double o[3], const double d[3],
                           double rgba[4], double grid_rgba[4], double *depth);
/* Renders a whole view into rgba (4 floats per pixel, row 0 at the top); grid_rgba and depth
 * may be NULL. Uses up to `threads` threads (<= 0: all cores). */
insitu_result insitu__reference_render(const insitu__ref_scene *scene, const insitu__view *view,
                                       int threads, float *rgba, float *grid_rgba, float *depth,
                                       insitu__msg *m);

#endif /* INSITU_REFERENCE_H */
