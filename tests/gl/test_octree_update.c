/* test_octree_update.c -- the incremental octree: after every step of a random sequence the
 * updated tree has exactly the leaves (cells) holding exactly the particle sets of a fresh
 * build from the same particles, the GPU buffers read back from GL decode to it, and a frame
 * rendered after many incremental steps equals one rendered after a fresh build, bit for bit. */
#include "scene_util.h"
#include "util.h"
#include "camera.h"
#include "params.h"
#include "scene.h"
#include "octree/octree.h"
#include "gl/renderer.h"
#include "testing.h"

#include <stdio.h>

/* ------------------------------------------------------------------ random numbers */

static uint64_t rng_s = 0x0C7EEULL;
static double ur(void)
{
    rng_s ^= rng_s << 13;
    rng_s ^= rng_s >> 7;
    rng_s ^= rng_s << 17;
    return (double)(rng_s >> 11) / 9007199254740992.0;
}
static double nr(void)
{
    double u = ur(), v = ur();
    return sqrt(-2.0 * log(u > 1e-300 ? u : 1e-300)) * cos(2 * INSITU__PI * v);
}
static size_t ui(size_t n)
{
    return n ? (size_t)(ur() * (double)n) % n : 0;
}

/* ------------------------------------------------------------------ a changing particle list */

typedef struct plist {
    size_t n, cap;
    double *pos, *radius, *sigma, *rgb;
    int64_t *ids;
    int64_t next_id;
    double centre[4][3];
} plist;

static void pl_reserve(plist *p, size_t n)
{
    if (n <= p->cap)
        return;
    size_t c = 2 * n + 16;
    p->pos = realloc(p->pos, 3 * c * sizeof(double));
    p->radius = realloc(p->radius, c * sizeof(double));
    p->sigma = realloc(p->sigma, c * sizeof(double));
    p->rgb = realloc(p->rgb, 3 * c * sizeof(double));
    p->ids = realloc(p->ids, c * sizeof(int64_t));
    p->cap = c;
}

static void pl_place(plist *p, size_t i)
{
    const double *c = p->centre[ui(4)];
    for (int k = 0; k < 3; ++k)
        p->pos[3 * i + k] = fmin(fmax(c[k] + 0.08 * nr(), 0.0), 1.0);
}

static void pl_add(plist *p)
{
    pl_reserve(p, p->n + 1);
    size_t i = p->n++;
    pl_place(p, i);
    p->radius[i] = 0.004 * pow(6.0, ur());
    p->sigma[i] = 20 + 40 * ur();
    for (int k = 0; k < 3; ++k)
        p->rgb[3 * i + k] = ur();
    p->ids[i] = p->next_id++;
}

static void pl_init(plist *p, size_t n)
{
    memset(p, 0, sizeof *p);
    p->next_id = 1000;
    for (int b = 0; b < 4; ++b)
        for (int k = 0; k < 3; ++k)
            p->centre[b][k] = 0.25 + 0.5 * ur();
    for (size_t i = 0; i < n; ++i)
        pl_add(p);
}

static void pl_free(plist *p)
{
    free(p->pos); free(p->radius); free(p->sigma); free(p->rgb); free(p->ids);
    memset(p, 0, sizeof *p);
}

static void pl_swap(plist *p, size_t a, size_t b)
{
    for (int k = 0; k < 3; ++k) {
        double t = p->pos[3 * a + k]; p->pos[3 * a + k] = p->pos[3 * b + k]; p->pos[3 * b + k] = t;
        t = p->rgb[3 * a + k]; p->rgb[3 * a + k] = p->rgb[3 * b + k]; p->rgb[3 * b + k] = t;
    }
    double t = p->radius[a]; p->radius[a] = p->radius[b]; p->radius[b] = t;
    t = p->sigma[a]; p->sigma[a] = p->sigma[b]; p->sigma[b] = t;
    int64_t id = p->ids[a]; p->ids[a] = p->ids[b]; p->ids[b] = id;
}

static void pl_set(const plist *p, insitu__particle_set *ps, bool with_ids)
{
    memset(ps, 0, sizeof *ps);
    ps->count = p->n;
    ps->pos = p->pos;
    ps->radius = p->radius;
    ps->sigma = p->sigma;
    ps->rgb = p->rgb;
    ps->ids = with_ids ? p->ids : NULL;
    ps->kappa = 3.0;
}

enum { ACT_SMALL, ACT_JUMP, ACT_BIRTH, ACT_DEATH, ACT_REORDER, ACT_RADIUS, ACT_LEAVE,
       ACT_COLOUR, ACT_COUNT };
static const char *act_names[ACT_COUNT] = {"small moves", "large jumps", "births", "deaths",
                                           "reorders", "radius changes", "leaving the box",
                                           "colour changes"};

/* One random step. `reorder` allows shuffles (particles matched by id); without it deaths
 * remove from the tail or swap the last particle in (slot-friendly), never shifting. */
static void pl_step(plist *p, bool reorder, size_t acts[ACT_COUNT])
{
    for (int a = 0; a < ACT_COUNT; ++a) {
        if (ur() > (a == ACT_LEAVE ? 0.12 : a == ACT_REORDER ? 0.25 : 0.4))
            continue;
        if (a == ACT_REORDER && !reorder)
            continue;
        acts[a]++;
        size_t k = 1 + ui(p->n / 20 + 2);
        switch (a) {
        case ACT_SMALL:
            for (size_t j = 0; j < 4 * k; ++j) {
                size_t i = ui(p->n);
                for (int c = 0; c < 3; ++c)
                    p->pos[3 * i + c] = fmin(fmax(p->pos[3 * i + c] + 0.003 * nr(), 0.0), 1.0);
            }
            break;
        case ACT_JUMP:
            for (size_t j = 0; j < k; ++j)
                pl_place(p, ui(p->n));
            break;
        case ACT_BIRTH:
            for (size_t j = 0; j < k; ++j)
                pl_add(p);
            break;
        case ACT_DEATH:
            for (size_t j = 0; j < k && p->n > 10; ++j) {
                size_t i = ur() < 0.5 ? p->n - 1 : ui(p->n);
                pl_swap(p, i, p->n - 1);
                p->n--;
            }
            break;
        case ACT_REORDER:
            if (ur() < 0.3) {
                for (size_t i = p->n - 1; i > 0; --i)
                    pl_swap(p, i, ui(i + 1));
            } else {
                for (size_t j = 0; j < k; ++j)
                    pl_swap(p, ui(p->n), ui(p->n));
            }
            break;
        case ACT_RADIUS:
            for (size_t j = 0; j < k; ++j) {
                size_t i = ui(p->n);
                p->radius[i] = fmin(fmax(p->radius[i] * pow(3.0, 2 * ur() - 1), 0.002), 0.06);
            }
            break;
        case ACT_LEAVE: {
            /* Out of the root box (it grows: a rebuild), or back in (it shrinks). */
            size_t i = ui(p->n);
            for (int c = 0; c < 3; ++c)
                p->pos[3 * i + c] = ur() < 0.5 ? -0.3 * ur() : 1.0 + 0.3 * ur();
            break;
        }
        case ACT_COLOUR:
            for (size_t j = 0; j < k; ++j) {
                size_t i = ui(p->n);
                p->sigma[i] = 20 + 40 * ur();
                p->rgb[3 * i] = ur();
            }
            break;
        }
    }
    /* Wanderers outside the box come back now and then, so the box shrinks again. */
    if (ur() < 0.15)
        for (size_t i = 0; i < p->n; ++i)
            for (int c = 0; c < 3; ++c)
                if (p->pos[3 * i + c] < 0.0 || p->pos[3 * i + c] > 1.0)
                    p->pos[3 * i + c] = fmin(fmax(p->pos[3 * i + c], 0.0), 1.0);
}

/* ------------------------------------------------------------------ leaf sets */

typedef struct leaf {
    int depth;
    uint32_t q[3];
    size_t count;
    uint32_t *list;            /* sorted, in the numbering of the comparison */
} leaf;

typedef struct leafset {
    leaf *v;
    size_t n, cap;
    const uint32_t *map;       /* optional: particle index -> comparison numbering */
} leafset;

static int cmp_u32(const void *a, const void *b)
{
    uint32_t x = *(const uint32_t *)a, y = *(const uint32_t *)b;
    return x < y ? -1 : x > y;
}

static void collect(void *user, const insitu__octree_leaf *l)
{
    leafset *ls = user;
    if (ls->n == ls->cap) {
        ls->cap = ls->cap ? 2 * ls->cap : 256;
        ls->v = realloc(ls->v, ls->cap * sizeof *ls->v);
    }
    leaf *o = &ls->v[ls->n++];
    o->depth = l->depth;
    memcpy(o->q, l->coord, sizeof o->q);
    o->count = l->count;
    o->list = malloc((l->count ? l->count : 1) * sizeof *o->list);
    for (size_t j = 0; j < l->count; ++j)
        o->list[j] = ls->map ? ls->map[l->particles[j]] : l->particles[j];
    qsort(o->list, l->count, sizeof *o->list, cmp_u32);
}

static int cmp_leaf(const void *a, const void *b)
{
    const leaf *x = a, *y = b;
    if (x->depth != y->depth)
        return x->depth < y->depth ? -1 : 1;
    for (int k = 0; k < 3; ++k)
        if (x->q[k] != y->q[k])
            return x->q[k] < y->q[k] ? -1 : 1;
    return 0;
}

static void leafset_free(leafset *ls)
{
    for (size_t i = 0; i < ls->n; ++i)
        free(ls->v[i].list);
    free(ls->v);
    memset(ls, 0, sizeof *ls);
}

/* Number of leaves that differ (cell, count or members); prints the first few. */
static size_t leafsets_diff(leafset *a, leafset *b, const char *what, int step)
{
    qsort(a->v, a->n, sizeof *a->v, cmp_leaf);
    qsort(b->v, b->n, sizeof *b->v, cmp_leaf);
    size_t diff = a->n > b->n ? a->n - b->n : b->n - a->n, printed = 0;
    for (size_t i = 0; i < a->n && i < b->n; ++i) {
        const leaf *x = &a->v[i], *y = &b->v[i];
        if (cmp_leaf(x, y) || x->count != y->count ||
            memcmp(x->list, y->list, x->count * sizeof *x->list)) {
            if (printed++ < 3)
                printf("  step %d %s: leaf %zu: depth %d (%u %u %u) count %zu vs depth %d "
                       "(%u %u %u) count %zu\n", step, what, i, x->depth, x->q[0], x->q[1],
                       x->q[2], x->count, y->depth, y->q[0], y->q[1], y->q[2], y->count);
            diff++;
        }
    }
    if (diff && a->n != b->n)
        printf("  step %d %s: %zu leaves vs %zu\n", step, what, a->n, b->n);
    return diff;
}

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

