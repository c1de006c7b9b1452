/* points/points.h -- the particles' CPU side of the renderer: slots (which particle sits where
 * in the GPU buffers), coincidence merging, the change scan, the octree behind the buffers,
 * the update-or-rebuild cost model, and the point words. Never installed; never calls GL.
 *
 * The renderer (gl/particle_upload.c) asks this module for a plan each step -- nothing to
 * send, the changed ranges of an updated tree and the changed slots' point words, or a
 * rebuilt tree and every word -- uploads it, and reports back how long that took
 * (insitu__points_updated / insitu__points_rebuilt), which is what the cost model learns from.
 *
 *   plan.h         the step's record (insitu__particle_update) and the update policy
 *   slots.c        SLOTS: id/slot matching, the swap, the change scan (find_changes)
 *   coincidence.c  COINCIDENCE, STEP TO STEP: merging coincident particles, the kept table
 *   policy.c       REBUILD RE-PROBE: running estimates, the choice -> a plan
 *   tree.c         the tree's update (COMPACTION) and rebuild (auto threshold, BUILD REUSE)
 *   point_words.c  REBUILT POINTS: the point words of many particles, on the tree's threads
 *   outliers.c     RUNAWAY PARTICLES: the particles far outside the rest, kept out of the tree */
#ifndef INSITU_POINTS_POINTS_H
#define INSITU_POINTS_POINTS_H

#include "scene.h"
#include "params.h"
#include "gl/gpu_layout.h"
#include "points/plan.h"
#include "octree/octree.h"

#include <string.h>

#define INSITU__PT_CENTRE 1u   /* a changed slot's centre or radius: INSITU_BUF_POINTS' words */
#define INSITU__PT_COLOUR 2u   /* ... its colour or sigma: INSITU_BUF_COLORS' words */
#define INSITU__POINT_BYTES 24 /* point words a particle: 4 * (INSITU_POINT_WORDS + INSITU_COLOR_WORDS) */

typedef struct insitu__points {
    /* Slots (slots.c): the uploaded particles in slot order, what the tree indexes. */
    insitu__particle_set slots, scratch_set;  /* owned arrays; scratch_set: the next step's */
    size_t slots_cap, scratch_cap;
    uint32_t *slot_src, *scratch_src;         /* slot -> index in the set handed over */
    int64_t *slot_id, *scratch_id;            /* slot -> id, when matched by id */
    bool slots_valid, slots_by_id;
    /* Coincident particles merged (coincidence.c): the kernels the buffers hold, kept while
     * they do (slots_valid is false then), for the far field's classification. */
    insitu__particle_set merged;
    /* Particles far outside the rest (outliers.c): while some are, the point buffers hold
     * far_set, the bulk in slots [0, far_bulk) (what the tree indexes), then the far ones
     * (drawn as splats, gl/splat.c); far_n: how many were far out (0: none, far_set empty). */
    insitu__particle_set far_set;
    size_t far_bulk, far_n;
    /* The change scan (find_changes): slots whose point data changed this step, ascending,
     * with what changed (INSITU__PT_CENTRE, INSITU__PT_COLOUR: the words to upload), and the
     * slots whose centre or radius changed (or born, died), for the tree. */
    uint32_t *pt_changed;
    size_t pt_changed_n, pt_changed_cap;
    uint8_t *pt_what;
    size_t pt_what_cap;
    uint32_t *moved_slots;
    size_t moved_n, moved_cap;
    /* merge_coincident's table of the slots (coincidence.c, COINCIDENCE, STEP TO STEP) */
    uint64_t *coin_table;
    size_t coin_cap;
    bool coin_valid;
    /* The tree behind the buffers (tree.c), and its root cube: the point words' frame. */
    insitu__octree *tree;
    int tree_threshold, tree_depth;
    int tree_asked;            /* the settings' leaf_threshold (0: auto) the tree was made for */
    size_t auto_count;         /* auto: the particle count it picked tree_threshold at */
    double root_min[3], root_size;
    bool fresh_builds;         /* bench: rebuilds in memory of their own (no BUILD REUSE) */
    /* The cost model (policy.c). */
    insitu__update_policy policy;
    double ms_per_moved, ms_per_particle;     /* running estimates: update, rebuild */
    int rebuilds_by_estimate;  /* steps in a row rebuilt because the estimate said so */
    int reprobe_after;         /* ... after which the update is measured again (0: 16) */
    int updates_by_estimate;   /* steps in a row updated by the estimate, a rebuild close */
    int rebuild_reprobe_after; /* ... after which the rebuild is measured again (0: 4) */
    bool probe_rebuild;        /* the index path found the rebuild due to be re-measured */
    insitu__particle_update last;  /* what this step did, for the log line */
} insitu__points;

