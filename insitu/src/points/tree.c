/* points/tree.c -- the octree behind the particle buffers: its update in place (the changed
 * ranges for the plan; COMPACTION) and its rebuild (leaf_threshold = auto's pick, BUILD
 * REUSE), both through octree/octree.h. */
#include "points/points.h"
#include "util.h"

/* leaf_threshold = auto's budget for the octree and the point data (INSITU__POINT_BYTES a
 * particle): particle_memory bytes a particle, and at least AUTO_MIN_BYTES in all: below a few
 * MiB the tree is small next to what every frame holds anyway (four RGBA32F ray-state images,
 * 13 MB at 1280x720), so a few or large particles get the faster small leaves. */
#define AUTO_MIN_BYTES ((size_t)4 << 20)
static size_t auto_budget(const insitu__render_settings *rs, size_t n)
{
    double b = rs->particle_memory * (double)n;
    if (!(b > (double)AUTO_MIN_BYTES))
        return AUTO_MIN_BYTES;
    return b < 1e18 ? (size_t)b : (size_t)1e18;
}

void insitu__points_update_tree(insitu__points *p, const insitu__particle_set *next, bool holes,
                                size_t entry_capacity, insitu__points_plan *plan, bool *failed,
                                insitu__msg *m)
{
    *failed = false;
    plan->kind = INSITU__UPDATE_NONE;
    insitu__octree_set_holes(p->tree, holes);
    insitu__octree_delta d;
    insitu_result res = insitu__octree_update_listed(p->tree, &p->slots, next, p->moved_slots,
                                                     p->moved_n, &d, m);
    if (res != INSITU_OK) {
        insitu__octree_free(&p->tree);   /* unusable after a failed update */
        *failed = true;
        p->last.why = "the update failed; rebuilt";
        return;
    }
    if (!d.updated) {
        p->last.why = d.reason;
        return;
    }
    plan->kind = INSITU__UPDATE_INCREMENTAL;
    p->last.changed = d.changed;
    p->last.moved = d.moved;
    size_t nw, ew;
    insitu__octree_gpu_sizes(p->tree, &nw, &ew);
    /* Entries that outgrew their buffer are closed up instead (octree/, COMPACTION), then
     * uploaded whole with the nodes: far cheaper than regrowing the buffer (still done when
     * the closed-up entries do not fit), which also kept twice the memory
     * (docs/renderer_notes.md). */
    plan->whole = entry_capacity > 0 && ew * 4 > entry_capacity && insitu__octree_compact(p->tree);
    plan->node_ranges = d.node_ranges;
    plan->node_range_count = d.node_range_count;
    plan->entry_ranges = d.entry_ranges;
    plan->entry_range_count = d.entry_range_count;
    plan->slots = p->pt_changed;
    plan->what = p->pt_what;
    plan->slot_count = p->pt_changed_n;
}

insitu_result insitu__points_build_tree(insitu__points *p, const insitu__particle_set *ps,
                                        const insitu__render_settings *rs, insitu__points_plan *plan,
                                        insitu__msg *m)
{
    insitu__octree *tree = NULL;
    insitu_result res;
    int threshold = rs->leaf_threshold;
    bool pick = false;
    plan->tree = NULL;
    if (threshold == 0) {
        /* auto: picked at the first build and again when the count has changed 2x (or the
         * settings changed), else kept, so that steps between picks can update the tree */
        pick = !(p->tree && p->tree_asked == 0 && p->tree_depth == rs->max_depth &&
                 ps->count <= 2 * p->auto_count && 2 * ps->count >= p->auto_count);
        threshold = p->tree_threshold;
    }
    /* A tree that may be updated gets room in its leaves (octree/, LEAF SLACK). */
    unsigned flags = p->policy != INSITU__POLICY_REBUILD ? INSITU__BUILD_SLACK : 0;
    if (pick) {
        size_t budget = auto_budget(rs, ps->count), tree_bytes = 0;
        size_t points = INSITU__POINT_BYTES * ps->count;   /* nothing fits when the points do not: 64 */
        res = insitu__octree_build_auto(ps, rs->max_depth, budget > points ? budget - points : 0,
                                        rs->build_threads, flags, &tree, &tree_bytes, m);
        p->last.threshold_picked = true;
        p->last.memory_budget = budget;
        p->auto_count = ps->count;
    } else {
        /* In the old tree's memory (octree/, BUILD REUSE): it is replaced anyway. Once the
         * build has it, a failure leaves no tree (as a failed update does): the next step
         * builds one; the buffers keep the last particles for the frames until then. */
        insitu__octree *old = p->fresh_builds ? NULL : p->tree;
        if (old)
            p->tree = NULL;
        res = insitu__octree_build_reuse(ps, threshold, rs->max_depth, rs->build_threads, flags,
                                         &old, &tree, m);
        if (old)
            p->tree = old;   /* still there when the particles failed validation */
        p->last.reused = tree && insitu__octree_reused(tree);
    }
    if (res != INSITU_OK)
        return res;
    size_t pbytes;   /* point data: INSITU__POINT_BYTES a particle */
    if ((res = insitu__octree_check_encodable(tree, m)) != INSITU_OK ||
        !insitu__mul_size(ps->count, INSITU__POINT_BYTES, &pbytes)) {
        insitu__octree_free(&tree);
        return res != INSITU_OK ? res : insitu__fail(m, INSITU_ERR_OVERFLOW, "too many particles");
    }
    plan->kind = INSITU__UPDATE_REBUILD;
    plan->tree = tree;
    return INSITU_OK;
}

void insitu__points_set_root(insitu__points *p, const insitu__points_plan *plan)
{
    insitu__octree_root(plan->tree, p->root_min, &p->root_size);
}

void insitu__points_discard(insitu__points_plan *plan)
{
    insitu__octree_free(&plan->tree);
}

void insitu__points_take_tree(insitu__points *p, insitu__points_plan *plan, const insitu__render_settings *rs)
{
    insitu__octree_free(&p->tree);
    p->tree = plan->tree;
    plan->tree = NULL;
    p->tree_threshold = insitu__octree_threshold(p->tree);
    p->tree_asked = rs->leaf_threshold;
    p->tree_depth = rs->max_depth;
}
