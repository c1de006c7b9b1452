/* points/policy.c -- the update-or-rebuild cost model, and the plan it makes.
 *
 * REBUILD RE-PROBE. The rebuild's estimate is refreshed only by rebuilds, and the first is the
 * first set's build, cold (new GPU buffers, fresh pages: far slower than the rebuilds after
 * it; docs/renderer_notes.md). So at 10% of 1,000,000 moved a step the automatic choice
 * updated, for good, where a rebuild was cheaper. Now, where the estimate picks the update but
 * puts a rebuild within 4 times it (the estimate need only be 4x too high for the choice to
 * flip), after rebuild_reprobe_after such steps in a row (4, then doubling up to 1024 each
 * time the re-measured rebuild still loses) the step rebuilds instead, and its time replaces
 * the estimate. Far cheaper updates (1% moved: a fifth of a cold estimate) never pay for one.
 *
 * The other way round: after 16 steps in a row estimated cheaper to rebuild the update is
 * measured again (insitu__points_choose says why). */
#include "points/points.h"

/* Running cost estimate (ms per particle): an average of the recent samples, each first held
 * within a factor 2 of the estimate, so one step slowed by another process on a shared machine
 * cannot flip the next choice. */
static double running_estimate(double est, double sample)
{
    if (!(est > 0))
        return sample;
    if (sample > 2 * est)
        sample = 2 * est;
    if (sample < 0.5 * est)
        sample = 0.5 * est;
    return 0.75 * est + 0.25 * sample;
}

/* True when this step is to be the re-measuring rebuild (REBUILD RE-PROBE). */
static bool rebuild_reprobe_due(insitu__points *p, double est_update, double est_rebuild)
{
    if (p->policy != INSITU__POLICY_AUTO || !(est_rebuild > 0) || est_update > est_rebuild ||
        4.0 * est_update <= est_rebuild) {
        p->updates_by_estimate = 0;
        return false;
    }
    if (p->rebuild_reprobe_after < 4)
        p->rebuild_reprobe_after = 4;
    if (++p->updates_by_estimate < p->rebuild_reprobe_after)
        return false;
    p->updates_by_estimate = 0;
    return true;
}

static void plan_none(insitu__points_plan *plan, const char *why)
{
    memset(plan, 0, sizeof *plan);
    plan->kind = INSITU__UPDATE_NONE;
    plan->why = why;
}

void insitu__points_begin(insitu__points *p, const insitu__particle_set *in)
{
    insitu__particle_update last = {0};
    last.particles = in ? in->count : 0;
    last.est_update_ms = last.est_rebuild_ms = 0;
    p->last = last;
}

bool insitu__points_index_path(const insitu__points *p, const insitu__particle_set *in,
                               const insitu__render_settings *rs, bool uploaded)
{
    return !in->ids && p->slots_valid && !p->slots_by_id && p->coin_valid && uploaded && p->tree &&
           p->policy != INSITU__POLICY_REBUILD && rs->leaf_threshold == p->tree_asked &&
           rs->max_depth == p->tree_depth &&
           (rs->leaf_threshold != 0 || (in->count <= 2 * p->auto_count && 2 * in->count >= p->auto_count));
}

/* The index path: `in` is used as it is (slot = index), and after the update only the changed
 * slots are copied into p->slots (insitu__points_copy_changed). */
void insitu__points_plan_by_index(insitu__points *p, const insitu__particle_set *in, bool *skip_merge,
                                  insitu__points_plan *plan)
{
    plan_none(plan, NULL);
    size_t n = in->count, changed = 0;
    if (!insitu__points_find_changes(p, in, &changed))
        return;
    bool coincident = false;
    if (!insitu__points_coin_update(p, &p->slots, in, p->moved_slots, p->moved_n, &coincident) || coincident) {
        p->coin_valid = false;   /* merge_coincident makes it anew */
        return;
    }
    *skip_merge = true;
    double est_rebuild = p->ms_per_particle > 0 ? p->ms_per_particle * (double)n : 0.0;
    double per = p->ms_per_moved > 0 ? p->ms_per_moved : 4.0 * p->ms_per_particle;
    p->last.est_update_ms = per * (double)changed;
    p->last.est_rebuild_ms = est_rebuild;
    p->last.changed = changed;
    if (p->policy == INSITU__POLICY_AUTO && est_rebuild > 0 && p->last.est_update_ms > est_rebuild)
        return;
    if (rebuild_reprobe_due(p, p->last.est_update_ms, est_rebuild)) {
        p->probe_rebuild = true;   /* the usual way, to that rebuild */
        return;
    }
    /* Room for the births first: once the GPU holds the new step the slots must follow. */
    if (!insitu__points_grow_slots(p, n))
        return;
    plan->kind = INSITU__UPDATE_INCREMENTAL;
    plan->est_rebuild = est_rebuild;
}

