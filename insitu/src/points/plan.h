/* points/plan.h -- what a step's particles did, and how the choice is made: the record the
 * renderer reports (insitu__renderer_last_update) and the policy the tests pin. Never
 * installed. The plan itself and the module are points/points.h. */
#ifndef INSITU_POINTS_PLAN_H
#define INSITU_POINTS_PLAN_H

#include <stdbool.h>
#include <stddef.h>

/* What a step's particles did (insitu__renderer_last_update), for the step's log line. */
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
    bool reused;               /* rebuild: built in the old tree's memory (octree/, BUILD REUSE) */
    size_t memory_budget;      /* then: the budget it was picked within (bytes) */
    size_t far_out;            /* particles far outside the rest, kept out of the tree
                                * (points/outliers.c): drawn as splats */
} insitu__particle_update;
/* How set_particles chooses (benchmark and tests pin it; the library uses AUTO). */
typedef enum insitu__update_policy {
    INSITU__POLICY_AUTO = 0,        /* from the running cost estimates */
    INSITU__POLICY_UPDATE = 1,      /* update whenever the tree allows it (same root box) */
    INSITU__POLICY_REBUILD = 2      /* always rebuild */
} insitu__update_policy;

#endif /* INSITU_POINTS_PLAN_H */