/* ------------------------------------------------------------------ through the renderer */

/* Slots of the renderer mapped back to the indices handed over. */
static void renderer_leaves(insitu__renderer *ren, leafset *ls, bool gpu, int step)
{
    size_t ns = 0;
    const uint32_t *slots = insitu__renderer_slots(ren, &ns);
    CHECK(slots != NULL);
    ls->map = slots;
    if (!gpu) {
        insitu__octree_for_each_leaf(insitu__renderer_octree(ren), collect, ls);
        return;
    }
    uint32_t *nodes = NULL, *entries = NULL;
    size_t nw = 0, ne = 0;
    insitu__msg m = {{0}};
    CHECK_MSG(insitu__renderer_read_octree(ren, &nodes, &nw, &entries, &ne, &m) == INSITU_OK, "%s", m.text);
    CHECK_MSG(insitu__octree_gpu_for_each_leaf(nodes, nw, entries, ne, collect, ls, &m) == INSITU_OK,
              "step %d: GPU buffers: %s", step, m.text);
    free(nodes);
    free(entries);
}

static void set_particles_ok(insitu__renderer *ren, const insitu__particle_set *ps,
                             const insitu__render_settings *rs, int step)
{
    insitu__msg m = {{0}};
    insitu_result r = insitu__renderer_set_particles(ren, ps, rs, &m);
    CHECK_MSG(r == INSITU_OK, "step %d: %s", step, m.text);
}

/* 250 steps with ids and reordering through insitu__renderer_set_particles: the renderer's
 * tree, and the node and entry buffers read back from GL, hold the leaves of a fresh build
 * from the particles in the order handed over. */
static void gpu_matches_rebuild(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__renderer_set_update_policy(ren, INSITU__POLICY_UPDATE);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    rs.leaf_threshold = 6;
    rs.max_depth = 9;
    rng_s = 0x6E0ULL;
    plist p;
    pl_init(&p, 3000);
    insitu__particle_set ps;
    size_t acts[ACT_COUNT] = {0}, kinds[3] = {0}, moved = 0, bytes_inc = 0, bytes_full = 0;
    for (int step = 0; step < 250; ++step) {
        if (step > 0)
            pl_step(&p, true, acts);
        pl_set(&p, &ps, true);
        set_particles_ok(ren, &ps, &rs, step);
        insitu__particle_update u;
        insitu__renderer_last_update(ren, &u);
        kinds[u.kind]++;
        if (u.kind == INSITU__UPDATE_INCREMENTAL) {
            moved += u.moved;
            bytes_inc += u.bytes;
        } else if (u.kind == INSITU__UPDATE_REBUILD) {
            bytes_full += u.bytes;
        }
        insitu__octree *fresh = NULL;
        insitu__msg m = {{0}};
        CHECK(insitu__octree_build(&ps, rs.leaf_threshold, rs.max_depth, &fresh, &m) == INSITU_OK);
        leafset f = {0}, a = {0}, g = {0};
        insitu__octree_for_each_leaf(fresh, collect, &f);
        renderer_leaves(ren, &a, false, step);
        renderer_leaves(ren, &g, true, step);
        CHECK_EQ_INT(leafsets_diff(&a, &f, "renderer tree vs fresh", step), 0);
        CHECK_EQ_INT(leafsets_diff(&g, &f, "GL buffers vs fresh", step), 0);
        leafset_free(&f);
        leafset_free(&a);
        leafset_free(&g);
        insitu__octree_free(&fresh);
        if (check_failures > 20)
            break;
    }
    printf("250 steps with ids: %zu incremental, %zu rebuilt, %zu unchanged; %zu particles moved "
           "across leaves; %.1f KB per incremental step, %.1f KB per rebuild\n  actions:",
           kinds[INSITU__UPDATE_INCREMENTAL], kinds[INSITU__UPDATE_REBUILD], kinds[INSITU__UPDATE_NONE],
           moved, kinds[1] ? bytes_inc / 1024.0 / (double)kinds[1] : 0.0,
           kinds[2] ? bytes_full / 1024.0 / (double)kinds[2] : 0.0);
    for (int a = 0; a < ACT_COUNT; ++a)
        printf(" %s %zu%s", act_names[a], acts[a], a + 1 < ACT_COUNT ? "," : "\n");
    CHECK(kinds[INSITU__UPDATE_INCREMENTAL] >= 100);
    pl_free(&p);
    su_done(&ren);
}

/* Leaves as they are stored, lists in their stored order (collect sorts them). */
static void collect_raw(void *user, const insitu__octree_leaf *l)
{
    leafset *ls = user;
    collect(user, l);
    memcpy(ls->v[ls->n - 1].list, l->particles, l->count * sizeof *l->particles);
}

/* The lists edited in place (holes, octree.c's HOLES) uploaded as changed words: after every
 * step every leaf read back from GL (its holes checked by the decoder: slots in order, the
 * last word a particle, the count right) holds the CPU tree's list, in order, and the sets
 * equal a fresh build's. Births grow lists past their reservation (a relocated list), deaths
 * and jumps shrink them, counts crossing the threshold split and collapse nodes; a second run
 * has leaves of thousands of particles (long shifts and rewrites). */
static void gpu_lists_exact(void)
{
    const int Ts[2] = {6, 6000}, Ds[2] = {9, 2};
    const size_t Ns[2] = {3000, 16000};
    const int steps[2] = {200, 40};
    for (int run = 0; run < 4; ++run) {
        int c = run % 2, holes = run < 2;   /* lists with holes, then dense */
        insitu__renderer *ren = su_renderer();
        insitu__renderer_set_update_policy(ren, INSITU__POLICY_UPDATE);
        insitu__renderer_set_list_holes(ren, holes);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_BALANCED);
        rs.leaf_threshold = Ts[c];
        rs.max_depth = Ds[c];
        rng_s = 0x11E57ULL + (uint64_t)c;
        plist p;
        pl_init(&p, Ns[c]);
        insitu__particle_set ps;
        size_t acts[ACT_COUNT] = {0}, incremental = 0, words = 0, biggest = 0, bytes = 0;
        for (int step = 0; step < steps[c]; ++step) {
            if (step > 0)
                pl_step(&p, false, acts);
            pl_set(&p, &ps, false);
            set_particles_ok(ren, &ps, &rs, step);
            insitu__particle_update u;
            insitu__renderer_last_update(ren, &u);
            incremental += u.kind == INSITU__UPDATE_INCREMENTAL;
            if (u.kind == INSITU__UPDATE_INCREMENTAL)
                bytes += u.bytes;
            leafset cpu = {0}, gpu = {0}, fresh = {0};
            insitu__octree_for_each_leaf(insitu__renderer_octree(ren), collect_raw, &cpu);
            uint32_t *nodes = NULL, *entries = NULL;
            size_t nw = 0, ne = 0;
            insitu__msg m = {{0}};
            CHECK_MSG(insitu__renderer_read_octree(ren, &nodes, &nw, &entries, &ne, &m) == INSITU_OK,
                      "%s", m.text);
            CHECK_MSG(insitu__octree_gpu_for_each_leaf(nodes, nw, entries, ne, collect_raw, &gpu,
                                                       &m) == INSITU_OK, "step %d: %s", step, m.text);
            CHECK_EQ_INT(leafsets_diff(&gpu, &cpu, "GL lists vs CPU lists", step), 0);
            for (size_t i = 0; i < cpu.n; ++i) {
                words += cpu.v[i].count;
                if (cpu.v[i].count > biggest)
                    biggest = cpu.v[i].count;
            }
            insitu__octree *f = NULL;
            CHECK(insitu__octree_build(&ps, rs.leaf_threshold, rs.max_depth, &f, &m) == INSITU_OK);
            insitu__octree_for_each_leaf(f, collect, &fresh);
            cpu.map = NULL;
            leafset sorted = {0};
            insitu__octree_for_each_leaf(insitu__renderer_octree(ren), collect, &sorted);
            CHECK_EQ_INT(leafsets_diff(&sorted, &fresh, "renderer tree vs fresh", step), 0);
            insitu__octree_free(&f);
            free(nodes);
            free(entries);
            leafset_free(&cpu);
            leafset_free(&gpu);
            leafset_free(&fresh);
            leafset_free(&sorted);
            if (check_failures > 20)
                break;
        }
        printf("T %d, max_depth %d, %zu particles, lists %s: %d steps, %zu incremental (%.0f bytes "
               "each), largest leaf %zu, %.0f entries a step\n", Ts[c], Ds[c], Ns[c],
               holes ? "with holes" : "dense", steps[c],
               incremental, incremental ? (double)bytes / (double)incremental : 0.0, biggest,
               (double)words / steps[c]);
        CHECK(incremental >= (size_t)steps[c] / 2);
        pl_free(&p);
        su_done(&ren);
    }
}

/* [render] update_lists: holes and dense pick the kind whatever the device, auto (0) gives
 * the default back (dense on every device), and a change applies from the next
 * step on with the tree kept: the lists edited then are of the new kind, the sets right. */
static void update_lists_setting(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__renderer_set_update_policy(ren, INSITU__POLICY_UPDATE);
    bool own = insitu__renderer_list_holes(ren);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    rs.leaf_threshold = 8;
    rng_s = 0x1157ULL;
    plist p;
    pl_init(&p, 3000);
    insitu__particle_set ps;
    size_t acts[ACT_COUNT] = {0};
    const int want[6] = {2, 2, 1, 1, 0, 2};
    for (int step = 0; step < 6; ++step) {
        if (step > 0)
            pl_step(&p, false, acts);
        pl_set(&p, &ps, false);
        rs.update_lists = want[step];
        set_particles_ok(ren, &ps, &rs, step);
        bool holes = insitu__renderer_list_holes(ren);
        CHECK_MSG(holes == (want[step] == 0 ? own : want[step] == 2), "step %d: update_lists %d, "
                  "holes %d", step, want[step], (int)holes);
        insitu__octree *f = NULL;
        insitu__msg m = {{0}};
        CHECK(insitu__octree_build(&ps, rs.leaf_threshold, rs.max_depth, &f, &m) == INSITU_OK);
        leafset a = {0}, b = {0};
        insitu__octree_for_each_leaf(insitu__renderer_octree(ren), collect, &a);
        insitu__octree_for_each_leaf(f, collect, &b);
        CHECK_EQ_INT(leafsets_diff(&a, &b, "renderer tree vs fresh", step), 0);
        leafset_free(&a);
        leafset_free(&b);
        insitu__octree_free(&f);
    }
    printf("update_lists auto on this device: %s\n", own ? "holes" : "dense");
    pl_free(&p);
    su_done(&ren);
}

