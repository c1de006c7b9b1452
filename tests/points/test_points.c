/* test_points.c -- points/ on the CPU alone (no EGL, no GL): the plan the renderer uploads.
 * Slot matching by id, coincidence merging, the update-or-rebuild choice from given cost
 * estimates (and its re-probe), and the point-word packing. */
#include "check.h"
#include "points/points.h"

#include <stdint.h>

enum { N = 64 };

typedef struct scene {
    double pos[3 * N], rad[N], sig[N], rgb[3 * N];
    int64_t ids[N];
    insitu__particle_set ps;
} scene;

static void make_scene(scene *s, size_t n, double shift, bool with_ids)
{
    for (size_t i = 0; i < n; ++i) {
        for (int a = 0; a < 3; ++a) {
            s->pos[3 * i + a] = 0.1 + 0.8 * fmod(0.618 * (double)(3 * i + (size_t)a + 1), 1.0);
            s->rgb[3 * i + a] = 0.25 * (double)a;
        }
        s->rad[i] = 0.02;
        s->sig[i] = 10.0;
        s->ids[i] = (int64_t)(100 + i);
    }
    for (size_t i = 0; i < n / 2; ++i)   /* the first half moves by `shift` */
        s->pos[3 * i] += shift;
    insitu__particle_set ps = {n, s->pos, s->rad, s->sig, s->rgb, with_ids ? s->ids : NULL, 4.0, false};
    s->ps = ps;
}

static void settings(insitu__render_settings *rs)
{
    memset(rs, 0, sizeof *rs);
    rs->leaf_threshold = 8;
    rs->max_depth = 10;
}

/* p holds `s` as its slots and a tree of them, as after a first rebuild. */
static void first_set(insitu__points *p, const scene *s, const insitu__render_settings *rs)
{
    insitu__msg m = {{0}};
    bool matched = true;
    CHECK_EQ_INT(insitu__points_assign_slots(p, &s->ps, &matched, &m), INSITU_OK);
    CHECK(!matched);
    insitu__points_swap_slots(p, s->ps.ids != NULL);
    CHECK_EQ_INT(insitu__octree_build(&p->slots, rs->leaf_threshold, rs->max_depth, &p->tree, &m), INSITU_OK);
    p->tree_threshold = p->tree_asked = rs->leaf_threshold;
    p->tree_depth = rs->max_depth;
}

/* The next step's plan for `s`, from the given estimates (ms a particle: rebuild; ms a moved
 * particle: update). */
static void plan_for(insitu__points *p, const scene *s, const insitu__render_settings *rs, double ms_rebuild,
                     double ms_moved, insitu__points_plan *plan)
{
    insitu__msg m = {{0}};
    bool matched = false;
    p->ms_per_particle = ms_rebuild;
    p->ms_per_moved = ms_moved;
    insitu__points_begin(p, &s->ps);
    CHECK_EQ_INT(insitu__points_assign_slots(p, &s->ps, &matched, &m), INSITU_OK);
    CHECK(matched);
    insitu__points_choose(p, rs, matched, true, plan);
}

/* Half of 64 particles moved: an update estimated at 32 x 1 ms against a rebuild of 64 x 0.01
 * ms rebuilds; at 32 x 1e-5 ms it updates, with the changed slots (and only them) listed. */
static void policy_picks_by_estimate(void)
{
    insitu__points p = {0};
    insitu__render_settings rs;
    settings(&rs);
    scene s0, s1;
    make_scene(&s0, N, 0.0, false);
    make_scene(&s1, N, 0.01, false);
    first_set(&p, &s0, &rs);
    insitu__points_plan plan;
    plan_for(&p, &s1, &rs, 0.01, 1.0, &plan);
    CHECK_EQ_INT(plan.kind, INSITU__UPDATE_REBUILD);
    CHECK_MSG(plan.why && !strcmp(plan.why, "estimated cheaper to rebuild"), "why: %s", plan.why);
    CHECK_NEAR(p.last.est_update_ms, 32.0, 1e-9);
    CHECK_NEAR(plan.est_rebuild, 0.64, 1e-9);
    CHECK_EQ_INT(p.last.changed, N / 2);
    plan_for(&p, &s1, &rs, 0.01, 1e-5, &plan);
    CHECK_EQ_INT(plan.kind, INSITU__UPDATE_INCREMENTAL);
    CHECK_EQ_INT(p.moved_n, N / 2);
    CHECK_EQ_INT(p.pt_changed_n, N / 2);
    for (size_t i = 0; i < p.pt_changed_n; ++i) {
        CHECK_EQ_INT(p.pt_changed[i], i);
        CHECK_EQ_INT(p.pt_what[i], INSITU__PT_CENTRE);
    }
    /* the policies pinned: always rebuild, whatever the estimates */
    p.policy = INSITU__POLICY_REBUILD;
    plan_for(&p, &s1, &rs, 0.01, 1e-5, &plan);
    CHECK_EQ_INT(plan.kind, INSITU__UPDATE_REBUILD);
    CHECK_MSG(plan.why && !strcmp(plan.why, "rebuild asked for"), "why: %s", plan.why);
    /* the tree was made for other settings */
    p.policy = INSITU__POLICY_AUTO;
    rs.max_depth = 9;
    plan_for(&p, &s1, &rs, 0.01, 1e-5, &plan);
    CHECK_EQ_INT(plan.kind, INSITU__UPDATE_REBUILD);
    CHECK_MSG(plan.why && !strcmp(plan.why, "leaf_threshold or max_depth changed"), "why: %s", plan.why);
    insitu__points_free(&p);
}