void insitu__points_choose(insitu__points *p, const insitu__render_settings *rs, bool matched, bool uploaded,
                         insitu__points_plan *plan)
{
    plan_none(plan, NULL);
    const insitu__particle_set *next = &p->scratch_set;
    size_t n = next->count;
    double est_rebuild = p->ms_per_particle > 0 ? p->ms_per_particle * (double)n : 0.0;
    bool try_update = matched && uploaded && p->tree && p->policy != INSITU__POLICY_REBUILD;
    const char *why = !matched ? (p->slots_valid ? "ids appeared or vanished" : "first set")
                      : p->policy == INSITU__POLICY_REBUILD ? "rebuild asked for" : "no tree";
    bool probe_rebuild = false;   /* (REBUILD RE-PROBE) */
    if (try_update) {
        size_t changed = 0;
        if (!insitu__points_find_changes(p, next, &changed)) {
            try_update = false;
            why = "out of memory";
        }
        if (rs->leaf_threshold != p->tree_asked || rs->max_depth != p->tree_depth) {
            try_update = false;
            why = "leaf_threshold or max_depth changed";
        } else if (rs->leaf_threshold == 0 && (n > 2 * p->auto_count || 2 * n < p->auto_count)) {
            try_update = false;
            why = "leaf_threshold auto: the particle count changed 2x since its pick";
        } else {
            double per = p->ms_per_moved > 0 ? p->ms_per_moved : 4.0 * p->ms_per_particle;
            double est_update = per * (double)changed;
            p->last.est_update_ms = est_update;
            if (p->policy == INSITU__POLICY_AUTO && est_rebuild > 0 && est_update > est_rebuild) {
                /* After 16 such steps in a row the update is measured again: the estimate is
                 * only refreshed by updates, and one slow update (a busy machine, a small
                 * set's fixed costs spread over few particles) would otherwise rule them out
                 * for good. A re-measured update that loses doubles the wait (up to 1024
                 * steps): one every 16 steps that loses by 4x costs a fifth more a step. */
                if (p->reprobe_after < 16)
                    p->reprobe_after = 16;
                /* Not when the estimate is 8 times a rebuild: no stale estimate is that far
                 * off (each sample is held within 2x of it), and with every particle moving
                 * an update can cost 30 rebuilds: a stall to measure what is known. Fewer
                 * moved particles lower the estimate with them. */
                if (++p->rebuilds_by_estimate >= p->reprobe_after && est_update <= 8.0 * est_rebuild) {
                    p->rebuilds_by_estimate = 0;
                    if (p->reprobe_after < 1024)
                        p->reprobe_after *= 2;
                    why = "update re-measured (after steps in a row estimated cheaper to rebuild)";
                } else {
                    try_update = false;
                    why = "estimated cheaper to rebuild";
                }
            } else if (p->probe_rebuild || rebuild_reprobe_due(p, est_update, est_rebuild)) {
                probe_rebuild = true;
                try_update = false;
                why = "rebuild re-measured (after steps in a row estimated cheaper to update)";
            }
        }
        p->last.changed = changed;
    }
    p->probe_rebuild = false;
    p->last.est_rebuild_ms = est_rebuild;
    plan->kind = try_update ? INSITU__UPDATE_INCREMENTAL : INSITU__UPDATE_REBUILD;
    plan->why = why;
    plan->probe_rebuild = probe_rebuild;
    plan->est_rebuild = est_rebuild;
}

void insitu__points_updated(insitu__points *p, double ms, bool probe)
{
    if (p->last.changed > 0) {
        double per = ms / (double)p->last.changed;
        /* a re-measuring step replaces the estimate it was made to check */
        p->ms_per_moved = probe ? per : running_estimate(p->ms_per_moved, per);
    }
    p->last.kind = p->last.changed > 0 || p->last.bytes > 0 ? INSITU__UPDATE_INCREMENTAL
                                                            : INSITU__UPDATE_NONE;
    p->last.why = p->last.kind == INSITU__UPDATE_NONE ? "nothing changed"
                  : p->policy == INSITU__POLICY_UPDATE ? "update asked for"
                                                       : "estimated cheaper to update";
}

void insitu__points_rebuilt(insitu__points *p, const insitu__points_plan *plan, size_t n, double ms)
{
    double sample = ms / (double)(n ? n : 1);
    /* a re-measuring rebuild replaces the estimate it was made to check */
    p->ms_per_particle = plan->probe_rebuild ? sample : running_estimate(p->ms_per_particle, sample);
    if (plan->probe_rebuild) {
        if (ms >= p->last.est_update_ms && p->rebuild_reprobe_after < 1024)
            p->rebuild_reprobe_after *= 2;   /* the update still wins: wait longer */
        else if (ms < p->last.est_update_ms)
            p->rebuild_reprobe_after = 4;
    }
}

void insitu__points_index_done(insitu__points *p, const insitu__particle_set *in, double ms)
{
    size_t nold = p->slots.count;
    insitu__points_updated(p, ms, false);
    p->rebuilds_by_estimate = 0;
    p->reprobe_after = 16;
    insitu__points_copy_changed(p, in, nold);
}

void insitu__points_update_done(insitu__points *p, const insitu__points_plan *plan, double ms, bool by_id)
{
    bool probe = p->policy == INSITU__POLICY_AUTO && plan->est_rebuild > 0 &&
                 p->last.est_update_ms > plan->est_rebuild;
    insitu__points_updated(p, ms, probe);
    if (!probe || ms <= plan->est_rebuild)
        p->reprobe_after = 16;   /* the update is (again) the cheaper one */
    if (probe)
        p->last.why = plan->why;   /* the re-measuring step says so */
    p->rebuilds_by_estimate = 0;
    insitu__points_swap_slots(p, by_id);
}

void insitu__points_rebuild_done(insitu__points *p, const insitu__points_plan *plan, const char *why, bool ok,
                                 double ms, bool matched, bool by_id)
{
    size_t n = p->scratch_set.count;
    if (ok) {
        insitu__points_rebuilt(p, plan, n, ms);
        insitu__points_swap_slots(p, by_id);
    } else {
        p->slots_valid = false;
    }
    p->last.kind = INSITU__UPDATE_REBUILD;
    p->last.why = why;
    if (!matched)
        p->last.changed = n;
    p->last.moved = p->last.changed;
}