/* Matched by index, the coincidence check only looks at the changed particles (render_gl.c,
 * COINCIDENCE, STEP TO STEP): a particle moved exactly onto another (centre and radius) must
 * still be merged (a rebuild of the merged set), and the steps after it go back to updating.
 * Deaths and births around it keep the kept table honest. */
static void coincident_by_index(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__renderer_set_update_policy(ren, INSITU__POLICY_UPDATE);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    rs.leaf_threshold = 8;
    rng_s = 0xC011DEULL;
    plist p;
    pl_init(&p, 2000);
    insitu__particle_set ps;
    size_t acts[ACT_COUNT] = {0}, merged_steps = 0, incremental = 0;
    for (int step = 0; step < 60; ++step) {
        if (step > 0)
            pl_step(&p, false, acts);
        bool make = step % 10 == 5;
        if (make) {   /* particle a onto particle b, exactly */
            size_t a = ui(p.n), b = (a + 1 + ui(p.n - 1)) % p.n;
            memcpy(p.pos + 3 * a, p.pos + 3 * b, 3 * sizeof(double));
            p.radius[a] = p.radius[b];
        }
        pl_set(&p, &ps, false);
        set_particles_ok(ren, &ps, &rs, step);
        insitu__particle_update u;
        insitu__renderer_last_update(ren, &u);
        bool was_merged = u.kind == INSITU__UPDATE_REBUILD && u.why && strstr(u.why, "coincident");
        CHECK_MSG(was_merged == make, "step %d: kind %d (%s)", step, u.kind, u.why ? u.why : "");
        merged_steps += was_merged;
        incremental += u.kind == INSITU__UPDATE_INCREMENTAL;
        if (make) {   /* and apart again (the merged set has no slots: a rebuild, then updates) */
            size_t a = 0;
            for (size_t i = 0; i < p.n; ++i)
                for (size_t j = i + 1; j < p.n && !a; ++j)
                    if (!memcmp(p.pos + 3 * i, p.pos + 3 * j, 3 * sizeof(double)) &&
                        p.radius[i] == p.radius[j])
                        a = j;
            CHECK(a > 0);
            p.pos[3 * a] = fmin(p.pos[3 * a] + 1e-3, 1.0);
        } else if (step > 0) {
            /* The tree equals a fresh build's (slots = indices when nothing was merged). */
            insitu__octree *f = NULL;
            insitu__msg m = {{0}};
            CHECK(insitu__octree_build(&ps, rs.leaf_threshold, rs.max_depth, &f, &m) == INSITU_OK);
            leafset a = {0}, b = {0};
            insitu__octree_for_each_leaf(f, collect, &b);
            renderer_leaves(ren, &a, true, step);
            CHECK_EQ_INT(leafsets_diff(&a, &b, "GL buffers vs fresh", step), 0);
            leafset_free(&a);
            leafset_free(&b);
            insitu__octree_free(&f);
        }
    }
    printf("60 steps by index: %zu merged (coincident), %zu incremental\n", merged_steps, incremental);
    CHECK_EQ_INT(merged_steps, 6);
    CHECK(incremental >= 30);
    pl_free(&p);
    su_done(&ren);
}

/* Ids given twice: a clear error naming the id, nothing uploaded half. */
static void duplicate_ids(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    rng_s = 0xD0BULL;
    plist p;
    pl_init(&p, 500);
    insitu__particle_set ps;
    pl_set(&p, &ps, true);
    set_particles_ok(ren, &ps, &rs, 0);
    p.ids[400] = p.ids[17];
    insitu__msg m = {{0}};
    CHECK(insitu__renderer_set_particles(ren, &ps, &rs, &m) == INSITU_ERR_INVALID_ARGUMENT);
    char want[64];
    snprintf(want, sizeof want, "id %lld is given twice", (long long)p.ids[17]);
    CHECK_MSG(strstr(m.text, want) && strstr(m.text, "17") && strstr(m.text, "400"),
              "message: %s", m.text);
    /* The previous upload is intact and the next good set updates from it. */
    CHECK(insitu__renderer_octree(ren) != NULL);
    p.ids[400] = p.next_id++;
    set_particles_ok(ren, &ps, &rs, 2);
    pl_free(&p);
    su_done(&ren);
}

/* The view of the test clouds (centred at 0.5, 0.5, 0.5) that the frame tests draw, W x H. */
static void cloud_view(int W, int H, insitu__view *v)
{
    insitu__camera cam;
    su_camera(&cam, 1.4, 1.1, 1.7, 0.5, 0.5, 0.5, 40.0, W, H);
    insitu__camera_view(&cam, 0, v);
}

/* 50 incremental steps, then frames; a second renderer given the same particles in the same
 * buffer order builds from scratch and draws the same frames: every float equal. Run matched
 * by index and by id (then the fresh renderer gets the particles in the first one's slot
 * order, which is the order its buffers hold), at leaf thresholds 8 and 64 (leaves with more
 * than the shader's 32-particle local lists: its overflow paths), with dense lists and with
 * holes, each frame in every point mode (project, exact with sort, sample) at the default loop
 * budget and at a small one that cuts rays into many passes: the updated lists' holes must not
 * move where a pass ends. */
static void render_after_updates(void)
{
    insitu__msg m = {{0}};
    const int W = 64, H = 48;
    insitu__view v;
    cloud_view(W, H, &v);
    float *a = calloc((size_t)W * H * 4, sizeof(float)), *b = calloc((size_t)W * H * 4, sizeof(float));
    const int thresholds[2] = {8, 64};
    int multi_pass = 0, frames = 0;
    for (int holes = 0; holes < 2; ++holes)
    for (int ti = 0; ti < 2; ++ti)
    for (int by_id = 0; by_id < 2; ++by_id) {
        insitu__renderer *ren = su_renderer();
        insitu__renderer *fresh = NULL;
        CHECK(insitu__renderer_create(&fresh, &m) == INSITU_OK);
        insitu__renderer_set_update_policy(ren, INSITU__POLICY_UPDATE);
        /* both renderers alike: the setting also sets the loop budget */
        insitu__renderer_set_list_holes(ren, holes);
        insitu__renderer_set_list_holes(fresh, holes);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_BALANCED);
        rs.leaf_threshold = thresholds[ti];
        rng_s = 0x50ULL + (uint64_t)by_id + 2 * (uint64_t)ti;
        plist p;
        pl_init(&p, 4000);
        insitu__particle_set ps;
        size_t acts[ACT_COUNT] = {0}, incremental = 0;
        for (int step = 0; step <= 50; ++step) {
            if (step > 0)
                pl_step(&p, by_id, acts);
            pl_set(&p, &ps, by_id);
            set_particles_ok(ren, &ps, &rs, step);
            insitu__particle_update u;
            insitu__renderer_last_update(ren, &u);
            incremental += u.kind == INSITU__UPDATE_INCREMENTAL;
        }
        /* The same particles in slot order, for the fresh renderer. */
        size_t ns = 0;
        const uint32_t *slots = insitu__renderer_slots(ren, &ns);
        CHECK_EQ_INT(ns, p.n);
        plist q;
        memset(&q, 0, sizeof q);
        pl_reserve(&q, p.n);
        q.n = p.n;
        for (size_t s = 0; s < ns && slots; ++s) {
            size_t i = slots[s];
            memcpy(q.pos + 3 * s, p.pos + 3 * i, 3 * sizeof(double));
            memcpy(q.rgb + 3 * s, p.rgb + 3 * i, 3 * sizeof(double));
            q.radius[s] = p.radius[i];
            q.sigma[s] = p.sigma[i];
        }
        insitu__particle_set qs;
        pl_set(&q, &qs, false);
        set_particles_ok(fresh, &qs, &rs, -1);
        insitu__particle_update u;
        insitu__renderer_last_update(fresh, &u);
        CHECK_EQ_INT(u.kind, INSITU__UPDATE_REBUILD);
        static const char *const modes[3] = {"project", "exact+sort", "sample"};
        for (int mode = 0; mode < 3; ++mode)
        for (int small = 0; small < 2; ++small) {
            insitu__render_settings ds;
            su_settings(&ds, mode == 1 ? INSITU__QUALITY_HIGH : INSITU__QUALITY_BALANCED);
            ds.leaf_threshold = rs.leaf_threshold;
            if (mode == 2)
                ds.point_mode = INSITU__POINTS_SAMPLE;
            /* the small budget: above the project walk's reserve (~900) and a leaf's gather */
            int budget = small ? 1100 : 0;
            if (small) {
                insitu__renderer_set_budget(ren, budget);
                insitu__renderer_set_budget(fresh, budget);
            } else {   /* the default budget of the list setting */
                insitu__renderer_set_list_holes(ren, holes);
                insitu__renderer_set_list_holes(fresh, holes);
            }
            insitu__frame fa = {W, H, a, NULL, NULL, NULL}, fb = {W, H, b, NULL, NULL, NULL};
            CHECK_MSG(insitu__renderer_draw(ren, &v, &ds, 0, &fa, &m) == INSITU_OK, "%s", m.text);
            int passes = insitu__renderer_last_passes(ren);
            CHECK_MSG(insitu__renderer_draw(fresh, &v, &ds, 0, &fb, &m) == INSITU_OK, "%s", m.text);
            CHECK_EQ_INT(insitu__renderer_last_passes(fresh), passes);
            size_t differ = 0, lit = 0;
            double maxd = 0;
            for (size_t i = 0; i < (size_t)W * H * 4; ++i) {
                if (memcmp(&a[i], &b[i], sizeof(float)) != 0)
                    differ++;
                maxd = fmax(maxd, fabs((double)a[i] - (double)b[i]));
                lit += i % 4 == 3 && a[i] > 0.01f;
            }
            printf("lists %s, T %d, %s: 50 steps (%zu incremental); %s, budget %s: %d passes, "
                   "%zu of %d pixels lit; %zu of %d floats differ from the fresh build's frame "
                   "(max |diff| %g); want 0\n", holes ? "with holes" : "dense", rs.leaf_threshold,
                   by_id ? "matched by id" : "matched by index", incremental,
                   modes[mode], small ? "1100" : "default", passes, lit, W * H, differ,
                   W * H * 4, maxd);
            CHECK_EQ_INT(differ, 0);
            CHECK(lit > (size_t)(W * H) / 10);
            multi_pass += passes > 1;
            frames++;
        }
        CHECK(incremental >= 25);
        pl_free(&p);
        pl_free(&q);
        insitu__renderer_destroy(&fresh);
        su_done(&ren);
    }
    CHECK(multi_pass >= frames / 2);   /* the small budget did cut the rays */
    (void)su_grid;   /* scene_util.h helpers this program does not need */
    (void)su_transfer;
    (void)su_compare;
    free(a);
    free(b);
}


