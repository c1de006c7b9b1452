/* test_octree_update.c -- the incremental octree on the CPU alone (no GL): after every step
 * of a random sequence the updated tree has exactly the leaves (cells) holding exactly the
 * particle sets of a fresh build from the same particles; the walks, their threads and the
 * compaction keep the tree. The cases through the renderer and GL are in
 * gl/test_octree_update_gl.c (the same CTest prefix, octree_update). */
#include "octree_update_util.h"
#include "util.h"
#include "scene.h"
#include "octree/octree.h"
#include "testing.h"

#include <stdio.h>

/* ------------------------------------------------------------------ the octree alone */

/* The update called directly, slot i = particle i (deaths swap the last particle in, births
 * append), for 300 steps at two settings of threshold and depth, with lists with holes and
 * dense, each kind once from trees built with the slack (LEAF SLACK) and once without. */
static void matches_rebuild(void)
{
    const int Ts[2] = {4, 12}, Ds[2] = {7, 10};
    for (int run = 0; run < 4; ++run) {
        /* runs 0, 1: lists with holes (a build's default); 2, 3: the same steps, dense */
        int c = run % 2;
        bool holes = run < 2;
        unsigned flags = run == 1 || run == 2 ? INSITU__BUILD_SLACK : 0;
        rng_s = 0xABCDEFULL + (uint64_t)c;
        plist p;
        pl_init(&p, 2500);
        /* prev: a copy of the set the tree was made from */
        plist prev;
        memset(&prev, 0, sizeof prev);
        insitu__particle_set ps, pp;
        pl_set(&p, &ps, false);
        insitu__octree *t = NULL;
        insitu__msg m = {{0}};
        CHECK_MSG(insitu__octree_build_flags(&ps, Ts[c], Ds[c], 1, flags, &t, &m) == INSITU_OK,
                  "%s", m.text);
        if (!t)
            return;
        CHECK_EQ_INT(insitu__octree_slack(t), flags != 0);
        insitu__octree_set_holes(t, holes);
        size_t acts[ACT_COUNT] = {0}, updated = 0, rebuilt = 0, moved = 0, bad_steps = 0;
        size_t node_words_up = 0, entry_words_up = 0;
        for (int step = 0; step < 300; ++step) {
            pl_reserve(&prev, p.n);
            prev.n = p.n;
            memcpy(prev.pos, p.pos, 3 * p.n * sizeof(double));
            memcpy(prev.radius, p.radius, p.n * sizeof(double));
            pl_step(&p, false, acts);
            pl_set(&prev, &pp, false);
            pl_set(&p, &ps, false);
            insitu__octree_delta d;
            insitu_result r = insitu__octree_update(t, &pp, &ps, &d, &m);
            CHECK_MSG(r == INSITU_OK, "step %d: %s", step, m.text);
            if (r != INSITU_OK)
                break;
            if (d.updated) {
                updated++;
                moved += d.moved;
                for (size_t i = 0; i < d.node_range_count; ++i)
                    node_words_up += d.node_ranges[i].count;
                for (size_t i = 0; i < d.entry_range_count; ++i)
                    entry_words_up += d.entry_ranges[i].count;
                /* The delta lies inside the encoding. */
                for (size_t i = 0; i < d.node_range_count; ++i)
                    CHECK_LE(d.node_ranges[i].first + d.node_ranges[i].count, d.node_words);
                for (size_t i = 0; i < d.entry_range_count; ++i)
                    CHECK_LE(d.entry_ranges[i].first + d.entry_ranges[i].count, d.entry_words);
            } else {
                rebuilt++;
                insitu__octree_free(&t);
                CHECK(insitu__octree_build_flags(&ps, Ts[c], Ds[c], 1, flags, &t, &m) == INSITU_OK);
                if (!t)
                    break;
                insitu__octree_set_holes(t, holes);
            }
            insitu__octree *fresh = NULL;
            CHECK(insitu__octree_build(&ps, Ts[c], Ds[c], &fresh, &m) == INSITU_OK);
            leafset a = {0}, b = {0};
            insitu__octree_for_each_leaf(t, collect, &a);
            insitu__octree_for_each_leaf(fresh, collect, &b);
            insitu__octree_stats sa, sb;
            insitu__octree_get_stats(t, &sa);
            insitu__octree_get_stats(fresh, &sb);
            size_t diff = leafsets_diff(&a, &b, "updated vs fresh", step);
            if (diff || sa.nodes != sb.nodes || sa.leaves != sb.leaves ||
                sa.point_entries != sb.point_entries || sa.empty_leaves != sb.empty_leaves)
                bad_steps++;
            CHECK_EQ_INT(diff, 0);
            CHECK_EQ_INT(sa.nodes, sb.nodes);
            CHECK_EQ_INT(sa.leaves, sb.leaves);
            CHECK_EQ_INT(sa.empty_leaves, sb.empty_leaves);
            CHECK_EQ_INT(sa.point_entries, sb.point_entries);
            /* The tree's own encoding decodes to the same leaves. */
            insitu__octree_gpu g;
            CHECK(insitu__octree_encode(t, &g, &m) == INSITU_OK);
            leafset e = {0};
            CHECK_MSG(insitu__octree_gpu_for_each_leaf(g.nodes, g.node_words, g.entries,
                                                       g.entry_count, collect, &e, &m) == INSITU_OK,
                      "step %d: %s", step, m.text);
            CHECK_EQ_INT(leafsets_diff(&e, &b, "encoding vs fresh", step), 0);
            insitu__octree_gpu_free(&g);
            leafset_free(&a);
            leafset_free(&b);
            leafset_free(&e);
            insitu__octree_free(&fresh);
            if (check_failures > 20)
                break;
        }
        printf("T %d, max_depth %d, lists %s: 300 steps, %zu updated in place, %zu rebuilt (root "
               "box changed or fragmented), %zu particles moved across leaves, %zu node words and "
               "%zu entry words rewritten; %zu steps differ from a fresh build\n  actions:",
               Ts[c], Ds[c], holes ? "with holes" : "dense", updated, rebuilt, moved,
               node_words_up, entry_words_up, bad_steps);
        for (int a = 0; a < ACT_COUNT; ++a)
            printf(" %s %zu%s", act_names[a], acts[a], a + 1 < ACT_COUNT ? "," : "\n");
        /* The sequence must exercise the update, not only rebuilds. */
        CHECK(updated >= 150);
        CHECK(rebuilt >= 5);
        insitu__octree_free(&t);
        pl_free(&p);
        pl_free(&prev);
    }
}