/* What to send to the GPU this step: the renderer asks for it (insitu__points_plan_by_index,
 * insitu__points_choose, then insitu__points_update_tree or insitu__points_build_tree) and
 * uploads it. */
typedef struct insitu__points_plan {
    insitu__update_kind kind;  /* NONE: nothing (yet) to send; INCREMENTAL; REBUILD */
    const char *why;           /* static text: what made the choice */
    bool probe_rebuild;        /* REBUILD: a re-measuring rebuild (REBUILD RE-PROBE) */
    double est_rebuild;        /* the rebuild's estimate for this step's count (0: none yet) */
    /* INCREMENTAL, once the tree is updated (insitu__points_update_tree): */
    bool whole;                /* the entries were closed up: every node and entry word */
    const insitu__word_range *node_ranges, *entry_ranges; /* else these (ascending, disjoint) */
    size_t node_range_count, entry_range_count;
    const uint32_t *slots;     /* the slots whose point words changed, ascending ... */
    const uint8_t *what;       /* ... and which words (INSITU__PT_CENTRE, INSITU__PT_COLOUR) */
    size_t slot_count;
    /* REBUILD, once built (insitu__points_build_tree): the new tree, the renderer's until it
     * hands it back (insitu__points_rebuilt). */
    insitu__octree *tree;
} insitu__points_plan;

/* ---- slots.c */
void insitu__points_free(insitu__points *p);         /* all but the settings; p stays usable */
void insitu__particle_set_free(insitu__particle_set *ps);   /* its arrays; zeroed */
/* Room for n slots in p->slots (births first: once the GPU holds a step the slots follow). */
bool insitu__points_grow_slots(insitu__points *p, size_t n);
/* Fills p->scratch_set (and scratch_src, scratch_id) with `in` in slot order, matched against
 * the current slots. *matched: false when there was nothing to match against. */
insitu_result insitu__points_assign_slots(insitu__points *p, const insitu__particle_set *in, bool *matched,
                                          insitu__msg *m);
/* The scratch set becomes the slots (matched by id or not). */
void insitu__points_swap_slots(insitu__points *p, bool by_id);
/* The slots whose particle changed since p->slots (ascending): pt_changed / pt_what for the
 * point data, moved_slots for the tree (*changed: how many). False when out of memory. */
bool insitu__points_find_changes(insitu__points *p, const insitu__particle_set *next, size_t *changed);
/* After an update matched by index (slot = index): the changed slots copied from `in` into
 * p->slots (nold: the slot count before). */
void insitu__points_copy_changed(insitu__points *p, const insitu__particle_set *in, size_t nold);
void insitu__points_set_find_min(size_t slots);

/* ---- coincidence.c */
/* Particles at exactly the same place with exactly the same radius merged into one kernel
 * (*merged false, out empty: none were). keep, keep_cap: the table kept for coin_update. */
insitu_result insitu__points_merge_coincident(const insitu__particle_set *ps, insitu__particle_set *out,
                                              bool *merged, uint64_t **keep, size_t *keep_cap,
                                              insitu__msg *m);
/* The kept table brought from prev to next (changed: the moved slots). False when it cannot
 * answer; *coincident: the new step has coincident particles. */
bool insitu__points_coin_update(insitu__points *pts, const insitu__particle_set *prev,
                                const insitu__particle_set *next, const uint32_t *changed,
                                size_t nchanged, bool *coincident);

/* ---- policy.c */
/* The start of a step: p->last reset for `in` (NULL: none). */
void insitu__points_begin(insitu__points *p, const insitu__particle_set *in);
/* Whether `in` may take the index path (matched by index against slots whose coincidence
 * table is current, the tree made for these settings); `uploaded`: the GPU holds the slots. */
bool insitu__points_index_path(const insitu__points *p, const insitu__particle_set *in,
                               const insitu__render_settings *rs, bool uploaded);
/* The index path's plan: INCREMENTAL (then update the tree) or NONE (go the usual way;
 * *skip_merge: the coincidence table is current for `in` and found none). */
void insitu__points_plan_by_index(insitu__points *p, const insitu__particle_set *in, bool *skip_merge,
                                  insitu__points_plan *plan);
/* The usual way's plan for the scratch set (insitu__points_assign_slots' result; matched:
 * its answer; uploaded: the GPU holds the current slots' tree): INCREMENTAL or REBUILD. */
void insitu__points_choose(insitu__points *p, const insitu__render_settings *rs, bool matched, bool uploaded,
                         insitu__points_plan *plan);