/* Lists in another order render the same frame, bit for bit, in the same passes (the shader's
 * ORDER-FREE LISTS: an update's dense edits leave a list in any order). Three scenes: a cloud
 * (leaves of tens of particles, a few hits a leaf), one leaf of 198 particles many on a ray
 * (the project walk's overflow heap, the exact and sample gathers' streamed overflow) with 48
 * of them at one centre (more than the local list projected at one point: c_merge_at), and a
 * dense cloud in big leaves, and one leaf of 1100 particles (the project walk's heap pass
 * alone); every point mode, sort on and off, the default budget and a small one (more passes,
 * a pass ending at a leaf whose cost depends on what it holds). */
static void render_shuffled_lists(void)
{
    insitu__msg m = {{0}};
    const int W = 48, H = 40;
    float *a = calloc((size_t)W * H * 4, sizeof(float)), *b = calloc((size_t)W * H * 4, sizeof(float));
    int frames = 0, multi_pass = 0;
    for (int scene = 0; scene < 4; ++scene) {
        insitu__renderer *ren = su_renderer();
        insitu__view v;
        if (scene == 1 || scene == 3) {
            insitu__camera cam;
            su_camera(&cam, 0.5, 0.5, 40.0, 0.5, 0.5, 0.5, 0.75, W, H);
            insitu__camera_view(&cam, 0, &v);
        } else {
            cloud_view(W, H, &v);
        }
        plist p;
        rng_s = 0x5u + (uint64_t)scene;
        pl_init(&p, scene == 0 ? 4000 : scene == 2 ? 3000 : 0);
        if (scene == 1) {   /* test_particles' list_overflow scene */
            for (int i = 0; i < 198; ++i) {
                pl_add(&p);
                double *q = p.pos + 3 * (p.n - 1);
                if (i < 150) {
                    q[0] = 0.5 + 0.01 * sin((double)i);
                    q[1] = 0.5 + 0.01 * cos((double)i);
                    q[2] = 0.2 + 0.6 * i / 150.0;
                    p.radius[p.n - 1] = 0.15;
                } else {
                    q[0] = q[1] = 0.5;
                    q[2] = 0.45;
                    p.radius[p.n - 1] = 0.05 + 0.002 * (i - 150);
                }
                p.sigma[p.n - 1] = 1.0;
            }
        }
        if (scene == 2)
            for (size_t i = 0; i < p.n; ++i)
                p.radius[i] *= 3;
        if (scene == 3)   /* one leaf of 1100 (over the walk's BIG_LEAF: the heap pass alone) */
            for (int i = 0; i < 1100; ++i) {
                pl_add(&p);
                double *q = p.pos + 3 * (p.n - 1);
                q[0] = 0.5 + 0.12 * sin(0.7 * i);
                q[1] = 0.5 + 0.12 * cos(1.3 * i);
                q[2] = 0.1 + 0.8 * i / 1100.0;
                p.radius[p.n - 1] = 0.06;
                p.sigma[p.n - 1] = 0.5;
            }
        insitu__particle_set ps;
        pl_set(&p, &ps, false);
        for (int mode = 0; mode < 3; ++mode)
        for (int sort = 0; sort < 2; ++sort)
        for (int small = 0; small < 2; ++small) {
            if (scene == 3 && mode != 1)
                continue;   /* (exact and sample stream such a leaf each step: 60 passes) */
            insitu__render_settings rs;
            su_settings(&rs, INSITU__QUALITY_HIGH);
            rs.point_mode = mode == 0 ? INSITU__POINTS_EXACT : mode == 1 ? INSITU__POINTS_PROJECT
                                                                         : INSITU__POINTS_SAMPLE;
            rs.sort = sort;
            rs.leaf_threshold = scene == 1 || scene == 3 ? 100000 : scene == 0 ? 16 : 64;
            set_particles_ok(ren, &ps, &rs, -1);
            /* small: a few leaves a pass (scene 2's biggest leaf gathers ~1000 particles, scene
             * 1's walk takes its leaf twice: the scan that overflows, the heap) */
            int budget = scene == 3 ? 3000 : scene == 2 ? 2400 : scene == 1 ? 1500 : 1200;
            if (small)
                insitu__renderer_set_budget(ren, budget);
            else
                insitu__renderer_set_list_holes(ren, 0);   /* its default budget */
            insitu__frame fa = {W, H, a, NULL, NULL, NULL}, fb = {W, H, b, NULL, NULL, NULL};
            CHECK_MSG(insitu__renderer_draw(ren, &v, &rs, 0, &fa, &m) == INSITU_OK, "%s", m.text);
            int passes = insitu__renderer_last_passes(ren);
            size_t lit = 0, worst = 0;
            for (size_t i = 3; i < (size_t)W * H * 4; i += 4)
                lit += a[i] > 0.01f;
            for (int shuffle = 1; shuffle <= 2; ++shuffle) {
                CHECK_MSG(insitu__renderer_shuffle_lists(ren, 0x9E3779B97F4A7C15ULL * (uint64_t)shuffle
                                                         + (uint64_t)mode, &m) == INSITU_OK, "%s", m.text);
                CHECK_MSG(insitu__renderer_draw(ren, &v, &rs, 0, &fb, &m) == INSITU_OK, "%s", m.text);
                CHECK_EQ_INT(insitu__renderer_last_passes(ren), passes);
                size_t differ = 0;
                for (size_t i = 0; i < (size_t)W * H * 4; ++i)
                    differ += memcmp(&a[i], &b[i], sizeof(float)) != 0;
                if (differ > worst)
                    worst = differ;
            }
            printf("scene %d, %s, sort %s, budget %s: %d passes, %zu of %d pixels lit; after two "
                   "shuffles of every list, at most %zu of %d floats differ (want 0)\n", scene,
                   mode == 0 ? "exact" : mode == 1 ? "project" : "sample", sort ? "on" : "off",
                   small ? (scene == 3 ? "3000" : scene == 2 ? "2400" : scene == 1 ? "1500" : "1200")
                         : "default", passes, lit, W * H, worst,
                   W * H * 4);
            CHECK_EQ_INT(worst, 0);
            CHECK(lit > (size_t)(W * H) / 20);
            frames++;
            multi_pass += passes > 1;
        }
        pl_free(&p);
        su_done(&ren);
    }
    CHECK(multi_pass >= frames / 3);
    free(a);
    free(b);
}

/* ------------------------------------------------------------------ leaf_threshold = auto */

/* The bytes a fresh build at threshold T takes on the GPU (tree and 24 bytes of points a
 * particle), from the octree alone. */
/* A renderer's particle buffers for a fresh build at T: with the slack (flags), the node and
 * entry buffers get their room too. */
static size_t bytes_at_flags(const insitu__particle_set *ps, int T, unsigned flags)
{
    insitu__octree *t = NULL;
    insitu__msg m = {{0}};
    CHECK_MSG(insitu__octree_build_flags(ps, T, 16, 1, flags, &t, &m) == INSITU_OK, "%s", m.text);
    size_t nw = 0, ew = 0;
    insitu__octree_gpu_sizes(t, &nw, &ew);
    insitu__octree_free(&t);
    size_t room = flags ? insitu__update_room(4 * nw) + insitu__update_room(4 * ew) : 0;
    return 4 * (nw + ew) + room + 24 * ps->count;
}

static size_t bytes_at(const insitu__particle_set *ps, int T)
{
    return bytes_at_flags(ps, T, 0);
}

/* The presets' leaf_threshold = auto through the renderer: the pick is the smallest of 8,
 * 16, 32, 64 within max(particle_memory * n, 4 MiB) (64 if none), it is kept while the steps
 * update the tree, and picked again when the count has changed 2x. */