/* Bad arguments: a message, and the tree left usable. */
static void update_bad_input(void)
{
    rng_s = 0x5EEDULL;
    plist p;
    pl_init(&p, 300);
    insitu__particle_set ps, q;
    pl_set(&p, &ps, false);
    insitu__octree *t = NULL;
    insitu__msg m = {{0}};
    CHECK(insitu__octree_build(&ps, 8, 8, &t, &m) == INSITU_OK);
    insitu__octree_delta d;
    CHECK(insitu__octree_update(t, &ps, NULL, &d, &m) == INSITU_ERR_INVALID_ARGUMENT);
    CHECK(!d.updated);
    q = ps;
    q.count = ps.count - 1;   /* prev is not what the tree was made from */
    CHECK(insitu__octree_update(t, &q, &ps, &d, &m) == INSITU_ERR_INVALID_ARGUMENT);
    CHECK_MSG(strstr(m.text, "prev holds 299") != NULL, "message: %s", m.text);
    plist bad;
    pl_init(&bad, 300);
    memcpy(bad.pos, p.pos, 3 * p.n * sizeof(double));
    memcpy(bad.radius, p.radius, p.n * sizeof(double));
    bad.radius[7] = -1;
    pl_set(&bad, &q, false);
    CHECK(insitu__octree_update(t, &ps, &q, &d, &m) == INSITU_ERR_INVALID_ARGUMENT);
    CHECK_MSG(strstr(m.text, "particle 7") != NULL, "message: %s", m.text);
    /* Unchanged input: updated, nothing rewritten. */
    CHECK(insitu__octree_update(t, &ps, &ps, &d, &m) == INSITU_OK);
    CHECK(d.updated);
    CHECK_EQ_INT(d.changed, 0);
    CHECK_EQ_INT(d.node_range_count + d.entry_range_count, 0);
    insitu__octree_free(&t);
    pl_free(&p);
    pl_free(&bad);
}

/* The octree tests' moving cloud: 10,000 particles (and 8 at the corners, never moved: the
 * root box stays), built at leaf_threshold 16 with the slack, lists dense or with holes; NULL
 * when the build fails. moving_cloud_step: 1% of them moved to where others are (the bench's
 * steps), and the update from the previous step's particles (prev) into *d. */