/* REBUILD RE-PROBE: an update estimated cheaper, but within 4x of a rebuild, is planned for 3
 * steps in a row; the 4th is a re-measuring rebuild. Far cheaper updates never are. */
static void rebuild_reprobe(void)
{
    insitu__points p = {0};
    insitu__render_settings rs;
    settings(&rs);
    scene s0, s1;
    make_scene(&s0, N, 0.0, false);
    make_scene(&s1, N, 0.01, false);
    first_set(&p, &s0, &rs);
    insitu__points_plan plan;
    for (int step = 1; step <= 4; ++step) {
        plan_for(&p, &s1, &rs, 0.01, 0.01, &plan);   /* update 0.32 ms, rebuild 0.64 ms */
        CHECK_EQ_INT(plan.kind, step < 4 ? INSITU__UPDATE_INCREMENTAL : INSITU__UPDATE_REBUILD);
        CHECK_EQ_INT(plan.probe_rebuild, step == 4);
    }
    CHECK_MSG(plan.why && strstr(plan.why, "rebuild re-measured"), "why: %s", plan.why);
    for (int step = 1; step <= 8; ++step) {
        plan_for(&p, &s1, &rs, 0.01, 1e-4, &plan);   /* update 0.0032 ms: 200x cheaper */
        CHECK_EQ_INT(plan.kind, INSITU__UPDATE_INCREMENTAL);
    }
    insitu__points_free(&p);
}

/* SLOTS: matched by id, a particle keeps its slot however the arrays are reordered; the dead
 * leave holes that the survivors above the new count and then the newborn fill, in order. */
static void slots_follow_ids(void)
{
    insitu__points p = {0};
    insitu__msg m = {{0}};
    double pos[3 * 4], rad[4], sig[4], rgb[3 * 4];
    int64_t ids[4] = {10, 11, 12, 13};
    for (int i = 0; i < 4; ++i) {
        pos[3 * i] = pos[3 * i + 1] = pos[3 * i + 2] = 0.1 * (i + 1);
        rad[i] = 0.01 * (i + 1);
        sig[i] = 1;
        rgb[3 * i] = rgb[3 * i + 1] = rgb[3 * i + 2] = 0.5;
    }
    insitu__particle_set ps = {4, pos, rad, sig, rgb, ids, 4.0, false};
    bool matched = true;
    CHECK_EQ_INT(insitu__points_assign_slots(&p, &ps, &matched, &m), INSITU_OK);
    CHECK(!matched);
    insitu__points_swap_slots(&p, true);
    /* reordered: 13, 10, 12, 11 with their own data */
    const int order[4] = {3, 0, 2, 1};
    double pos2[3 * 4], rad2[4], sig2[4], rgb2[3 * 4];
    int64_t ids2[4];
    for (int k = 0; k < 4; ++k) {
        int i = order[k];
        memcpy(&pos2[3 * k], &pos[3 * i], 3 * sizeof(double));
        memcpy(&rgb2[3 * k], &rgb[3 * i], 3 * sizeof(double));
        rad2[k] = rad[i];
        sig2[k] = sig[i];
        ids2[k] = ids[i];
    }
    insitu__particle_set ps2 = {4, pos2, rad2, sig2, rgb2, ids2, 4.0, false};
    CHECK_EQ_INT(insitu__points_assign_slots(&p, &ps2, &matched, &m), INSITU_OK);
    CHECK(matched);
    for (int s = 0; s < 4; ++s) {
        CHECK_EQ_INT(p.scratch_id[s], ids[s]);
        CHECK_EQ_INT(ids2[p.scratch_src[s]], ids[s]);
    }
    size_t changed = 99;
    CHECK(insitu__points_find_changes(&p, &p.scratch_set, &changed));
    CHECK_EQ_INT(changed, 0);
    CHECK_EQ_INT(p.pt_changed_n, 0);
    insitu__points_swap_slots(&p, true);
    /* 10 and 12 die, 99 is born: 13 (slot 3, past the new count) takes the hole at 0, 99 the
     * one at 2, 11 keeps slot 1 */
    int64_t ids3[3] = {13, 99, 11};
    insitu__particle_set ps3 = {3, pos2, rad2, sig2, rgb2, ids3, 4.0, false};
    CHECK_EQ_INT(insitu__points_assign_slots(&p, &ps3, &matched, &m), INSITU_OK);
    CHECK(matched);
    const int64_t want[3] = {13, 11, 99};
    for (int s = 0; s < 3; ++s)
        CHECK_EQ_INT(p.scratch_id[s], want[s]);
    /* a duplicated id is refused */
    int64_t dup[3] = {13, 13, 11};
    insitu__particle_set ps4 = {3, pos2, rad2, sig2, rgb2, dup, 4.0, false};
    CHECK_EQ_INT(insitu__points_assign_slots(&p, &ps4, &matched, &m), INSITU_ERR_INVALID_ARGUMENT);
    insitu__points_free(&p);
}