static void auto_threshold(void)
{
    insitu__renderer *ren = su_renderer();
    /* the pick kept over updates is the point here, not the update/rebuild choice */
    insitu__renderer_set_update_policy(ren, INSITU__POLICY_UPDATE);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    CHECK_EQ_INT(rs.leaf_threshold, 0);
    static const int cand[4] = {8, 16, 32, 64};
    rng_s = 0xA070ULL;
    for (int sc = 0; sc < 2; ++sc) {
        /* few particles (a small tree: 8 fits the 4 MiB floor), then many in dense blobs
         * (where 8 and 16 take more than 64 bytes a particle and 32 fits) */
        plist p;
        pl_init(&p, sc == 0 ? 3000 : 90000);
        insitu__particle_set ps;
        pl_set(&p, &ps, false);
        set_particles_ok(ren, &ps, &rs, 0);
        insitu__particle_update u;
        insitu__renderer_last_update(ren, &u);
        double budget = fmax(64.0 * (double)p.n, 4194304.0);
        CHECK(u.threshold_picked);
        CHECK_EQ_INT(u.memory_budget, (size_t)budget);
        int k = 0;
        while (k < 3 && cand[k] != u.leaf_threshold)
            k++;
        size_t mine = bytes_at(&ps, u.leaf_threshold), below = k > 0 ? bytes_at(&ps, cand[k - 1]) : 0;
        printf("%zu particles: auto picked %d: %zu bytes (%.1f a particle), %s %zu; budget %.0f\n",
               p.n, u.leaf_threshold, mine, (double)mine / (double)p.n,
               k > 0 ? "the next smaller threshold" : "smallest candidate", below, budget);
        CHECK(u.leaf_threshold == cand[k]);
        /* the pick is made on the packed tree; a renderer that updates gives it the slack
         * (and its buffers their room) on top; the point buffers, made anew for more
         * particles than they held (the second scene), get an eighth more (render_gl.c,
         * GROWN BUFFERS) */
        size_t with = bytes_at_flags(&ps, u.leaf_threshold, INSITU__BUILD_SLACK);
        size_t grown = sc == 1 ? (16 * p.n) / 8 + (8 * p.n) / 8 : 0;
        CHECK(insitu__octree_slack(insitu__renderer_octree(ren)));
        CHECK_EQ_INT(insitu__renderer_particle_bytes(ren), with + grown);
        CHECK(with > mine && with < mine + mine / 5 + 2 * insitu__update_room(0));
        CHECK(mine <= budget || u.leaf_threshold == 64);
        CHECK(k == 0 || below > budget);
        CHECK_EQ_INT(u.leaf_threshold, sc == 0 ? 8 : 32);   /* the scenes were made for it */
        /* steps of small moves: updated, the pick kept */
        int incremental = 0;
        for (int step = 1; step <= 3; ++step) {
            for (size_t j = 0; j < p.n / 100; ++j) {
                size_t i = ui(p.n);
                p.pos[3 * i] = fmin(fmax(p.pos[3 * i] + 0.002 * nr(), 0.0), 1.0);
            }
            set_particles_ok(ren, &ps, &rs, step);
            insitu__renderer_last_update(ren, &u);
            CHECK(!u.threshold_picked);
            CHECK_EQ_INT(u.leaf_threshold, sc == 0 ? 8 : 32);
            if (u.kind != INSITU__UPDATE_INCREMENTAL)
                printf("  step %d: %s (%s)\n", step,
                       u.kind == INSITU__UPDATE_REBUILD ? "rebuilt" : "not updated", u.why);
            incremental += u.kind == INSITU__UPDATE_INCREMENTAL;
        }
        CHECK_EQ_INT(incremental, 3);
        /* 2.2x the count: picked again (the first scene at 6,600 still picks 8) */
        size_t n0 = p.n;
        while (p.n < n0 * 22 / 10)
            pl_add(&p);
        pl_set(&p, &ps, false);
        set_particles_ok(ren, &ps, &rs, 4);
        insitu__renderer_last_update(ren, &u);
        CHECK(u.threshold_picked);
        CHECK_EQ_INT(u.kind, INSITU__UPDATE_REBUILD);
        pl_free(&p);
    }
    /* an explicit threshold is used as it is */
    plist p;
    pl_init(&p, 2000);
    insitu__particle_set ps;
    pl_set(&p, &ps, false);
    rs.leaf_threshold = 24;
    set_particles_ok(ren, &ps, &rs, 0);
    insitu__particle_update u;
    insitu__renderer_last_update(ren, &u);
    CHECK(!u.threshold_picked);
    CHECK_EQ_INT(u.leaf_threshold, 24);
    pl_free(&p);
    su_done(&ren);
}


/* The update/rebuild choice cannot get stuck on a stale estimate: it is refreshed only by
 * updates, so after 16 steps in a row rebuilt because the estimate said so the next one
 * updates and measures again; a re-measured update that loses doubles the wait, and none is
 * made while the estimate is over 8 rebuilds. Every particle moves each step (an update
 * estimated dearer than a rebuild); whatever the timings, in 61 steps a run of such rebuilds
 * goes past 31 (16, then 32 if the first probe lost) only while the estimate is over 8
 * rebuilds, and some step re-measured unless it always was. */
static void estimate_reprobe(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    rng_s = 0xE57ULL;
    plist p;
    pl_init(&p, 3000);
    insitu__particle_set ps;
    pl_set(&p, &ps, false);
    int run = 0, longest = 0, remeasured = 0, by_estimate = 0, unjustified = 0, over8 = 0;
    for (int step = 0; step <= 60; ++step) {
        for (size_t i = 0; step > 0 && i < p.n; ++i)
            p.pos[3 * i + 1] = fmin(fmax(p.pos[3 * i + 1] + 0.001 * nr(), 0.0), 1.0);
        set_particles_ok(ren, &ps, &rs, step);
        insitu__particle_update u;
        insitu__renderer_last_update(ren, &u);
        bool est = u.kind == INSITU__UPDATE_REBUILD && u.why && strstr(u.why, "estimated cheaper to rebuild");
        remeasured += u.why && strstr(u.why, "re-measured") != NULL;
        by_estimate += est;
        run = est ? run + 1 : 0;
        if (run > longest)
            longest = run;
        bool far = u.est_update_ms > 8.0 * u.est_rebuild_ms;
        over8 += est && far;
        unjustified += est && run > 31 && !far;
    }
    printf("61 steps, every particle moved: %d rebuilt by the estimate (%d of them estimated at "
           "over 8 rebuilds), longest run %d, %d re-measured by an update\n", by_estimate, over8,
           longest, remeasured);
    CHECK_EQ_INT(unjustified, 0);
    CHECK(by_estimate < 15 || remeasured >= 1 || over8 == by_estimate);
    pl_free(&p);
    su_done(&ren);
}

/* ------------------------------------------------------------------ the step's log line */

typedef struct logs {
    char lines[8][2048];
    int n;
} logs;

static void log_fn(void *user, insitu_log_level level, const char *msg)
{
    logs *l = user;
    if (level == INSITU_LOG_INFO && strncmp(msg, "step ", 5) == 0 && l->n < 8)
        snprintf(l->lines[l->n++], sizeof l->lines[0], "%s", msg);
}

/* Through the public API: each step logs the update kind, the particles moved, its ms and
 * bytes, and the render and write ms. First step: a rebuild; a step moving a few particles:
 * incremental; the same particles again: none; all of them nudged: a rebuild, chosen from
 * the running cost estimates. */
static void step_log_line_with(int holes);

static void step_log_line(void)
{
    /* dense lists, then holes: the incremental step's line says which */
    for (int holes = 0; holes < 2; ++holes)
        step_log_line_with(holes);
}

/* A context writing 24x16 frames into INSITU_TEST_TMP/sub, its lists `lists`, its log to fn
 * (user); NULL when it cannot be made (a failed check). */
static insitu_context *log_context(const char *sub, const char *lists, insitu_log_fn fn, void *user)
{
    char dir[600], text[2048];
    snprintf(dir, sizeof dir, "%s/%s", INSITU_TEST_TMP, sub);
    snprintf(text, sizeof text,
             "[output]\ndirectory = %s\npattern = {camera}_{step}.exr\n"
             "[camera main]\nposition = 1.5, 1.2, 2.5\nlook_at = 0.5, 0.5, 0.5\nwidth = 24\nheight = 16\n"
             "[particles]\nsigma = 30\n[render]\nupdate_lists = %s\n", dir, lists);
    insitu_desc d = {0};
    d.params_text = text;
    d.log = fn;
    d.log_user = user;
    insitu_context *ctx = NULL;
    CHECK_MSG(insitu_create(&d, &ctx) == INSITU_OK, "%s", insitu_last_error(NULL));
    return ctx;
}

/* The plist's centres and radii (float64) as the public API's particles. */
static insitu_particles api_particles(const plist *p)
{
    insitu_particles ip = {0};
    ip.count = p->n;
    ip.position_dtype = INSITU_FLOAT64;
    ip.xyz = p->pos;
    ip.radius_dtype = INSITU_FLOAT64;
    ip.radius = p->radius;
    return ip;
}

static void step_log_line_with(int holes)
{
    logs l;
    memset(&l, 0, sizeof l);
    /* (the root box cannot change in step 3: the nudge is far below its 1/32 snap) */
    insitu_context *ctx = log_context("octree_update_log", holes ? "holes" : "dense", log_fn, &l);
    if (!ctx)
        return;
    rng_s = 0x106ULL;
    plist p;
    pl_init(&p, 2000);
    insitu_particles ip = api_particles(&p);
    ip.ids = p.ids;
    for (int step = 0; step < 4; ++step) {
        if (step == 1)
            for (int j = 0; j < 10; ++j)
                pl_place(&p, (size_t)j * 97);
        if (step == 3)   /* every centre nudged: an update would walk them all */
            for (size_t i = 0; i < p.n; ++i)
                p.pos[3 * i] += 1e-6;
        CHECK_EQ_INT(insitu_set_particles(ctx, &ip), INSITU_OK);
        CHECK_MSG(insitu_step(ctx, step, step) == INSITU_OK, "%s", insitu_last_error(ctx));
    }
    CHECK_EQ_INT(l.n, 4);
    for (int i = 0; i < l.n; ++i)
        printf("  log: %s\n", l.lines[i]);
    CHECK(strstr(l.lines[0], "octree rebuild (first set)") != NULL);
    CHECK(strstr(l.lines[1], "octree incremental") != NULL);
    CHECK(strstr(l.lines[1], "moved across leaves") != NULL);
    CHECK((strstr(l.lines[1], "; lists with holes)") != NULL) == (holes != 0));
    CHECK(strstr(l.lines[2], "octree none") != NULL && strstr(l.lines[2], " 0 bytes uploaded"));
    /* The measured costs (an update walks each changed particle twice; a rebuild visits each
     * once per level) make the choice for the step that changed all of them. */
    CHECK_MSG(strstr(l.lines[3], "octree rebuild (estimated cheaper to rebuild)") != NULL,
              "%s", l.lines[3]);
    for (int i = 0; i < l.n; ++i)
        CHECK(strstr(l.lines[i], " ms, ") && strstr(l.lines[i], "bytes uploaded") &&
              strstr(l.lines[i], "render ") && strstr(l.lines[i], "write "));
    insitu_destroy(&ctx);
    pl_free(&p);
}

/* prev = p's positions and radii (what an update is given as the previous step). */
static void pl_keep(plist *prev, const plist *p)
{
    pl_reserve(prev, p->n);
    prev->n = p->n;
    memcpy(prev->pos, p->pos, 3 * p->n * sizeof(double));
    memcpy(prev->radius, p->radius, p->n * sizeof(double));
}

/* 8 particles at the corners, bigger than any pl_add makes: while they stay and the others
 * stay in the unit box, the spheres' box (and so the root box) stays. */