static insitu__octree *moving_cloud(plist *p, plist *prev, insitu__particle_set *ps, bool holes)
{
    pl_init(p, 10000);
    pl_corners(p);
    memset(prev, 0, sizeof *prev);
    pl_set(p, ps, false);
    insitu__octree *t = NULL;
    insitu__msg m = {{0}};
    CHECK_MSG(insitu__octree_build_flags(ps, 16, 16, 1, INSITU__BUILD_SLACK, &t, &m) ==
              INSITU_OK, "%s", m.text);
    if (t)
        insitu__octree_set_holes(t, holes);
    return t;
}

static void moving_cloud_step(insitu__octree *t, plist *p, plist *prev, insitu__particle_set *ps,
                              insitu__particle_set *pp, insitu__octree_delta *d)
{
    pl_keep(prev, p);
    pl_move_to_others(p, p->n / 100, p->n - 8);
    pl_set(prev, pp, false);
    pl_set(p, ps, false);
    insitu__msg m = {{0}};
    CHECK_MSG(insitu__octree_update(t, pp, ps, d, &m) == INSITU_OK, "%s", m.text);
}

/* REUSE: 10,000 particles at leaf_threshold 16, 120 steps of 1% of them moved to where others
 * are (the bench's steps; 8 big particles at the corners keep the root box). The reservations
 * lists give up (moved, split, merged) are taken again, so the words no leaf holds stay under
 * a third of those the leaves hold (measured 0.21 at step 120: pieces too small for what is
 * asked, it grows slowly) and no step is refused for "more holes than entries" (a rebuild);
 * appending every new one instead (insitu__octree_set_reuse off) such a step comes before the
 * 120th (measured: the 67th and 70th). The lists stay a fresh build's (every 20th step here;
 * matches_rebuild checks every step, reuse on, under births, deaths and the rest). */
static void reuse_bounds_growth(void)
{
    for (int run = 0; run < 4; ++run) {
        bool holes = run % 2 == 0, reuse = run < 2;
        rng_s = 0x2E05EULL;
        plist p, prev;
        insitu__particle_set ps, pp;
        insitu__octree *t = moving_cloud(&p, &prev, &ps, holes);
        if (!t)
            return;
        insitu__octree_set_reuse(t, reuse);
        size_t first = 0, last = 0, updated = 0;
        for (int step = 0; step < 120; ++step) {
            insitu__octree_delta d;
            moving_cloud_step(t, &p, &prev, &ps, &pp, &d);
            updated += d.updated;
            if (!d.updated) {
                printf("step %d not updated: %s\n", step, d.reason);
                CHECK(strstr(d.reason, "more holes than entries") != NULL);
                break;
            }
            size_t nw, ew;
            insitu__octree_gpu_sizes(t, &nw, &ew);
            if (step == 0)
                first = ew;
            last = ew;
            if (step % 20 == 19)
                CHECK_EQ_INT(diff_fresh(t, &ps, 16, "updated vs fresh", step), 0);
        }
        insitu__octree_stats st;
        insitu__octree_get_stats(t, &st);
        double spare = (double)(st.entry_words - st.reserved_words) / (double)st.reserved_words;
        printf("%s, reuse %s: %zu of 120 steps updated; entry words %zu after the first, %zu "
               "after the last, %.2f of the reserved words not held by a leaf\n",
               holes ? "holes" : "dense", reuse ? "on" : "off", updated, first, last, spare);
        if (reuse) {
            CHECK_EQ_INT(updated, 120);
            CHECK_MSG(spare < 1.0 / 3.0, "spare %.3f", spare);
        } else {
            CHECK_MSG(updated < 120, "%zu", updated);
        }
        insitu__octree_free(&t);
        pl_free(&p);
        pl_free(&prev);
    }
}

/* WALKS: the changed particles' walks shared out between the build's threads give the tree a
 * 1-thread tree gets, word for word (insitu__octree_same), steps of 1% (one thread: too few),
 * 30% and 100% moved (several chunks, 4 threads), with holes and dense; and a fresh build's
 * leaves. The third run lets no thread start (insitu__octree_set_thread_limit 0): the calling
 * thread walks every piece. */