/* An update done and uploaded in ms (probe: a re-measuring step, see policy.c). */
void insitu__points_updated(insitu__points *p, double ms, bool probe);
/* A rebuild's time, when it succeeded, into the estimate. */
void insitu__points_rebuilt(insitu__points *p, const insitu__points_plan *plan, size_t n, double ms);
/* The index path's update done and uploaded in ms: estimates, and the changed slots copied. */
void insitu__points_index_done(insitu__points *p, const insitu__particle_set *in, double ms);
/* The usual way's update (of the scratch set) done and uploaded in ms: estimates, slots swapped. */
void insitu__points_update_done(insitu__points *p, const insitu__points_plan *plan, double ms, bool by_id);
/* The usual way's rebuild (of the scratch set) done (ok) or failed, in ms; why: what made it. */
void insitu__points_rebuild_done(insitu__points *p, const insitu__points_plan *plan, const char *why, bool ok,
                                 double ms, bool matched, bool by_id);

/* ---- tree.c */
/* Updates the tree in place to `next` (holes: edit lists with holes). The plan becomes
 * INCREMENTAL with the ranges when it did; else NONE with the reason in p->last.why (the tree
 * gone when the update failed: *failed). entry_capacity: bytes the GPU's entry buffer holds
 * (0: none): entries that outgrew it are closed up (plan->whole). */
void insitu__points_update_tree(insitu__points *p, const insitu__particle_set *next, bool holes,
                                size_t entry_capacity, insitu__points_plan *plan, bool *failed,
                                insitu__msg *m);
/* Builds the tree of ps into plan->tree (and the root cube into p), within the settings. */
insitu_result insitu__points_build_tree(insitu__points *p, const insitu__particle_set *ps,
                                        const insitu__render_settings *rs, insitu__points_plan *plan,
                                        insitu__msg *m);
/* The built tree's root cube becomes the point words' frame. */
void insitu__points_set_root(insitu__points *p, const insitu__points_plan *plan);
/* A built tree not taken (the upload could not start): freed. */
void insitu__points_discard(insitu__points_plan *plan);
/* The built tree replaces the old one (uploaded or not). */
void insitu__points_take_tree(insitu__points *p, insitu__points_plan *plan, const insitu__render_settings *rs);

/* ---- outliers.c */
/* The particles of ps far outside the rest (RUNAWAY PARTICLES): none (*far_out 0, out empty,
 * *bulk = ps->count), or out = the others in their order (*bulk of them) then the far ones
 * (those too far for float moved in and scaled, the invisible left out: out->count may be
 * below ps->count); *far_out: how many were far out. */
insitu_result insitu__points_split_far(const insitu__particle_set *ps, insitu__particle_set *out,
                                       size_t *bulk, size_t *far_out, insitu__msg *m);

/* ---- point_words.c */
/* Linear RGB in [0, 1] (clamped; NaN as 0) as 10-bit unorms, rounded to nearest. */
static inline uint32_t insitu__pack_rgb10(const double rgb[3])
{
    uint32_t c = 0;
    for (int a = 0; a < 3; ++a) {
        double v = rgb[a] > 0.0 ? (rgb[a] < 1.0 ? rgb[a] : 1.0) : 0.0;
        c |= (uint32_t)(v * (double)INSITU_RGB_MASK + 0.5) << (INSITU_RGB_BITS * a);
    }
    return c;
}

/* Point words of slot s (gpu_layout.h): centre and radius relative to the root cube;
 * colour as three 10-bit unorms plus sigma's float bits (the shader's Colors block says why). */
static inline void insitu__point_words(const insitu__points *p, const insitu__particle_set *ps, size_t s,
                                       float pt[INSITU_POINT_WORDS], uint32_t col[INSITU_COLOR_WORDS])
{
    double inv = 1.0 / p->root_size;
    for (int a = 0; a < 3; ++a)
        pt[a] = (float)((ps->pos[3 * s + a] - p->root_min[a]) * inv);
    pt[3] = (float)(ps->radius[s] * inv);
    col[0] = insitu__pack_rgb10(&ps->rgb[3 * s]);
    float sg = (float)(ps->sigma[s] * p->root_size);
    memcpy(&col[1], &sg, sizeof sg);
}
/* The point words of every particle of ps into pts (4 floats each) and cols (2 words each),
 * in pieces on `threads` threads. */
void insitu__points_fill_words(const insitu__points *p, const insitu__particle_set *ps, float *pts,
                               uint32_t *cols, int threads);

#endif /* INSITU_POINTS_POINTS_H */