static void pl_corners(plist *p)
{
    for (int c = 0; c < 8; ++c) {
        pl_add(p);
        for (int k = 0; k < 3; ++k)
            p->pos[3 * (p->n - 1) + k] = (c >> k) & 1;
        p->radius[p->n - 1] = 0.03;
    }
}

/* The bench's step: k random particles of the first `movable` moved to where another of them
 * is, plus a jitter of 0.01, within the unit box. */
static void pl_move_to_others(plist *p, size_t k, size_t movable)
{
    for (size_t j = 0; j < k; ++j) {
        size_t i = ui(movable), o = ui(movable);
        for (int c = 0; c < 3; ++c)
            p->pos[3 * i + c] = fmin(fmax(p->pos[3 * o + c] + 0.01 * (ur() - 0.5), 0.0), 1.0);
    }
}

/* Leaves of t against a fresh 1-thread build of ps at T (max_depth 16): the differences. */
static size_t diff_fresh(const insitu__octree *t, const insitu__particle_set *ps, int T,
                         const char *what, int step)
{
    insitu__octree *fresh = NULL;
    insitu__msg m = {{0}};
    CHECK_MSG(insitu__octree_build(ps, T, 16, &fresh, &m) == INSITU_OK, "%s", m.text);
    leafset a = {0}, b = {0};
    insitu__octree_for_each_leaf(t, collect, &a);
    insitu__octree_for_each_leaf(fresh, collect, &b);
    size_t diff = leafsets_diff(&a, &b, what, step);
    leafset_free(&a);
    leafset_free(&b);
    insitu__octree_free(&fresh);
    return diff;
}

/* LEAF SLACK: the first update after a build, 1% of the particles moved to where others are
 * (the bench's steps), edits the lists in place. Directly on the octree, with holes and
 * dense: from a build with the slack the entry words grow by under 3% (measured 0.5: the few
 * lists that outgrew their room, moved, and 3 splits), and the lists are a fresh build's; from
 * one without they grow by over a tenth (measured 14 and 34%, most lists moved even with
 * REUSE: what the slack is for, and what shows this scene exercises it). Then through a
 * renderer pinned to updates: its particle buffers keep their size over the first updates (no
 * buffer regrown). */
static void first_update_in_place(void)
{
    for (int run = 0; run < 4; ++run) {
        bool holes = run < 2, slack = run % 2 == 0;
        rng_s = 0x51ACCULL;
        plist p;
        pl_init(&p, 20000);
        plist prev;
        memset(&prev, 0, sizeof prev);
        insitu__particle_set ps, pp;
        pl_set(&p, &ps, false);
        insitu__octree *t = NULL;
        insitu__msg m = {{0}};
        CHECK_MSG(insitu__octree_build_flags(&ps, 16, 16, 1, slack ? INSITU__BUILD_SLACK : 0, &t,
                                             &m) == INSITU_OK, "%s", m.text);
        if (!t)
            return;
        insitu__octree_set_holes(t, holes);
        size_t nw0, ew0;
        insitu__octree_gpu_sizes(t, &nw0, &ew0);
        pl_keep(&prev, &p);
        pl_move_to_others(&p, p.n / 100, p.n);
        pl_set(&prev, &pp, false);
        pl_set(&p, &ps, false);
        insitu__octree_delta d;
        CHECK_MSG(insitu__octree_update(t, &pp, &ps, &d, &m) == INSITU_OK, "%s", m.text);
        CHECK(d.updated);
        size_t nw1, ew1;
        insitu__octree_gpu_sizes(t, &nw1, &ew1);
        double growth = (double)ew1 / (double)ew0 - 1.0;
        printf("%s, %s: entry words %zu -> %zu (%+.2f%%), node words %zu -> %zu after the "
               "first update\n", holes ? "holes" : "dense", slack ? "slack" : "no slack", ew0,
               ew1, 100.0 * growth, nw0, nw1);
        if (slack)
            CHECK_MSG(growth < 0.03, "grew %.4f", growth);
        else
            CHECK_MSG(growth > 0.10, "grew %.4f", growth);
        CHECK_EQ_INT(diff_fresh(t, &ps, 16, "updated vs fresh", 1), 0);
        insitu__octree_free(&t);
        pl_free(&p);
        pl_free(&prev);
    }
    for (int holes = 0; holes < 2; ++holes) {
        insitu__renderer *ren = su_renderer();
        insitu__renderer_set_update_policy(ren, INSITU__POLICY_UPDATE);
        insitu__renderer_set_list_holes(ren, holes);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_BALANCED);
        rs.leaf_threshold = 16;
        rng_s = 0x51ACDULL;
        plist p;
        pl_init(&p, 20000);
        insitu__particle_set ps;
        pl_set(&p, &ps, false);
        set_particles_ok(ren, &ps, &rs, 0);
        CHECK(insitu__octree_slack(insitu__renderer_octree(ren)));
        size_t bytes0 = insitu__renderer_particle_bytes(ren);
        for (int step = 1; step <= 3; ++step) {
            pl_move_to_others(&p, p.n / 100, p.n);
            set_particles_ok(ren, &ps, &rs, step);
            insitu__particle_update u;
            insitu__renderer_last_update(ren, &u);
            CHECK_EQ_INT(u.kind, INSITU__UPDATE_INCREMENTAL);
            CHECK_EQ_INT(insitu__renderer_particle_bytes(ren), bytes0);
        }
        pl_free(&p);
        su_done(&ren);
    }
    /* pinned to rebuilds: no slack, no room */
    insitu__renderer *ren = su_renderer();
    insitu__renderer_set_update_policy(ren, INSITU__POLICY_REBUILD);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    rs.leaf_threshold = 16;
    plist p;
    pl_init(&p, 5000);
    insitu__particle_set ps;
    pl_set(&p, &ps, false);
    set_particles_ok(ren, &ps, &rs, 0);
    CHECK(!insitu__octree_slack(insitu__renderer_octree(ren)));
    CHECK_EQ_INT(insitu__renderer_particle_bytes(ren), bytes_at(&ps, 16));
    pl_free(&p);
    su_done(&ren);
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

/* find_changes on the tree's threads (insitu__renderer_set_find_min(1): from one slot on) gives
 * what the scan on one thread gives: the same kind of update, counts and bytes, the same GPU
 * tree and the same frame, step by step through moves, jumps, births, deaths, radius and
 * colour changes matched by index; once more with no thread allowed to start. */
static void find_threads_same(void)
{
    const int W = 48, H = 36;
    insitu__view v;
    cloud_view(W, H, &v);
    float *fa = calloc((size_t)W * H * 4, sizeof(float)), *fb = calloc((size_t)W * H * 4, sizeof(float));
    for (int run = 0; run < 2; ++run) {
        insitu__octree_set_thread_limit(run == 1 ? 0 : 64);
        insitu__renderer *a = su_renderer(), *b = NULL;   /* (one GL context for both) */
        insitu__msg mc = {{0}};
        CHECK_MSG(insitu__renderer_create(&b, &mc) == INSITU_OK, "%s", mc.text);
        insitu__renderer_set_update_policy(a, INSITU__POLICY_UPDATE);
        insitu__renderer_set_update_policy(b, INSITU__POLICY_UPDATE);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_BALANCED);
        rs.leaf_threshold = 16;
        rs.build_threads = 2;
        rng_s = 0xF1D5ULL + (uint64_t)run;
        plist p;
        pl_init(&p, 6000);
        insitu__particle_set ps;
        size_t acts[ACT_COUNT] = {0}, incremental = 0, differ = 0;
        for (int step = 0; step < 30; ++step) {
            if (step > 0)
                pl_step(&p, false, acts);
            pl_set(&p, &ps, false);
            insitu__renderer_set_find_min(1);
            set_particles_ok(a, &ps, &rs, step);
            insitu__renderer_set_find_min(0);
            set_particles_ok(b, &ps, &rs, step);
            insitu__particle_update ua, ub;
            insitu__renderer_last_update(a, &ua);
            insitu__renderer_last_update(b, &ub);
            CHECK_EQ_INT(ua.kind, ub.kind);
            CHECK_EQ_INT(ua.changed, ub.changed);
            CHECK_EQ_INT(ua.moved, ub.moved);
            CHECK_EQ_INT(ua.bytes, ub.bytes);
            incremental += ua.kind == INSITU__UPDATE_INCREMENTAL;
            leafset la = {0}, lb = {0};
            renderer_leaves(a, &la, true, step);
            renderer_leaves(b, &lb, true, step);
            CHECK_EQ_INT(leafsets_diff(&la, &lb, "threaded scan vs one thread", step), 0);
            leafset_free(&la);
            leafset_free(&lb);
            insitu__msg m = {{0}};
            insitu__frame xa = {W, H, fa, NULL, NULL, NULL}, xb = {W, H, fb, NULL, NULL, NULL};
            CHECK_MSG(insitu__renderer_draw(a, &v, &rs, 0, &xa, &m) == INSITU_OK, "%s", m.text);
            CHECK_MSG(insitu__renderer_draw(b, &v, &rs, 0, &xb, &m) == INSITU_OK, "%s", m.text);
            for (size_t i = 0; i < (size_t)W * H * 4; ++i)
                differ += memcmp(&fa[i], &fb[i], sizeof(float)) != 0;
        }
        printf("%s: 30 steps, %zu incremental (%zu colour changes, %zu births, %zu deaths); %zu "
               "floats of the frames differ (want 0)\n", run ? "no thread started" : "threads",
               incremental, acts[ACT_COLOUR], acts[ACT_BIRTH], acts[ACT_DEATH], differ);
        CHECK_EQ_INT(differ, 0);
        CHECK(incremental >= 15);
        pl_free(&p);
        insitu__renderer_destroy(&b);
        su_done(&a);
    }
    insitu__renderer_set_find_min(0);
    insitu__octree_set_thread_limit(64);
    free(fa);
    free(fb);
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

/* A rebuild's point words (render_gl.c, REBUILT POINTS), written through the buffers'
 * mappings on the tree's threads and, on the other renderer, through memory of its own and a
 * copy: read back from GL, both equal, word for word, the words the point layout defines,
 * computed here (centre and radius relative to the root cube in float, rgb as 10-bit unorms
 * rounded to nearest, sigma scaled by the root size). Counts of 1, a few, across a piece
 * (65,536) and three pieces; growing (the buffers made anew) and shrinking (kept); some rgb out
 * of [0, 1] and a NaN (clamped, 0). */