static void walks_threads_same(void)
{
    for (int run = 0; run < 3; ++run) {
        int holes = run % 2;
        insitu__octree_set_thread_limit(run == 2 ? 0 : 64);
        rng_s = 0x3A1C5ULL;
        plist p;
        pl_init(&p, 20000);
        pl_corners(&p);   /* never moved: the root box stays */
        plist prev;
        memset(&prev, 0, sizeof prev);
        insitu__particle_set ps, pp;
        pl_set(&p, &ps, false);
        insitu__octree *t1 = NULL, *t4 = NULL;
        insitu__msg m = {{0}};
        CHECK(insitu__octree_build_flags(&ps, 16, 16, 1, INSITU__BUILD_SLACK, &t1, &m) ==
              INSITU_OK);
        CHECK(insitu__octree_build_flags(&ps, 16, 16, 4, INSITU__BUILD_SLACK, &t4, &m) ==
              INSITU_OK);
        if (!t1 || !t4)
            return;
        insitu__octree_set_holes(t1, holes);
        insitu__octree_set_holes(t4, holes);
        CHECK(insitu__octree_same(t1, t4));
        const double fr[6] = {0.01, 0.3, 1.0, 0.3, 0.01, 1.0};
        for (int step = 0; step < 6; ++step) {
            pl_keep(&prev, &p);
            size_t k = (size_t)(fr[step] * (double)(p.n - 8));
            for (size_t j = 0; j < k; ++j) {
                size_t i = fr[step] >= 1.0 ? j : ui(p.n - 8);
                for (int c = 0; c < 3; ++c)
                    p.pos[3 * i + c] = fmin(fmax(p.pos[3 * i + c] + 0.03 * nr(), 0.0), 1.0);
            }
            pl_set(&prev, &pp, false);
            pl_set(&p, &ps, false);
            insitu__octree_delta d1, d4;
            CHECK(insitu__octree_update(t1, &pp, &ps, &d1, &m) == INSITU_OK);
            CHECK(insitu__octree_update(t4, &pp, &ps, &d4, &m) == INSITU_OK);
            CHECK_EQ_INT(d1.updated, d4.updated);
            CHECK_MSG(d1.updated, "step %d: %s", step, d1.reason);
            if (!d1.updated || !d4.updated) {
                insitu__octree_free(&t1);
                insitu__octree_free(&t4);
                CHECK(insitu__octree_build_flags(&ps, 16, 16, 1, INSITU__BUILD_SLACK, &t1, &m) ==
                      INSITU_OK);
                CHECK(insitu__octree_build_flags(&ps, 16, 16, 4, INSITU__BUILD_SLACK, &t4, &m) ==
                      INSITU_OK);
                if (!t1 || !t4)
                    return;
                insitu__octree_set_holes(t1, holes);
                insitu__octree_set_holes(t4, holes);
                printf("step %d rebuilt: %s\n", step, d1.updated ? d4.reason : d1.reason);
                continue;
            }
            CHECK_EQ_INT(d1.changed, d4.changed);
            CHECK_EQ_INT(d1.moved, d4.moved);
            CHECK_MSG(insitu__octree_same(t1, t4), "%s step %d (%.0f%% moved)",
                      holes ? "holes" : "dense", step, 100 * fr[step]);
            printf("%s step %d: %zu changed, %zu moved across leaves\n", holes ? "holes" : "dense",
                   step, d4.changed, d4.moved);
        }
        CHECK_EQ_INT(diff_fresh(t4, &ps, 16, "4 threads vs fresh", 6), 0);
        insitu__octree_free(&t1);
        insitu__octree_free(&t4);
        pl_free(&p);
        pl_free(&prev);
    }
    insitu__octree_set_thread_limit(64);
}

/* WALK VIEW: the AVX-512 walk (a node's 64 grandchildren at once, through the view of the
 * nodes) reaches the inner nodes and leaves, with the same count-sum shares in the same order,
 * as the plain walk, for the tree's own particles and for probe spheres placed to test every
 * tie: centres on the quarter-cell grid of each depth, or a Pythagorean offset from it ((3, 4,
 * 0), (1, 2, 2), (2, 3, 6) quarters), radii that reach a bound exactly (5, 3, 7 quarters, or
 * whole cells), one ulp under and over, and a few tiny and huge ones. Then the same update steps
 * run on the plain walk (insitu__octree_set_simd 0) and on the view give the same tree, word
 * for word. */