/* COINCIDENCE: two particles at one place with one radius become one kernel of the summed
 * sigma and the sigma-weighted colour; the kept table then sees a particle moved onto another. */
static void coincident_merged(void)
{
    insitu__points p = {0};
    insitu__msg m = {{0}};
    double pos[9] = {0.5, 0.5, 0.5, 0.2, 0.3, 0.4, 0.5, 0.5, 0.5}, rad[3] = {0.1, 0.1, 0.1};
    double sig[3] = {1, 2, 3}, rgb[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    insitu__particle_set ps = {3, pos, rad, sig, rgb, NULL, 4.0, false}, out;
    bool merged = false;
    CHECK_EQ_INT(insitu__points_merge_coincident(&ps, &out, &merged, &p.coin_table, &p.coin_cap, &m), INSITU_OK);
    CHECK(merged);
    CHECK_EQ_INT(out.count, 2);
    CHECK_NEAR(out.sigma[0], 4.0, 0);
    CHECK_NEAR(out.rgb[0], 0.25, 1e-15);
    CHECK_NEAR(out.rgb[2], 0.75, 1e-15);
    CHECK_NEAR(out.sigma[1], 2.0, 0);
    insitu__particle_set_free(&out);
    /* none coincide: nothing merged, the table kept; then slot 1 moves onto slot 0 */
    pos[6] = 0.7;
    CHECK_EQ_INT(insitu__points_merge_coincident(&ps, &out, &merged, &p.coin_table, &p.coin_cap, &m), INSITU_OK);
    CHECK(!merged);
    CHECK_EQ_INT(out.count, 0);
    double pos2[9];
    memcpy(pos2, pos, sizeof pos2);
    pos2[3] = 0.5, pos2[4] = 0.5, pos2[5] = 0.5;
    insitu__particle_set next = {3, pos2, rad, sig, rgb, NULL, 4.0, false};
    const uint32_t changed[1] = {1};
    bool coincident = false;
    CHECK(insitu__points_coin_update(&p, &ps, &next, changed, 1, &coincident));
    CHECK(coincident);
    insitu__points_free(&p);
}

/* Point words (gl/gpu_layout.h): centre and radius in the root cube, rgb as 10-bit unorms
 * (rounded, clamped) and sigma per scene length. */
static void point_words_layout(void)
{
    const double c[3] = {0.0, 0.5, 2.0};
    uint32_t w = insitu__pack_rgb10(c);
    CHECK_EQ_INT(w & INSITU_RGB_MASK, 0);
    CHECK_EQ_INT((w >> INSITU_RGB_BITS) & INSITU_RGB_MASK, 512);
    CHECK_EQ_INT((w >> (2 * INSITU_RGB_BITS)) & INSITU_RGB_MASK, 1023);
    insitu__points p = {0};
    p.root_min[0] = 1, p.root_min[1] = 2, p.root_min[2] = 3;
    p.root_size = 4;
    double pos[3] = {3, 3, 3}, rad = 1, sig = 0.5, rgb[3] = {1, 1, 1};
    insitu__particle_set ps = {1, pos, &rad, &sig, rgb, NULL, 4.0, false};
    float pt[INSITU_POINT_WORDS], all_pt[INSITU_POINT_WORDS];
    uint32_t col[INSITU_COLOR_WORDS], all_col[INSITU_COLOR_WORDS];
    insitu__point_words(&p, &ps, 0, pt, col);
    CHECK_NEAR(pt[0], 0.5, 0);
    CHECK_NEAR(pt[1], 0.25, 0);
    CHECK_NEAR(pt[2], 0.0, 0);
    CHECK_NEAR(pt[3], 0.25, 0);
    float sg;
    memcpy(&sg, &col[1], sizeof sg);
    CHECK_NEAR(sg, 2.0, 0);
    insitu__points_fill_words(&p, &ps, all_pt, all_col, 1);
    CHECK(!memcmp(pt, all_pt, sizeof pt) && !memcmp(col, all_col, sizeof col));
}

CHECK_MAIN({"policy_picks_by_estimate", policy_picks_by_estimate}, {"rebuild_reprobe", rebuild_reprobe},
           {"slots_follow_ids", slots_follow_ids}, {"coincident_merged", coincident_merged},
           {"point_words_layout", point_words_layout})