static void rebuilt_points_exact(void)
{
    insitu__msg m = {{0}};
    insitu__renderer *ren[2] = {su_renderer(), NULL};
    CHECK(insitu__renderer_create(&ren[1], &m) == INSITU_OK);
    insitu__renderer_set_copy_points(ren[1], true);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    rs.leaf_threshold = 64;
    rng_s = 0x9017ULL;
    const size_t counts[6] = {1, 7, 70000, 150001, 40000, 65536};
    long bad_words = 0, checked = 0;
    for (int c = 0; c < 6; ++c) {
        plist p;
        pl_init(&p, counts[c]);
        if (p.n > 5) {
            p.rgb[0] = -0.5;
            p.rgb[4] = 1.7;
            p.rgb[8] = NAN;
        }
        insitu__particle_set ps;
        pl_set(&p, &ps, false);
        float *pts[2] = {NULL, NULL};
        uint32_t *cols[2] = {NULL, NULL};
        size_t n[2] = {0, 0};
        for (int k = 0; k < 2; ++k) {
            insitu__renderer_set_update_policy(ren[k], INSITU__POLICY_REBUILD);
            set_particles_ok(ren[k], &ps, &rs, c);
            CHECK(insitu__renderer_read_points(ren[k], &pts[k], &cols[k], &n[k], &m) == INSITU_OK);
            CHECK_EQ_INT(n[k], p.n);
        }
        double rmin[3], rsize;
        insitu__octree_root(insitu__renderer_octree(ren[0]), rmin, &rsize);
        double inv = 1.0 / rsize;
        for (size_t i = 0; i < p.n && n[0] == p.n && n[1] == p.n; ++i) {
            float want[4];
            for (int a = 0; a < 3; ++a)
                want[a] = (float)((p.pos[3 * i + a] - rmin[a]) * inv);
            want[3] = (float)(p.radius[i] * inv);
            uint32_t wc[2] = {0, 0};
            for (int a = 0; a < 3; ++a) {
                double v = p.rgb[3 * i + a];
                v = v > 0.0 ? (v < 1.0 ? v : 1.0) : 0.0;   /* NaN: 0 */
                wc[0] |= (uint32_t)(v * 1023.0 + 0.5) << (10 * a);
            }
            float sg = (float)(p.sigma[i] * rsize);
            memcpy(&wc[1], &sg, sizeof sg);
            for (int k = 0; k < 2; ++k) {
                bad_words += memcmp(pts[k] + 4 * i, want, sizeof want) != 0;
                bad_words += memcmp(cols[k] + 2 * i, wc, sizeof wc) != 0;
                checked += 2;
            }
        }
        for (int k = 0; k < 2; ++k) {
            free(pts[k]);
            free(cols[k]);
        }
        pl_free(&p);
    }
    printf("rebuilt point words: %ld of %ld groups differ from the layout's (want 0)\n", bad_words,
           checked);
    CHECK_EQ_INT(bad_words, 0);
    CHECK(checked > 0);
    insitu__renderer_destroy(&ren[0]);
    insitu__renderer_destroy(&ren[1]);
}

/* GROWN BUFFERS (render_gl.c): a renderer pinned to rebuilds makes its buffers the data's size;
 * when the data outgrows them (more particles) they are made anew with an eighth more, and
 * the rebuilds after that which fit (up to an eighth more particles, a few at a time, as a
 * simulation's births) keep them: the bytes stay. Frames are unaffected (the render tests). */
static void grown_buffers_kept(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__renderer_set_update_policy(ren, INSITU__POLICY_REBUILD);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    rs.leaf_threshold = 16;
    rng_s = 0x6B0FULL;
    plist p;
    pl_init(&p, 6000);
    insitu__particle_set ps;
    pl_set(&p, &ps, false);
    set_particles_ok(ren, &ps, &rs, 0);
    CHECK_EQ_INT(insitu__renderer_particle_bytes(ren), bytes_at(&ps, 16));
    for (int i = 0; i < 40; ++i)
        pl_add(&p);
    pl_set(&p, &ps, false);
    set_particles_ok(ren, &ps, &rs, 1);
    size_t b1 = insitu__renderer_particle_bytes(ren), data1 = bytes_at(&ps, 16);
    /* the point buffers grew (24 bytes a particle, an eighth more); node and entry buffers
     * that grew too got theirs */
    CHECK(b1 >= data1 + (16 * p.n) / 8 + (8 * p.n) / 8);
    CHECK(b1 <= data1 + data1 / 8);
    int kept = 0;
    for (int step = 2; step <= 11; ++step) {
        for (int i = 0; i < 40; ++i)   /* 400 more in all: under an eighth of 6,040 */
            pl_add(&p);
        pl_set(&p, &ps, false);
        set_particles_ok(ren, &ps, &rs, step);
        kept += insitu__renderer_particle_bytes(ren) == b1;
    }
    printf("buffers %zu bytes for %zu bytes of data after the first growth; kept over %d of 10 "
           "rebuilds of 40 more particles each (want 10)\n", b1, data1, kept);
    CHECK_EQ_INT(kept, 10);
    pl_free(&p);
    su_done(&ren);
}

/* COMPACTION (octree.c): 10,000 particles at leaf_threshold 16, 120 steps of 1% moved to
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

/* COMPACTION through a renderer pinned to updates: 10,000 particles at leaf_threshold 16,
 * steps of 1% moved to where others are (the bench's steps) until the entries outgrow the
 * buffer's room, both kinds of lists. That step is incremental, says it compacted, and
 * uploads the nodes and entries whole; the particle buffers keep their size (none regrown);
 * the buffers read back from GL, there and 5 steps later, hold a fresh build's leaves; and a
 * frame equals a fresh renderer's, bit for bit. */
/* The leaves of a fresh build of ps (T, D) against the renderer's: its GL buffers read back
 * (gpu_what) and, with cpu_what, its CPU tree; the differences (leafsets_diff). */
static size_t leaves_vs_fresh(insitu__renderer *ren, const insitu__particle_set *ps, int T, int D,
                              const char *cpu_what, const char *gpu_what, int step)
{
    insitu__octree *fresh = NULL;
    insitu__msg m = {{0}};
    CHECK(insitu__octree_build(ps, T, D, &fresh, &m) == INSITU_OK);
    leafset f = {0}, c = {0}, g = {0};
    insitu__octree_for_each_leaf(fresh, collect, &f);
    size_t diffs = 0;
    if (cpu_what) {
        renderer_leaves(ren, &c, false, step);
        diffs += leafsets_diff(&c, &f, cpu_what, step);
    }
    renderer_leaves(ren, &g, true, step);
    diffs += leafsets_diff(&g, &f, gpu_what, step);
    leafset_free(&f);
    leafset_free(&c);
    leafset_free(&g);
    insitu__octree_free(&fresh);
    return diffs;
}

/* Draws a W x H frame from x and from y into a and b; the floats that differ, and in *lit the
 * pixels of a with alpha over 0.01. */
static size_t frames_differ(insitu__renderer *x, insitu__renderer *y, const insitu__view *v,
                            const insitu__render_settings *rs, int W, int H, float *a, float *b,
                            size_t *lit)
{
    insitu__msg m = {{0}};
    insitu__frame fa = {W, H, a, NULL, NULL, NULL}, fb = {W, H, b, NULL, NULL, NULL};
    CHECK_MSG(insitu__renderer_draw(x, v, rs, 0, &fa, &m) == INSITU_OK, "%s", m.text);
    CHECK_MSG(insitu__renderer_draw(y, v, rs, 0, &fb, &m) == INSITU_OK, "%s", m.text);
    size_t differ = 0;
    *lit = 0;
    for (size_t i = 0; i < (size_t)W * H * 4; ++i) {
        differ += memcmp(&a[i], &b[i], sizeof(float)) != 0;
        *lit += i % 4 == 3 && a[i] > 0.01f;
    }
    return differ;
}

static void compacted_in_renderer(void)
{
    insitu__msg m = {{0}};
    const int W = 48, H = 36;
    insitu__view v;
    cloud_view(W, H, &v);
    float *a = calloc((size_t)W * H * 4, sizeof(float)), *b = calloc((size_t)W * H * 4, sizeof(float));
    for (int holes = 0; holes < 2; ++holes) {
        insitu__renderer *ren = su_renderer();
        insitu__renderer_set_update_policy(ren, INSITU__POLICY_UPDATE);
        insitu__renderer_set_list_holes(ren, holes);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_BALANCED);
        rs.leaf_threshold = 16;
        rng_s = 0xC0AC8ULL + (uint64_t)holes;
        plist p;
        pl_init(&p, 10000);
        pl_corners(&p);
        insitu__particle_set ps;
        pl_set(&p, &ps, false);
        set_particles_ok(ren, &ps, &rs, 0);
        size_t bytes0 = insitu__renderer_particle_bytes(ren);
        int at = -1, incremental = 0;
        for (int step = 1; step <= 300 && (at < 0 || step <= at + 5); ++step) {
            pl_move_to_others(&p, p.n / 100, p.n - 8);
            pl_set(&p, &ps, false);
            set_particles_ok(ren, &ps, &rs, step);
            insitu__particle_update u;
            insitu__renderer_last_update(ren, &u);
            incremental += u.kind == INSITU__UPDATE_INCREMENTAL;
            CHECK_EQ_INT(insitu__renderer_particle_bytes(ren), bytes0);
            if (u.compacted && at < 0) {
                at = step;
                CHECK_EQ_INT(u.kind, INSITU__UPDATE_INCREMENTAL);
                size_t nw, ew;
                insitu__octree_gpu_sizes(insitu__renderer_octree(ren), &nw, &ew);
                CHECK(u.bytes >= 4 * (nw + ew));
            }
            if (step == at || step == at + 5)
                CHECK_EQ_INT(leaves_vs_fresh(ren, &ps, 16, rs.max_depth, NULL,
                                             "GL buffers after compaction vs fresh", step), 0);
        }
        printf("lists %s: compacted at step %d (%d incremental steps), buffers %zu bytes "
               "throughout\n", holes ? "with holes" : "dense", at, incremental, bytes0);
        CHECK(at > 0);
        CHECK_EQ_INT(incremental, at > 0 ? at + 5 : 300);
        /* a frame against a fresh renderer given the same particles */
        insitu__renderer *fresh = NULL;
        CHECK(insitu__renderer_create(&fresh, &m) == INSITU_OK);
        insitu__renderer_set_list_holes(fresh, holes);
        set_particles_ok(fresh, &ps, &rs, -1);
        insitu__render_settings ds;
        su_settings(&ds, INSITU__QUALITY_BALANCED);
        ds.leaf_threshold = 16;
        size_t lit, differ = frames_differ(ren, fresh, &v, &ds, W, H, a, b, &lit);
        printf("  a frame after it: %zu of %d floats differ from a fresh renderer's (want 0), %zu "
               "pixels lit\n", differ, W * H * 4, lit);
        CHECK_EQ_INT(differ, 0);
        CHECK(lit > (size_t)(W * H) / 10);
        insitu__renderer_destroy(&fresh);
        pl_free(&p);
        su_done(&ren);
    }
    free(a);
    free(b);
}