static void walk_view_same(void)
{
    rng_s = 0x77A1CULL;
    plist p;
    pl_init(&p, 6000);
    pl_corners(&p);
    insitu__particle_set ps, pp;
    pl_set(&p, &ps, false);
    insitu__octree *t = NULL;
    insitu__msg m = {{0}};
    CHECK(insitu__octree_build(&ps, 8, 12, &t, &m) == INSITU_OK);
    if (!t)
        return;
    insitu__octree_stats st;
    insitu__octree_get_stats(t, &st);
    long own = insitu__octree_check_walks(t, &ps);
    if (own == -1) {
        /* no AVX-512 here (or the view is off): the plain walk is the only one */
        printf("no walk view on this machine (no AVX-512): the plain walk alone\n");
        CHECK(!__builtin_cpu_supports("avx512f") || !__builtin_cpu_supports("avx512bw") ||
              !__builtin_cpu_supports("avx512vl"));
        insitu__octree_free(&t);
        pl_free(&p);
        return;
    }
    CHECK_EQ_INT(own, 0);
    double rmin[3], rsize;
    insitu__octree_root(t, rmin, &rsize);
    enum { PROBES = 24000 };
    double *pos = malloc(3 * PROBES * sizeof *pos), *rad = malloc(PROBES * sizeof *rad);
    const int off[4][3] = {{0, 0, 0}, {3, 4, 0}, {1, 2, 2}, {2, 3, 6}};
    const double len[4] = {0, 5, 3, 7};
    for (size_t i = 0; i < PROBES; ++i) {
        int d = 1 + (int)ui((size_t)st.depth + 1);   /* quarters of a depth-d cell's children */
        double h4 = ldexp(rsize, -(d + 2));
        size_t cells = (size_t)1 << (d + 2);
        int o = (int)ui(4), kind = (int)ui(8);
        for (int k = 0; k < 3; ++k) {
            int sgn = ur() < 0.5 ? -1 : 1;
            pos[3 * i + k] = rmin[k] + (double)ui(cells + 1) * h4 + sgn * off[o][(k + (int)i) % 3] * h4;
        }
        double r = o ? len[o] * h4 : (double)(1 + ui(6)) * h4;
        if (kind == 1)
            r = nextafter(r, 0.0);
        else if (kind == 2)
            r = nextafter(r, INFINITY);
        else if (kind == 3)
            r = ldexp(r, 1 + (int)ui(3));   /* a whole cell or a few */
        else if (kind == 4)
            r = i % 2 ? 1e-9 * h4 : 4.0 * rsize;
        rad[i] = r;
    }
    insitu__particle_set probe;
    memset(&probe, 0, sizeof probe);
    probe.count = PROBES;
    probe.pos = pos;
    probe.radius = rad;
    long differ = insitu__octree_check_walks(t, &probe);
    printf("tree of %zu particles (depth %d, %zu leaves): own spheres differ %ld, %d probe "
           "spheres differ %ld (want 0, 0)\n", ps.count, st.depth, st.leaves, own, PROBES, differ);
    CHECK_EQ_INT(differ, 0);
    free(pos);
    free(rad);
    insitu__octree_free(&t);

    /* the same steps on the plain walk and on the view */
    insitu__octree *ta = NULL, *tb = NULL;
    CHECK(insitu__octree_build(&ps, 16, 16, &ta, &m) == INSITU_OK);
    CHECK(insitu__octree_build(&ps, 16, 16, &tb, &m) == INSITU_OK);
    plist prev;
    memset(&prev, 0, sizeof prev);
    size_t updated = 0;
    for (int step = 0; step < 8 && ta && tb; ++step) {
        pl_keep(&prev, &p);
        pl_move_to_others(&p, 60, p.n - 8);
        pl_set(&prev, &pp, false);
        pl_set(&p, &ps, false);
        insitu__octree_delta da, db;
        insitu__octree_set_simd(0);
        CHECK(insitu__octree_update(ta, &pp, &ps, &da, &m) == INSITU_OK);
        insitu__octree_set_simd(2);
        CHECK(insitu__octree_update(tb, &pp, &ps, &db, &m) == INSITU_OK);
        CHECK_EQ_INT(da.updated, db.updated);
        CHECK_EQ_INT(da.moved, db.moved);
        updated += da.updated && db.updated;
        CHECK(insitu__octree_same(ta, tb));
    }
    printf("8 steps of 60 moved: %zu updated on both walks, trees the same\n", updated);
    CHECK_EQ_INT(updated, 8);
    insitu__octree_free(&ta);
    insitu__octree_free(&tb);
    pl_free(&prev);
    pl_free(&p);
}

