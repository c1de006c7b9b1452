/* gl/renderer.h -- the GPU raycaster of grid and particles. Never installed. */
#ifndef INSITU_GL_RENDERER_H
#define INSITU_GL_RENDERER_H

#include "scene.h"
#include "params.h"
#include "camera.h"
#include "octree/octree.h"
#include "points/plan.h"

typedef struct insitu__renderer insitu__renderer;

typedef struct insitu__frame {
    int width, height;
    float *rgba;               /* 4 * w * h, row 0 at the top, premultiplied */
    float *grid_rgba;          /* NULL unless requested: the grid's share */
    float *points_rgba;        /* NULL unless requested */
    float *depth;              /* NULL unless requested */
} insitu__frame;

insitu_result insitu__renderer_create(insitu__renderer **out, insitu__msg *m);
void insitu__renderer_destroy(insitu__renderer **r);
/* Uploads the grid's scaled values (only when `changed`). */
insitu_result insitu__renderer_set_grid(insitu__renderer *r, const insitu__grid_view *g,
                                        const insitu__transfer *tf, uint64_t *invalid,
                                        insitu__msg *m);
insitu_result insitu__renderer_clear_grid(insitu__renderer *r);
insitu_result insitu__renderer_set_particles(insitu__renderer *r, const insitu__particle_set *ps,
                                             const insitu__render_settings *rs, insitu__msg *m);
/* Host memory the readback of a width x height frame takes while it runs: two bands of rows
 * of RGBA floats, at most 64 MiB in all (frames up to 2 million pixels are one band). */
size_t insitu__renderer_readback_bytes(int width, int height);
/* Renders one view with the given settings into frame (buffers allocated by the caller). */
insitu_result insitu__renderer_draw(insitu__renderer *r, const insitu__view *v,
                                    const insitu__render_settings *rs, unsigned layers,
                                    insitu__frame *frame, insitu__msg *m);


/* What the last insitu__renderer_set_particles did (insitu__particle_update, declared in
 * points/plan.h with the update policy), for the step's log line. */
void insitu__renderer_last_update(const insitu__renderer *r, insitu__particle_update *out);

#endif /* INSITU_GL_RENDERER_H */