/* COMPACTION through the public API (insitu_step, the default settings but dense lists): 10,000
 * particles, 1% of them moved to where others are each step, until the entries outgrow their
 * buffer's room; that step's log line is an incremental one that says `entries compacted,
 * uploaded whole`, and only such steps say it. */
typedef struct compact_logs {
    int steps, compacted, first, not_incremental;
} compact_logs;

static void compact_log_fn(void *user, insitu_log_level level, const char *msg)
{
    compact_logs *l = user;
    if (level != INSITU_LOG_INFO || strncmp(msg, "step ", 5) != 0)
        return;
    l->steps++;
    if (strstr(msg, "; entries compacted, uploaded whole)")) {
        if (l->compacted++ == 0)
            l->first = l->steps - 1;
        l->not_incremental += strstr(msg, "octree incremental") == NULL;
    }
}

static void compaction_log_line(void)
{
    compact_logs l;
    memset(&l, 0, sizeof l);
    insitu_context *ctx = log_context("octree_update_compaction_log", "dense", compact_log_fn, &l);
    if (!ctx)
        return;
    rng_s = 0xC0AC9ULL;
    plist p;
    pl_init(&p, 10000);
    pl_corners(&p);
    insitu_particles ip = api_particles(&p);
    for (int step = 0; step < 250 && l.compacted == 0; ++step) {
        if (step > 0)
            pl_move_to_others(&p, p.n / 100, p.n - 8);
        CHECK_EQ_INT(insitu_set_particles(ctx, &ip), INSITU_OK);
        CHECK_MSG(insitu_step(ctx, step, step) == INSITU_OK, "%s", insitu_last_error(ctx));
    }
    printf("%d steps logged, the first compaction at step %d (%d lines say it; %d of them not "
           "incremental, want 0)\n", l.steps, l.first, l.compacted, l.not_incremental);
    CHECK_EQ_INT(l.compacted, 1);
    CHECK(l.first > 0);
    CHECK_EQ_INT(l.not_incremental, 0);
    insitu_destroy(&ctx);
    pl_free(&p);
}

/* REBUILD RE-PROBE (render_gl.c): the rebuild's estimate, refreshed only by rebuilds and first
 * made by the cold first build, cannot keep the choice on updates for good. 20,000 particles,
 * 5% of them moved to where others are each step, 40 steps, the automatic choice. A step
 * updated by the estimate with a rebuild estimated under 4 times the update is "eligible";
 * the 4th such in a row rebuilds instead. So before the first re-measured rebuild no run of
 * eligible steps is longer than 3, and after one the next step's rebuild estimate is that
 * rebuild's own time (no more than its step's). The scene was chosen for the cold estimate to
 * put the rebuild within 4x of the update (here 35 eligible steps, 3 re-measured, in each
 * half when the machine is quiet), so a rebuild must be re-measured in one half at least.
 * Matched by index and by id (the two ways to the choice). */
static int rebuild_reprobe_with(bool by_id)
{
    insitu__renderer *ren = su_renderer();
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    rng_s = 0x5EB0ULL;
    plist p;
    pl_init(&p, 20000);
    pl_corners(&p);
    insitu__particle_set ps;
    int run = 0, longest_before = 0, eligible = 0, remeasured = 0, replaced = 0, checked = 0;
    double probe_ms = -1;
    for (int step = 0; step < 40; ++step) {
        if (step > 0)
            pl_move_to_others(&p, p.n / 20, p.n - 8);
        pl_set(&p, &ps, by_id);
        set_particles_ok(ren, &ps, &rs, step);
        insitu__particle_update u;
        insitu__renderer_last_update(ren, &u);
        if (probe_ms >= 0) {   /* the step after a re-measured rebuild */
            checked++;
            replaced += u.est_rebuild_ms <= probe_ms;
            probe_ms = -1;
        }
        bool el = u.kind == INSITU__UPDATE_INCREMENTAL && u.why &&
                  strstr(u.why, "estimated cheaper to update") && u.est_rebuild_ms > 0 &&
                  4.0 * u.est_update_ms > u.est_rebuild_ms;
        bool probe = u.kind == INSITU__UPDATE_REBUILD && u.why &&
                     strstr(u.why, "rebuild re-measured") != NULL;
        eligible += el;
        run = el ? run + 1 : 0;
        if (remeasured == 0 && run > longest_before)
            longest_before = run;
        if (probe) {
            remeasured++;
            probe_ms = u.ms;
        }
    }
    printf("%s, 40 steps of 5%% moved: %d updated by the estimate within 4x of a rebuild, %d rebuilds "
           "re-measured, longest such run before the first %d (want at most 3); the estimate "
           "after it was the rebuild's own time %d of %d times\n",
           by_id ? "matched by id" : "matched by index", eligible, remeasured,
           longest_before, replaced, checked);
    CHECK(longest_before <= 3);
    CHECK_EQ_INT(replaced, checked);
    pl_free(&p);
    su_done(&ren);
    return remeasured;
}

static void rebuild_reprobe(void)
{
    /* by index the update is decided in update_by_index, by id the usual way. Which steps the
     * estimates make eligible depends on the timings (under a loaded machine one half can see
     * none): the scene must re-measure in one of them at least. */
    int remeasured = rebuild_reprobe_with(false);
    remeasured += rebuild_reprobe_with(true);
    CHECK(remeasured >= 1);
}


/* BUILD REUSE through the renderer: pinned to rebuilds, 60,000 particles (a threaded build)
 * with 30% of them moved to where others are each step, at leaf_threshold 16 and at auto
 * (picked at the first build, kept after). Every rebuild after the first is made in the old
 * tree's memory (u.reused), and the renderer's tree and the buffers read back from GL hold a
 * fresh build's leaves; the last frame equals a fresh renderer's, float for float. */
static void rebuild_in_old_memory(void)
{
    insitu__msg m = {{0}};
    const int W = 48, H = 36;
    insitu__view v;
    cloud_view(W, H, &v);
    float *a = calloc((size_t)W * H * 4, sizeof(float)), *b = calloc((size_t)W * H * 4, sizeof(float));
    for (int run = 0; run < 2; ++run) {
        insitu__renderer *ren = su_renderer();
        insitu__renderer_set_update_policy(ren, INSITU__POLICY_REBUILD);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_BALANCED);
        rs.leaf_threshold = run == 0 ? 16 : 0;
        rng_s = 0xB0E5EULL + (uint64_t)run;
        plist p;
        pl_init(&p, 60000);
        pl_corners(&p);
        insitu__particle_set ps;
        int reused = 0, steps = 6;
        size_t diffs = 0;
        insitu__particle_update u;
        for (int step = 0; step <= steps; ++step) {
            if (step > 0)
                pl_move_to_others(&p, 3 * p.n / 10, p.n - 8);
            pl_set(&p, &ps, false);
            set_particles_ok(ren, &ps, &rs, step);
            insitu__renderer_last_update(ren, &u);
            CHECK_EQ_INT(u.kind, INSITU__UPDATE_REBUILD);
            CHECK_MSG(u.reused == (step > 0), "step %d: reused %d", step, (int)u.reused);
            reused += u.reused;
            diffs += leaves_vs_fresh(ren, &ps, u.leaf_threshold, rs.max_depth,
                                     "renderer tree vs fresh", "GL buffers vs fresh", step);
        }
        CHECK_EQ_INT(diffs, 0);
        insitu__renderer *other = NULL;
        CHECK(insitu__renderer_create(&other, &m) == INSITU_OK);
        set_particles_ok(other, &ps, &rs, -1);
        size_t lit, differ = frames_differ(ren, other, &v, &rs, W, H, a, b, &lit);
        printf("leaf_threshold %s (%d): %d of %d rebuilds in the old tree's memory, %zu leaf "
               "differences from fresh builds; the last frame: %zu of %d floats differ from a "
               "fresh renderer's, %zu pixels lit\n", run == 0 ? "16" : "auto", u.leaf_threshold,
               reused, steps, diffs, differ, W * H * 4, lit);
        CHECK_EQ_INT(reused, steps);
        CHECK_EQ_INT(differ, 0);
        CHECK(lit > (size_t)(W * H) / 10);
        insitu__renderer_destroy(&other);
        pl_free(&p);
        su_done(&ren);
    }
    free(a);
    free(b);
}

CHECK_MAIN({"auto_threshold", auto_threshold}, {"first_update_in_place", first_update_in_place},
           {"walks_threads_same", walks_threads_same}, {"walk_view_same", walk_view_same}, {"find_threads_same", find_threads_same},
           {"reuse_bounds_growth", reuse_bounds_growth}, {"estimate_reprobe", estimate_reprobe}, {"matches_rebuild", matches_rebuild}, {"update_bad_input", update_bad_input},
           {"gpu_matches_rebuild", gpu_matches_rebuild}, {"gpu_lists_exact", gpu_lists_exact},
           {"update_lists_setting", update_lists_setting},
           {"coincident_by_index", coincident_by_index}, {"duplicate_ids", duplicate_ids},
           {"render_after_updates", render_after_updates}, {"render_shuffled_lists", render_shuffled_lists}, {"step_log_line", step_log_line},
           {"rebuilt_points_exact", rebuilt_points_exact}, {"grown_buffers_kept", grown_buffers_kept},
           {"compact_keeps_tree", compact_keeps_tree}, {"compacted_in_renderer", compacted_in_renderer},
           {"compaction_log_line", compaction_log_line}, {"rebuild_reprobe", rebuild_reprobe},
           {"rebuild_in_old_memory", rebuild_in_old_memory})