/* COMPACTION (octree/update_reuse.c): 10,000 particles at leaf_threshold 16, 120 steps of 1% moved to
 * where others are (the bench's steps), lists dense and with holes, compacted every 10th step.
 * A compaction keeps every leaf's list word for word, in its order (read raw before and
 * after), leaves no word outside a reservation, cuts the entries to within a tenth of a fresh
 * build's with the slack, and the encoding decodes to a fresh build's leaves; the updates after
 * it still give a fresh build's tree (the reservations and free pieces it left are sound). */
static void compact_keeps_tree(void)
{
    for (int holes = 0; holes < 2; ++holes) {
        rng_s = 0xC0AC7ULL + (uint64_t)holes;
        plist p, prev;
        insitu__particle_set ps, pp;
        insitu__octree *t = moving_cloud(&p, &prev, &ps, holes);
        if (!t)
            return;
        insitu__msg m = {{0}};
        size_t compactions = 0, cut = 0, before_words = 0;
        for (int step = 1; step <= 120; ++step) {
            insitu__octree_delta d;
            moving_cloud_step(t, &p, &prev, &ps, &pp, &d);
            CHECK_MSG(d.updated, "step %d: %s", step, d.reason);
            if (step % 10 == 0) {
                leafset a = {0}, b = {0}, e = {0}, f = {0};
                insitu__octree_for_each_leaf(t, collect_raw, &a);
                size_t nw, ew0, ew1;
                insitu__octree_gpu_sizes(t, &nw, &ew0);
                CHECK(insitu__octree_compact(t));
                compactions++;
                insitu__octree_gpu_sizes(t, &nw, &ew1);
                cut += ew0 - ew1;
                before_words = ew0;
                insitu__octree_for_each_leaf(t, collect_raw, &b);
                CHECK_EQ_INT(leafsets_diff(&a, &b, "compacted vs before, raw", step), 0);
                insitu__octree_stats st;
                insitu__octree_get_stats(t, &st);
                CHECK_EQ_INT(st.entry_words, st.reserved_words);
                CHECK_EQ_INT(st.entry_words, ew1);
                insitu__octree *fresh = NULL;
                CHECK(insitu__octree_build_flags(&ps, 16, 16, 1, INSITU__BUILD_SLACK, &fresh, &m) ==
                      INSITU_OK);
                size_t fnw, few;
                insitu__octree_gpu_sizes(fresh, &fnw, &few);
                CHECK_MSG(ew1 <= few + few / 10, "step %d: %zu entry words, a fresh build %zu",
                          step, ew1, few);
                insitu__octree_for_each_leaf(fresh, collect, &f);
                insitu__octree_gpu g;
                CHECK(insitu__octree_encode(t, &g, &m) == INSITU_OK);
                CHECK_MSG(insitu__octree_gpu_for_each_leaf(g.nodes, g.node_words, g.entries,
                                                           g.entry_count, collect, &e, &m) == INSITU_OK,
                          "step %d: %s", step, m.text);
                CHECK_EQ_INT(leafsets_diff(&e, &f, "compacted encoding vs fresh", step), 0);
                insitu__octree_gpu_free(&g);
                insitu__octree_free(&fresh);
                leafset_free(&a);
                leafset_free(&b);
                leafset_free(&e);
                leafset_free(&f);
            }
            if (step % 10 == 5)
                CHECK_EQ_INT(diff_fresh(t, &ps, 16, "updated after compaction vs fresh", step), 0);
        }
        printf("lists %s: 120 steps, %zu compactions took %zu entry words off (%zu before the "
               "last)\n", holes ? "with holes" : "dense", compactions, cut, before_words);
        CHECK_EQ_INT(compactions, 12);
        CHECK(cut > 0);
        insitu__octree_free(&t);
        pl_free(&p);
        pl_free(&prev);
    }
}

CHECK_MAIN({"walks_threads_same", walks_threads_same}, {"walk_view_same", walk_view_same},
           {"reuse_bounds_growth", reuse_bounds_growth}, {"matches_rebuild", matches_rebuild},
           {"update_bad_input", update_bad_input}, {"compact_keeps_tree", compact_keeps_tree})
