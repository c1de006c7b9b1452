/* gl/renderer.h -- the GPU raycaster of grid and particles. Never installed. */
#ifndef INSITU_GL_RENDERER_H
#define INSITU_GL_RENDERER_H

#include "scene.h"
#include "params.h"
#include "camera.h"
#include "octree/octree.h"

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
/* Renders one view with the given settings into frame (buffers allocated by the caller). */
insitu_result insitu__renderer_draw(insitu__renderer *r, const insitu__view *v,
                                    const insitu__render_settings *rs, unsigned layers,
                                    insitu__frame *frame, insitu__msg *m);


/* What the last insitu__renderer_set_particles did, for the step's log line. */
typedef enum insitu__update_kind {
    INSITU__UPDATE_NONE = 0,        /* nothing changed: nothing uploaded */
    INSITU__UPDATE_INCREMENTAL = 1, /* insitu__octree_update, dirty ranges uploaded */
    INSITU__UPDATE_REBUILD = 2      /* insitu__octree_build, everything uploaded */
} insitu__update_kind;
typedef struct insitu__particle_update {
    insitu__update_kind kind;
    const char *why;           /* static text: what made the choice */
    size_t particles, changed, moved;
    double ms;                 /* slot matching + octree update or build + upload */
    size_t bytes;              /* bytes sent to the GPU buffers */
    double est_update_ms, est_rebuild_ms;   /* the estimates the choice compared */
    int leaf_threshold;        /* the tree's */
    bool threshold_picked;     /* leaf_threshold = auto picked it at this step */
    bool holes;                /* incremental: the lists were edited with holes (update_lists) */
    bool compacted;            /* incremental: the entries were closed up and uploaded whole */
    bool reused;               /* rebuild: built in the old tree's memory (octree.c, BUILD REUSE) */
    size_t memory_budget;      /* then: the budget it was picked within (bytes) */
} insitu__particle_update;
void insitu__renderer_last_update(const insitu__renderer *r, insitu__particle_update *out);
/* How set_particles chooses (benchmark and tests pin it; the library uses AUTO). */
typedef enum insitu__update_policy {
    INSITU__POLICY_AUTO = 0,        /* from the running cost estimates */
    INSITU__POLICY_UPDATE = 1,      /* update whenever the tree allows it (same root box) */
    INSITU__POLICY_REBUILD = 2      /* always rebuild */
} insitu__update_policy;

#endif /* INSITU_GL_RENDERER_H */
