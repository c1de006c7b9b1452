/* test_octree.c -- the point octree: membership, splitting, root box, GPU encoding. */
#include "util.h"
#include "scene.h"
#include "octree/octree.h"
#include "testing.h"

#include "check.h"

#include <stdint.h>

/* ------------------------------------------------------------------ helpers */

typedef struct rng {
    uint64_t s;
} rng;

static uint64_t rng_next(rng *r)
{
    /* xorshift64* */
    r->s ^= r->s >> 12;
    r->s ^= r->s << 25;
    r->s ^= r->s >> 27;
    return r->s * UINT64_C(2685821657736338717);
}

static double rng_uniform(rng *r)
{
    return (double)(rng_next(r) >> 11) * 0x1p-53;
}

static double rng_normal(rng *r)
{
    double u = rng_uniform(r), v = rng_uniform(r);
    if (u < 1e-300)
        u = 1e-300;
    return sqrt(-2.0 * log(u)) * cos(2.0 * INSITU__PI * v);
}

static double rng_loguniform(rng *r, double lo, double hi)
{
    return lo * exp(log(hi / lo) * rng_uniform(r));
}

typedef struct scene {
    insitu__particle_set ps;
    double *pos, *radius;
} scene;

static void scene_alloc(scene *s, size_t n)
{
    memset(s, 0, sizeof *s);
    s->pos = calloc(3 * n + 3, sizeof(double));
    s->radius = calloc(n + 1, sizeof(double));
    if (!s->pos || !s->radius) {
        fprintf(stderr, "out of memory\n");
        exit(1);
    }
    s->ps.count = n;
    s->ps.pos = s->pos;
    s->ps.radius = s->radius;
}

static void scene_free(scene *s)
{
    free(s->pos);
    free(s->radius);
    memset(s, 0, sizeof *s);
}

enum { SCENE_UNIFORM, SCENE_CLUSTERED };

static void scene_random(scene *s, size_t n, int kind, double rlo, double rhi, uint64_t seed)
{
    rng r = {seed};
    scene_alloc(s, n);
    double bc[4][3], bs[4];
    for (int b = 0; b < 4; ++b) {
        for (int k = 0; k < 3; ++k)
            bc[b][k] = 0.2 + 0.6 * rng_uniform(&r);
        bs[b] = 0.02 + 0.08 * rng_uniform(&r);
    }
    for (size_t i = 0; i < n; ++i) {
        int b = (int)(rng_uniform(&r) * 4) & 3;
        for (int k = 0; k < 3; ++k)
            s->pos[3 * i + k] = kind == SCENE_UNIFORM ? rng_uniform(&r)
                                                      : bc[b][k] + bs[b] * rng_normal(&r);
        s->radius[i] = rng_loguniform(&r, rlo, rhi);
    }
}

/* The canonical membership test (octree/octree_int.h, MEMBERSHIP), written independently. */
static double axis_distance(double p, double lo, double hi)
{
    if (p < lo)
        return lo - p;
    if (p > hi)
        return p - hi;
    return 0.0;
}

static bool overlaps(const double rmin[3], double size, int depth, const uint32_t q[3],
                     const double *c, double r)
{
    double cell = ldexp(size, -depth);
    double d[3];
    for (int k = 0; k < 3; ++k) {
        double p = c[k] - rmin[k];
        d[k] = axis_distance(p, (double)q[k] * cell, (double)(q[k] + 1) * cell);
    }
    return d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= r * r;
}

/* A leaf as the tests keep it: a copy of its list. */
typedef struct tleaf {
    int depth;
    uint32_t q[3];
    size_t count;
    uint32_t *list;
} tleaf;

typedef struct leafset {
    tleaf *v;
    size_t n, cap;
    size_t calls;
} leafset;

static int cmp_slot(const void *a, const void *b)
{
    uint32_t x = *(const uint32_t *)a, y = *(const uint32_t *)b;
    return x < y ? -1 : x > y;
}

static void leafset_add(leafset *ls, int depth, const uint32_t q[3], size_t count,
                        const uint32_t *list)
{
    if (ls->n == ls->cap) {
        ls->cap = ls->cap ? 2 * ls->cap : 256;
        ls->v = realloc(ls->v, ls->cap * sizeof *ls->v);
        if (!ls->v) {
            fprintf(stderr, "out of memory\n");
            exit(1);
        }
    }
    tleaf *l = &ls->v[ls->n++];
    l->depth = depth;
    memcpy(l->q, q, sizeof l->q);
    l->count = count;
    l->list = malloc((count ? count : 1) * sizeof *l->list);
    if (!l->list) {
        fprintf(stderr, "out of memory\n");
        exit(1);
    }
    if (count) {   /* a list is a set (octree/update_lists.c, DENSE LISTS): kept ascending here */
        memcpy(l->list, list, count * sizeof *list);
        qsort(l->list, count, sizeof *l->list, cmp_slot);
    }
}

static void leafset_free(leafset *ls)
{
    for (size_t i = 0; i < ls->n; ++i)
        free(ls->v[i].list);
    free(ls->v);
    memset(ls, 0, sizeof *ls);
}

static void collect(void *user, const insitu__octree_leaf *leaf)
{
    leafset *ls = user;
    ls->calls++;
    leafset_add(ls, leaf->depth, leaf->coord, leaf->count, leaf->particles);
}

static int cmp_leaf(const void *a, const void *b)
{
    const tleaf *x = a, *y = b;
    if (x->depth != y->depth)
        return x->depth < y->depth ? -1 : 1;
    for (int k = 2; k >= 0; --k)
        if (x->q[k] != y->q[k])
            return x->q[k] < y->q[k] ? -1 : 1;
    return 0;
}

/* Same leaves, same lists (order of the sets ignored). */
static bool leafsets_equal(leafset *a, leafset *b, const char *what)
{
    if (a->n != b->n) {
        fprintf(stderr, "%s: %zu leaves vs %zu\n", what, a->n, b->n);
        return false;
    }
    qsort(a->v, a->n, sizeof *a->v, cmp_leaf);
    qsort(b->v, b->n, sizeof *b->v, cmp_leaf);
    for (size_t i = 0; i < a->n; ++i) {
        const tleaf *x = &a->v[i], *y = &b->v[i];
        if (cmp_leaf(x, y) != 0 || x->count != y->count ||
            (x->count && memcmp(x->list, y->list, x->count * sizeof *x->list) != 0)) {
            fprintf(stderr,
                    "%s: leaf %zu differs: depth %d (%u %u %u) count %zu vs depth %d "
                    "(%u %u %u) count %zu\n",
                    what, i, x->depth, x->q[0], x->q[1], x->q[2], x->count, y->depth, y->q[0],
                    y->q[1], y->q[2], y->count);
            return false;
        }
    }
    return true;
}

/* An independent reader of the documented GPU layout that also lists the EMPTY leaves.
 * Returns false (with a line on stderr) on anything malformed. */
typedef struct walk {
    const insitu__octree_gpu *g;
    leafset all;               /* every leaf, empty ones with count 0 */
    size_t internal;           /* internal nodes reached, root included */
    uint64_t volume;           /* sum of 8^(21 - depth) over the leaves */
    unsigned char *seen;
    bool ok;
} walk;

static void walk_node(walk *w, uint32_t node, int depth, const uint32_t q[3])
{
    if (!w->ok)
        return;
    w->internal++;
    for (unsigned c = 0; c < 8; ++c) {
        size_t slot = (size_t)node * 8 + c;
        uint32_t x = w->g->nodes[2 * slot], y = w->g->nodes[2 * slot + 1];
        uint32_t cq[3] = {2 * q[0] + (c & 1), 2 * q[1] + ((c >> 1) & 1), 2 * q[2] + (c >> 2)};
        int d = depth + 1;
        switch (x & 3u) {
        case 0:
            if (x != 0 || y != 0) {
                fprintf(stderr, "walk: empty slot %zu with payload %u %u\n", slot, x, y);
                w->ok = false;
                return;
            }
            leafset_add(&w->all, d, cq, 0, NULL);
            w->volume += (uint64_t)1 << (3 * (21 - d));
            break;
        case 1:
            if ((x >> 2) == 0 || (uint64_t)y + (x >> 2) > w->g->entry_count) {
                fprintf(stderr, "walk: leaf slot %zu range %u + %u\n", slot, y, x >> 2);
                w->ok = false;
                return;
            }
            leafset_add(&w->all, d, cq, x >> 2, w->g->entries + y);
            w->volume += (uint64_t)1 << (3 * (21 - d));
            break;
        case 2:
            if (y >= w->g->node_words / 16 || w->seen[y] || d > 20 || (x >> 2) != 0) {
                fprintf(stderr, "walk: bad internal slot %zu -> %u (depth %d)\n", slot, y, d);
                w->ok = false;
                return;
            }
            w->seen[y] = 1;
            walk_node(w, y, d, cq);
            break;
        default:
            fprintf(stderr, "walk: slot %zu has type 3\n", slot);
            w->ok = false;
            return;
        }
    }
}

static bool walk_gpu(const insitu__octree_gpu *g, walk *w)
{
    memset(w, 0, sizeof *w);
    w->g = g;
    w->ok = g->node_words >= 16 && g->node_words % 16 == 0;
    if (!w->ok)
        return false;
    w->seen = calloc(g->node_words / 16, 1);
    if (!w->seen)
        exit(1);
    w->seen[0] = 1;
    uint32_t q0[3] = {0, 0, 0};
    walk_node(w, 0, 0, q0);
    free(w->seen);
    w->seen = NULL;
    return w->ok;
}

/* The split rule's invariant for one leaf, counted by brute force over its own particles. */
static size_t children_sum(const insitu__particle_set *ps, const double rmin[3], double size,
                           const tleaf *l)
{
    size_t sum = 0;
    for (unsigned c = 0; c < 8; ++c) {
        uint32_t cq[3] = {2 * l->q[0] + (c & 1), 2 * l->q[1] + ((c >> 1) & 1),
                          2 * l->q[2] + (c >> 2)};
        for (size_t j = 0; j < l->count; ++j) {
            uint32_t i = l->list[j];
            sum += overlaps(rmin, size, l->depth + 1, cq, ps->pos + 3 * (size_t)i, ps->radius[i]);
        }
    }
    return sum;
}

typedef struct tree_info {
    size_t leaves, empty, entries, internal, over_threshold;
    int depth;
} tree_info;

/* Every check that holds for any tree: membership exact in every leaf (empty ones too),
 * leaves tiling the root, the split rule, stats, the encoding matching the CPU leaves. */
static void check_tree(const char *name, const insitu__particle_set *ps, int T, int D,
                       const insitu__octree *t, tree_info *info)
{
    double rmin[3], size;
    insitu__octree_root(t, rmin, &size);
    insitu__octree_gpu g;
    insitu__msg m = {{0}};
    insitu_result res = insitu__octree_encode(t, &g, &m);
    CHECK_MSG(res == INSITU_OK, "%s: encode: %s", name, m.text);
    if (res != INSITU_OK)
        return;
    walk w;
    bool ok = walk_gpu(&g, &w);
    CHECK_MSG(ok, "%s: the GPU encoding does not walk", name);
    if (!ok) {
        leafset_free(&w.all);
        insitu__octree_gpu_free(&g);
        return;
    }
    CHECK_MSG(w.volume == (uint64_t)1 << 63, "%s: leaves cover %.17g of the root", name,
              (double)w.volume * 0x1p-63);

    /* Membership, exactly, in every leaf. */
    size_t n = ps->count;
    uint32_t *stamp = calloc(n + 1, sizeof *stamp);
    if (!stamp)
        exit(1);
    size_t bad_in = 0, bad_out = 0, bad_order = 0, bad_rule = 0;
    tree_info ti = {0};
    ti.internal = w.internal;
    for (size_t li = 0; li < w.all.n; ++li) {
        const tleaf *l = &w.all.v[li];
        ti.leaves++;
        ti.empty += l->count == 0;
        ti.entries += l->count;
        if (l->depth > ti.depth)
            ti.depth = l->depth;
        for (size_t j = 0; j < l->count; ++j) {
            if (l->list[j] >= n || (j > 0 && l->list[j] <= l->list[j - 1])) {
                bad_order++;
                continue;
            }
            stamp[l->list[j]] = (uint32_t)li + 1;
        }
        for (size_t i = 0; i < n; ++i) {
            bool in = stamp[i] == (uint32_t)li + 1;
            bool ov = overlaps(rmin, size, l->depth, l->q, ps->pos + 3 * i, ps->radius[i]);
            if (in && !ov) {
                if (bad_in++ < 3)
                    fprintf(stderr, "%s: particle %zu listed in leaf d%d (%u %u %u) it misses\n",
                            name, i, l->depth, l->q[0], l->q[1], l->q[2]);
            } else if (!in && ov) {
                if (bad_out++ < 3)
                    fprintf(stderr, "%s: particle %zu missing from leaf d%d (%u %u %u)%s\n",
                            name, i, l->depth, l->q[0], l->q[1], l->q[2],
                            l->count ? "" : " (an EMPTY leaf)");
            }
        }
        if (l->count > (size_t)T && l->depth < D) {
            ti.over_threshold++;
            size_t sum = children_sum(ps, rmin, size, l);
            if (!(sum >= 4 * (l->count - (size_t)T))) {
                if (bad_rule++ < 3)
                    fprintf(stderr,
                            "%s: leaf d%d (%u %u %u) holds %zu > %d below max_depth %d, but its "
                            "children would hold %zu < 4 * (count - T)\n",
                            name, l->depth, l->q[0], l->q[1], l->q[2], l->count, T, D, sum);
            }
        }
        CHECK(l->depth >= 1 && l->depth <= D);
    }
    free(stamp);
    CHECK_EQ_INT(bad_in, 0);
    CHECK_EQ_INT(bad_out, 0);
    CHECK_EQ_INT(bad_order, 0);
    CHECK_EQ_INT(bad_rule, 0);

    /* Stats agree with what the encoding holds. */
    insitu__octree_stats st;
    insitu__octree_get_stats(t, &st);
    CHECK_EQ_INT(st.leaves, ti.leaves);
    CHECK_EQ_INT(st.empty_leaves, ti.empty);
    CHECK_EQ_INT(st.point_entries, ti.entries);
    CHECK_EQ_INT(st.internal_nodes, ti.internal);
    CHECK_EQ_INT(st.nodes, st.internal_nodes + st.leaves);
    CHECK_EQ_INT(st.depth, ti.depth);
    CHECK_EQ_INT(g.node_words, 16 * ti.internal);
    CHECK_EQ_INT(g.entry_count, ti.entries);
    size_t maxc = 0;
    for (size_t li = 0; li < w.all.n; ++li)
        if (w.all.v[li].count > maxc)
            maxc = w.all.v[li].count;
    CHECK_EQ_INT(st.max_leaf_count, maxc);

    /* The CPU walk gives exactly the encoding's non-empty leaves. */
    leafset cpu = {0}, nonempty = {0};
    insitu__octree_for_each_leaf(t, collect, &cpu);
    for (size_t li = 0; li < w.all.n; ++li)
        if (w.all.v[li].count)
            leafset_add(&nonempty, w.all.v[li].depth, w.all.v[li].q, w.all.v[li].count,
                        w.all.v[li].list);
    CHECK_MSG(leafsets_equal(&cpu, &nonempty, name), "%s: CPU leaves != encoded leaves", name);
    leafset_free(&cpu);
    leafset_free(&nonempty);
    leafset_free(&w.all);
    insitu__octree_gpu_free(&g);
    if (info)
        *info = ti;
}

static insitu__octree *build_or_fail(const char *name, const insitu__particle_set *ps, int T,
                                     int D)
{
    insitu__octree *t = NULL;
    insitu__msg m = {{0}};
    insitu_result res = insitu__octree_build(ps, T, D, &t, &m);
    CHECK_MSG(res == INSITU_OK && t, "%s: build failed (%d): %s", name, (int)res, m.text);
    return res == INSITU_OK ? t : NULL;
}

/* ------------------------------------------------------------------ cases */

static void invariants_random(void)
{
    static const struct {
        const char *name;
        size_t n;
        int kind;
        double rlo, rhi;
        int T, D;
        uint64_t seed;
    } cases[] = {
        {"uniform T8 D10", 3000, SCENE_UNIFORM, 0.002, 0.02, 8, 10, 0x1234567ULL},
        {"clustered T4 D12", 3000, SCENE_CLUSTERED, 0.004, 0.02, 4, 12, 0xBEEF01ULL},
        {"wide radii T1 D16", 1500, SCENE_UNIFORM, 1e-5, 0.2, 1, 16, 0xC0FFEEULL},
        {"uniform T32 D4", 5000, SCENE_UNIFORM, 0.001, 0.03, 32, 4, 0xABCDEFULL},
        {"clustered T8 D16", 4000, SCENE_CLUSTERED, 0.0005, 0.02, 8, 16, 0x5EED5ULL},
        {"clustered wide T1 D8", 2000, SCENE_CLUSTERED, 1e-4, 0.1, 1, 8, 0x77ULL},
        /* Large enough for the build's big-buffer path (>= 2 MiB) and for the leaf sort's
         * third radix digit (indices >= 2^16), at the balanced preset's T. */
        {"clustered T64 D16 70k", 70000, SCENE_CLUSTERED, 0.002, 0.02, 64, 16, 0x70000ULL},
    };
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; ++c) {
        scene s;
        scene_random(&s, cases[c].n, cases[c].kind, cases[c].rlo, cases[c].rhi, cases[c].seed);
        insitu__octree *t = build_or_fail(cases[c].name, &s.ps, cases[c].T, cases[c].D);
        if (t) {
            tree_info ti;
            memset(&ti, 0, sizeof ti);
            check_tree(cases[c].name, &s.ps, cases[c].T, cases[c].D, t, &ti);
            printf("  %-22s seed 0x%llx: %zu particles, %zu leaves (%zu empty, %zu over T), "
                   "%zu internal, depth %d, duplication %.2f\n",
                   cases[c].name, (unsigned long long)cases[c].seed, cases[c].n, ti.leaves,
                   ti.empty, ti.over_threshold, ti.internal, ti.depth,
                   (double)ti.entries / (double)cases[c].n);
            CHECK(ti.leaves > 8);   /* every scene here refines below depth 1 */
        }
        insitu__octree_free(&t);
        CHECK(t == NULL);
        scene_free(&s);
    }
}

typedef struct holder_stats {
    size_t n_leaves_all, bad_depth, min_count;
    int want_depth;
    size_t want_count;
} holder_stats;

static void count_holders(void *user, const insitu__octree_leaf *leaf)
{
    holder_stats *h = user;
    if (leaf->count < h->want_count)
        return;
    h->n_leaves_all++;
    if (leaf->depth != h->want_depth)
        h->bad_depth++;
}

static void coincident_max_depth(void)
{
    const size_t N = 100000;
    /* (a) A tiny sphere, repeated N times, inside a box two other particles span: it goes
     * down to max_depth in at most 8 cells per level, and stops there. */
    static const struct {
        int D;
        double r;
    } deep[] = {{16, 1e-7}, {21, 1e-9}, {5, 1e-4}};
    for (size_t c = 0; c < sizeof deep / sizeof deep[0]; ++c) {
        scene s;
        scene_alloc(&s, N + 2);
        for (size_t i = 0; i < N; ++i) {
            s.pos[3 * i + 0] = 1.0 / 3.0;
            s.pos[3 * i + 1] = 0.3;
            s.pos[3 * i + 2] = 0.7;
            s.radius[i] = deep[c].r;
        }
        s.pos[3 * N + 0] = s.pos[3 * N + 1] = s.pos[3 * N + 2] = 0.0;
        s.pos[3 * N + 3] = s.pos[3 * N + 4] = s.pos[3 * N + 5] = 1.0;
        s.radius[N] = s.radius[N + 1] = 0.01;
        double t0 = insitu__now_ms();
        insitu__octree *t = build_or_fail("coincident small", &s.ps, 8, deep[c].D);
        double ms = insitu__now_ms() - t0;
        if (t) {
            insitu__octree_stats st;
            insitu__octree_get_stats(t, &st);
            holder_stats h = {0, 0, 0, deep[c].D, N};
            insitu__octree_for_each_leaf(t, count_holders, &h);
            printf("  %zu coincident, r %g, max_depth %d: %.1f ms, %zu nodes, %zu leaves hold "
                   "them, deepest %d\n", N, deep[c].r, deep[c].D, ms, st.nodes, h.n_leaves_all,
                   st.depth);
            CHECK(h.n_leaves_all >= 1);
            CHECK_EQ_INT(h.bad_depth, 0);
            CHECK_EQ_INT(st.depth, deep[c].D);
            CHECK_LE(st.nodes, 1 + 8 * 8 * deep[c].D);
            CHECK_LE(st.point_entries, 8 * (N + 2));
        }
        insitu__octree_free(&t);
        scene_free(&s);
    }

    /* (b) N coincident particles alone: their sphere fills the root, so every cell of every
     * level overlaps all N of them. The split rule stops at depth 1 instead of ~8^max_depth
     * leaves. */
    {
        scene s;
        scene_alloc(&s, N);
        for (size_t i = 0; i < N; ++i) {
            s.pos[3 * i + 0] = 5.0;
            s.pos[3 * i + 1] = -2.0;
            s.pos[3 * i + 2] = 0.25;
            s.radius[i] = 0.5;
        }
        double t0 = insitu__now_ms();
        insitu__octree *t = build_or_fail("coincident filling", &s.ps, 8, 16);
        double ms = insitu__now_ms() - t0;
        if (t) {
            insitu__octree_stats st;
            insitu__octree_get_stats(t, &st);
            printf("  %zu coincident filling the root, max_depth 16: %.1f ms, %zu nodes, %zu "
                   "leaves, depth %d, %zu entries\n", N, ms, st.nodes, st.leaves, st.depth,
                   st.point_entries);
            CHECK_LE(st.nodes, 1 + 8 * 8 * 16);
            CHECK_EQ_INT(st.point_entries, 8 * N);  /* the sphere touches all 8 octants */
            CHECK_EQ_INT(st.max_leaf_count, N);
        }
        insitu__octree_free(&t);
        scene_free(&s);
    }

    /* (c) Coincident groups mixed into a random scene, checked in full (smaller N). */
    {
        scene s;
        scene_random(&s, 3000, SCENE_UNIFORM, 0.001, 0.01, 0xD00DULL);
        for (size_t i = 0; i < 1000; ++i) {
            size_t g = i % 2;
            s.pos[3 * i + 0] = g ? 0.25 : 0.6;
            s.pos[3 * i + 1] = g ? 0.5 : 0.6;
            s.pos[3 * i + 2] = g ? 0.75 : 0.6;
            s.radius[i] = g ? 0.003 : 1e-6;
        }
        insitu__octree *t = build_or_fail("coincident mixed", &s.ps, 8, 12);
        if (t) {
            tree_info ti;
            check_tree("coincident mixed", &s.ps, 8, 12, t, &ti);
            printf("  coincident groups in a random scene (seed 0xD00D): %zu leaves, depth %d, "
                   "%zu leaves over T\n", ti.leaves, ti.depth, ti.over_threshold);
            CHECK_EQ_INT(ti.depth, 12);
        }
        insitu__octree_free(&t);
        scene_free(&s);
    }
}

static void root_box_fits(void)
{
    for (int c = 0; c < 6; ++c) {
        uint64_t seed = 0xF17ULL + (uint64_t)c;
        scene s;
        scene_random(&s, 2000, c % 2 ? SCENE_CLUSTERED : SCENE_UNIFORM, 1e-4, 0.05, seed);
        rng r = {seed * 7 + 1};
        double scale = ldexp(1.0, (int)(rng_uniform(&r) * 60) - 30);
        double offset = (rng_uniform(&r) - 0.5) * 1e6 * scale * (c >= 3 ? 1e3 : 1.0);
        for (size_t i = 0; i < s.ps.count; ++i) {
            for (int k = 0; k < 3; ++k)
                s.pos[3 * i + k] = s.pos[3 * i + k] * scale + offset;
            if (c == 4)
                s.pos[3 * i + 2] = offset;   /* a flat scene: extent set by x and y */
            s.radius[i] *= scale;
        }
        double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
        for (size_t i = 0; i < s.ps.count; ++i)
            for (int k = 0; k < 3; ++k) {
                lo[k] = fmin(lo[k], s.pos[3 * i + k] - s.radius[i]);
                hi[k] = fmax(hi[k], s.pos[3 * i + k] + s.radius[i]);
            }
        double ext = fmax(hi[0] - lo[0], fmax(hi[1] - lo[1], hi[2] - lo[2]));
        insitu__octree *t = build_or_fail("root box", &s.ps, 8, 12);
        if (t) {
            double rmin[3], size;
            insitu__octree_root(t, rmin, &size);
            size_t outside = 0;
            for (size_t i = 0; i < s.ps.count; ++i)
                for (int k = 0; k < 3; ++k)
                    if (!(s.pos[3 * i + k] - s.radius[i] >= rmin[k] &&
                          s.pos[3 * i + k] + s.radius[i] <= rmin[k] + size))
                        outside++;
            printf("  seed 0x%llx scale %g offset %g: extent %.9g, root size %.9g (ratio - 1 = "
                   "%.3g)\n", (unsigned long long)seed, scale, offset, ext, size, size / ext - 1);
            CHECK_EQ_INT(outside, 0);
            CHECK(size >= ext);
            /* The spheres' box snapped outwards to multiples of G = 2^(ilogb(ext) - 4), and the
             * cube centred on it (octree/root_box.c, ROOT BOX): at most 2G = ext / 8 larger. */
            double g = ldexp(1.0, ilogb(ext) - 4), slo[3], shi[3], want = 0;
            for (int k = 0; k < 3; ++k) {
                slo[k] = floor(lo[k] / g) * g;
                shi[k] = ceil(hi[k] / g) * g;
                want = fmax(want, shi[k] - slo[k]);
            }
            CHECK_LE(size, ext * (1 + 0.125));
            CHECK_NEAR(size, want, 1e-9 * ext);
            for (int k = 0; k < 3; ++k)   /* centred on the snapped box */
                CHECK_NEAR(rmin[k] + size / 2, (slo[k] + shi[k]) / 2, 1e-9 * ext);
            check_tree("root box", &s.ps, 8, 12, t, NULL);
        }
        insitu__octree_free(&t);
        scene_free(&s);
    }

    /* A sphere below the resolution of its coordinate (r << ulp(1e9)): still a valid tree
     * holding it. */
    {
        scene s;
        scene_alloc(&s, 2);
        s.pos[0] = 1e9; s.pos[1] = -1e9; s.pos[2] = 3e9;
        s.pos[3] = 1e9; s.pos[4] = -1e9; s.pos[5] = 3e9;
        s.radius[0] = 1e-12;
        s.radius[1] = 2e-12;
        insitu__octree *t = build_or_fail("sub-ulp", &s.ps, 8, 12);
        if (t) {
            double rmin[3], size;
            insitu__octree_root(t, rmin, &size);
            printf("  sub-ulp spheres at 1e9: root size %g\n", size);
            CHECK(size > 0 && isfinite(size));
            for (int k = 0; k < 3; ++k)
                CHECK(rmin[k] <= s.pos[k] && rmin[k] + size >= s.pos[k]);
            check_tree("sub-ulp", &s.ps, 8, 12, t, NULL);
            insitu__octree_stats st;
            insitu__octree_get_stats(t, &st);
            CHECK(st.point_entries >= 2);
        }
        insitu__octree_free(&t);
        scene_free(&s);
    }
}

static void corrupt_expect(const char *what, const insitu__octree_gpu *g, size_t word,
                           uint32_t value, const char *needle)
{
    uint32_t *nodes = malloc(g->node_words * sizeof *nodes);
    if (!nodes)
        exit(1);
    memcpy(nodes, g->nodes, g->node_words * sizeof *nodes);
    nodes[word] = value;
    leafset ls = {0};
    insitu__msg m = {{0}};
    insitu_result res = insitu__octree_gpu_for_each_leaf(nodes, g->node_words, g->entries,
                                                         g->entry_count, collect, &ls, &m);
    CHECK_MSG(res != INSITU_OK, "%s: corrupt encoding decoded without error", what);
    CHECK_MSG(strstr(m.text, needle) != NULL, "%s: message '%s' lacks '%s'", what, m.text,
              needle);
    printf("  %s -> %s\n", what, m.text);
    leafset_free(&ls);
    free(nodes);
}

typedef struct bounds_check {
    const uint32_t *lo, *hi;
    size_t bad;
} bounds_check;

static void in_bounds(void *user, const insitu__octree_leaf *leaf)
{
    bounds_check *b = user;
    if (leaf->particles < b->lo || leaf->particles + leaf->count > b->hi || leaf->depth < 1 ||
        leaf->depth > 21 || leaf->count == 0)
        b->bad++;
    for (size_t j = 0; j < 3; ++j)
        if (leaf->depth <= 21 && leaf->coord[j] >= (UINT32_C(1) << leaf->depth))
            b->bad++;
}

static void encode_decode(void)
{
    const uint64_t seed = 0xE0C0DEULL;
    scene s;
    scene_random(&s, 4000, SCENE_CLUSTERED, 0.002, 0.02, seed);
    insitu__octree *t = build_or_fail("encode", &s.ps, 8, 12);
    if (!t) {
        scene_free(&s);
        return;
    }
    insitu__octree_gpu g;
    insitu__msg m = {{0}};
    insitu_result res = insitu__octree_encode(t, &g, &m);
    CHECK_MSG(res == INSITU_OK, "encode: %s", m.text);
    if (res != INSITU_OK) {
        insitu__octree_free(&t);
        scene_free(&s);
        return;
    }
    double rmin[3], size;
    insitu__octree_root(t, rmin, &size);
    for (int k = 0; k < 3; ++k)
        CHECK(g.root_min[k] == rmin[k]);
    CHECK(g.root_size == size);
    CHECK_EQ_INT(g.nodes[0] & 3u, 2);   /* the root's 8 slots: depth 1, refined here */

    leafset cpu = {0}, gpu = {0};
    insitu__octree_for_each_leaf(t, collect, &cpu);
    res = insitu__octree_gpu_for_each_leaf(g.nodes, g.node_words, g.entries, g.entry_count,
                                           collect, &gpu, &m);
    CHECK_MSG(res == INSITU_OK, "decode: %s", m.text);
    printf("  seed 0x%llx: %zu leaves with particles, node buffer %zu bytes, entries %zu bytes\n",
           (unsigned long long)seed, cpu.n, g.node_words * 4, g.entry_count * 4);
    CHECK(cpu.n > 100);
    CHECK_MSG(leafsets_equal(&cpu, &gpu, "encode_decode"), "decoded leaves differ");
    leafset_free(&cpu);
    leafset_free(&gpu);

    /* Find a few slots to corrupt: an internal one (not the root's), a leaf. */
    size_t internal_slot = 0, leaf_slot = 0, big_leaf_slot = 0, offset_leaf_slot = 0;
    for (size_t sl = 0; sl < g.node_words / 2; ++sl) {
        uint32_t x = g.nodes[2 * sl];
        if ((x & 3u) == 2 && !internal_slot && sl >= 8)
            internal_slot = sl;
        if ((x & 3u) == 1 && !leaf_slot)
            leaf_slot = sl;
        if ((x & 3u) == 1 && (x >> 2) >= 2 && !big_leaf_slot)
            big_leaf_slot = sl;
        if ((x & 3u) == 1 && g.nodes[2 * sl + 1] != 0 && !offset_leaf_slot)
            offset_leaf_slot = sl;
    }
    CHECK(internal_slot && leaf_slot && big_leaf_slot && offset_leaf_slot);
    size_t nint = g.node_words / 16;
    corrupt_expect("child index out of range", &g, 2 * internal_slot + 1, (uint32_t)nint,
                   "out of range");
    corrupt_expect("child index huge", &g, 2 * internal_slot + 1, UINT32_MAX, "out of range");
    corrupt_expect("cycle to the root", &g, 2 * internal_slot + 1, 0, "referenced twice");
    corrupt_expect("cycle to its own node", &g, 2 * internal_slot + 1,
                   (uint32_t)(internal_slot / 8), "referenced twice");
    corrupt_expect("leaf offset past the entries", &g, 2 * leaf_slot + 1,
                   (uint32_t)g.entry_count, "outside");
    corrupt_expect("leaf count past the entries", &g, 2 * leaf_slot,
                   1u | ((uint32_t)(g.entry_count + 1) << 2), "outside");
    /* type 3 is a leaf whose list has holes (an incremental update's): a count of 0, or a
     * list whose first word (read as its word count) does not fit, is rejected */
    corrupt_expect("type 3 with count 0", &g, 2 * leaf_slot, 3u, "with holes");
    corrupt_expect("type 3 over a list without holes", &g, 2 * big_leaf_slot,
                   3u | ((g.nodes[2 * big_leaf_slot] >> 2) << 2), "with holes");
    corrupt_expect("empty slot with payload", &g, 2 * offset_leaf_slot, 0u, "payload");
    corrupt_expect("leaf with count 0", &g, 2 * leaf_slot, 1u, "outside");
    {   /* a leaf list out of order is the same set (octree/update_lists.c, DENSE LISTS); one particle twice
         * is not a set */
        uint32_t y = g.nodes[2 * big_leaf_slot + 1];
        uint32_t *e = malloc(g.entry_count * sizeof *e);
        if (!e)
            exit(1);
        memcpy(e, g.entries, g.entry_count * sizeof *e);
        uint32_t tmp = e[y];
        e[y] = e[y + 1];
        e[y + 1] = tmp;
        leafset ls = {0}, want = {0};
        res = insitu__octree_gpu_for_each_leaf(g.nodes, g.node_words, e, g.entry_count, collect,
                                               &ls, &m);
        CHECK_MSG(res == INSITU_OK, "swapped entries: %s", m.text);
        CHECK(insitu__octree_gpu_for_each_leaf(g.nodes, g.node_words, g.entries, g.entry_count,
                                               collect, &want, &m) == INSITU_OK);
        CHECK_MSG(leafsets_equal(&ls, &want, "swapped entries"), "a list in another order decoded "
                  "to other sets");
        leafset_free(&ls);
        leafset_free(&want);
        e[y + 1] = e[y];
        res = insitu__octree_gpu_for_each_leaf(g.nodes, g.node_words, e, g.entry_count, collect,
                                               &ls, &m);
        CHECK(res != INSITU_OK);
        CHECK_MSG(strstr(m.text, "twice") != NULL, "message: %s", m.text);
        printf("  a particle twice in a list -> %s\n", m.text);
        leafset_free(&ls);
        free(e);
    }
    res = insitu__octree_gpu_for_each_leaf(g.nodes, 15, g.entries, g.entry_count, collect, &cpu,
                                           &m);
    CHECK(res != INSITU_OK && strstr(m.text, "node_words") != NULL);
    res = insitu__octree_gpu_for_each_leaf(g.nodes, g.node_words - 16 * (nint - 1), g.entries,
                                           g.entry_count, collect, &cpu, &m);
    CHECK(res != INSITU_OK);   /* truncated: the root's children point past the end */
    leafset_free(&cpu);

    /* A chain deeper than 21 levels (each node's first slot points to the next). */
    {
        size_t chain = 30;
        uint32_t *nodes = calloc(16 * chain, sizeof *nodes);
        if (!nodes)
            exit(1);
        for (size_t i = 0; i + 1 < chain; ++i) {
            nodes[16 * i] = 2u;
            nodes[16 * i + 1] = (uint32_t)(i + 1);
        }
        res = insitu__octree_gpu_for_each_leaf(nodes, 16 * chain, NULL, 0, collect, &cpu, &m);
        CHECK(res != INSITU_OK);
        CHECK_MSG(strstr(m.text, "depth") != NULL, "message: %s", m.text);
        printf("  30-level chain -> %s\n", m.text);
        free(nodes);
        leafset_free(&cpu);
    }

    /* Random corruption: never a crash, never a leaf outside the buffers. */
    {
        rng r = {seed ^ 0x5555ULL};
        uint32_t *nodes = malloc(g.node_words * sizeof *nodes);
        if (!nodes)
            exit(1);
        size_t failed = 0, trials = 3000;
        bounds_check bc = {g.entries, g.entries + g.entry_count, 0};
        for (size_t k = 0; k < trials; ++k) {
            memcpy(nodes, g.nodes, g.node_words * sizeof *nodes);
            int flips = 1 + (int)(rng_next(&r) % 3);
            for (int f = 0; f < flips; ++f) {
                size_t w = (size_t)(rng_next(&r) % g.node_words);
                if (rng_next(&r) % 2)
                    nodes[w] ^= 1u << (rng_next(&r) % 32);
                else
                    nodes[w] = (uint32_t)rng_next(&r);
            }
            m.text[0] = '\0';
            res = insitu__octree_gpu_for_each_leaf(nodes, g.node_words, g.entries,
                                                   g.entry_count, in_bounds, &bc, &m);
            if (res != INSITU_OK) {
                failed++;
                CHECK(m.text[0] != '\0');
            }
        }
        printf("  %zu random corruptions (seed 0x%llx): %zu rejected, %zu decoded\n", trials,
               (unsigned long long)(seed ^ 0x5555ULL), failed, trials - failed);
        CHECK_EQ_INT(bc.bad, 0);
        CHECK(failed > trials / 2);
        free(nodes);
    }
    insitu__octree_gpu_free(&g);
    CHECK(g.nodes == NULL && g.entries == NULL && g.node_words == 0);
    insitu__octree_free(&t);
    scene_free(&s);
}

static void far_from_origin(void)
{
    /* Coordinates and radii on a 2^-23 grid, so the scene moved by 1e9 is exactly the same
     * scene in double (ulp(1e9) = 2^-23): its tree must be exactly the same. */
    const uint64_t seed = 0xFA4ULL;
    const size_t n = 3000;
    rng r = {seed};
    scene a, b;
    scene_alloc(&a, n);
    scene_alloc(&b, n);
    for (size_t i = 0; i < n; ++i) {
        for (int k = 0; k < 3; ++k) {
            double x = ldexp(floor(ldexp(rng_uniform(&r), 23)), -23);
            a.pos[3 * i + k] = x;
            b.pos[3 * i + k] = x + 1e9;
            CHECK(b.pos[3 * i + k] - 1e9 == x);
        }
        double rr = ldexp(floor(ldexp(rng_loguniform(&r, 5e-4, 2e-3), 23)), -23);
        a.radius[i] = b.radius[i] = rr;
    }
    insitu__octree *ta = build_or_fail("origin", &a.ps, 4, 16);
    insitu__octree *tb = build_or_fail("far", &b.ps, 4, 16);
    if (ta && tb) {
        double ma[3], mb[3], sa, sb;
        insitu__octree_root(ta, ma, &sa);
        insitu__octree_root(tb, mb, &sb);
        CHECK(sa == sb);
        for (int k = 0; k < 3; ++k)
            CHECK_NEAR(mb[k] - ma[k], 1e9, 0.0);
        leafset la = {0}, lb = {0};
        insitu__octree_for_each_leaf(ta, collect, &la);
        insitu__octree_for_each_leaf(tb, collect, &lb);
        insitu__octree_stats st;
        insitu__octree_get_stats(tb, &st);
        printf("  seed 0x%llx: %zu particles at 1e9, root size %.9g, %zu leaves, depth %d, "
               "duplication %.2f\n", (unsigned long long)seed, n, sb, st.leaves, st.depth,
               (double)st.point_entries / (double)n);
        CHECK(st.depth >= 5);
        CHECK_MSG(leafsets_equal(&la, &lb, "far_from_origin"),
                  "the tree at 1e9 differs from the tree at the origin");
        check_tree("far", &b.ps, 4, 16, tb, NULL);
        leafset_free(&la);
        leafset_free(&lb);
    }
    insitu__octree_free(&ta);
    insitu__octree_free(&tb);
    scene_free(&a);
    scene_free(&b);
}

static void expect_invalid(const char *what, const insitu__particle_set *ps, int T, int D,
                           const char *needle1, const char *needle2)
{
    insitu__octree *t = (insitu__octree *)&t;   /* must be cleared on failure */
    insitu__msg m = {{0}};
    insitu_result res = insitu__octree_build(ps, T, D, &t, &m);
    CHECK_MSG(res == INSITU_ERR_INVALID_ARGUMENT, "%s: got %d", what, (int)res);
    CHECK_MSG(t == NULL, "%s: *out not cleared", what);
    CHECK_MSG(strstr(m.text, needle1) != NULL, "%s: message '%s' lacks '%s'", what, m.text,
              needle1);
    if (needle2)
        CHECK_MSG(strstr(m.text, needle2) != NULL, "%s: message '%s' lacks '%s'", what, m.text,
                  needle2);
    printf("  %s -> %s\n", what, m.text);
    if (res == INSITU_OK)
        insitu__octree_free(&t);
}

static void count_calls(void *user, const insitu__octree_leaf *leaf)
{
    (void)leaf;
    ++*(size_t *)user;
}

static void empty_and_single(void)
{
    /* No particles: a root with 8 empty children. */
    {
        insitu__particle_set ps = {0};
        insitu__octree *t = build_or_fail("empty", &ps, 8, 10);
        if (t) {
            insitu__octree_stats st;
            insitu__octree_get_stats(t, &st);
            CHECK_EQ_INT(st.nodes, 9);
            CHECK_EQ_INT(st.internal_nodes, 1);
            CHECK_EQ_INT(st.leaves, 8);
            CHECK_EQ_INT(st.empty_leaves, 8);
            CHECK_EQ_INT(st.point_entries, 0);
            size_t calls = 0;
            insitu__octree_for_each_leaf(t, count_calls, &calls);
            CHECK_EQ_INT(calls, 0);
            insitu__octree_gpu g;
            insitu__msg m = {{0}};
            CHECK(insitu__octree_encode(t, &g, &m) == INSITU_OK);
            CHECK_EQ_INT(g.node_words, 16);
            CHECK_EQ_INT(g.entry_count, 0);
            size_t nonzero = 0;
            for (size_t i = 0; i < g.node_words; ++i)
                nonzero += g.nodes[i] != 0;
            CHECK_EQ_INT(nonzero, 0);
            CHECK(insitu__octree_gpu_for_each_leaf(g.nodes, g.node_words, g.entries,
                                                   g.entry_count, count_calls, &calls,
                                                   &m) == INSITU_OK);
            CHECK_EQ_INT(calls, 0);
            printf("  empty: %zu nodes, encoding %zu words\n", st.nodes, g.node_words);
            insitu__octree_gpu_free(&g);
        }
        insitu__octree_free(&t);
        insitu__octree_free(&t);   /* NULL is fine */
    }

    /* One particle: the root is split anyway; the sphere, inscribed in the root cube, touches
     * all 8 octants at the centre. */
    {
        scene s;
        scene_alloc(&s, 1);
        s.pos[0] = 1.0; s.pos[1] = 2.0; s.pos[2] = -3.0;
        s.radius[0] = 0.5;
        insitu__octree *t = build_or_fail("single", &s.ps, 8, 10);
        if (t) {
            insitu__octree_stats st;
            insitu__octree_get_stats(t, &st);
            CHECK_EQ_INT(st.internal_nodes, 1);
            CHECK_EQ_INT(st.leaves, 8);
            CHECK_EQ_INT(st.empty_leaves, 0);
            CHECK_EQ_INT(st.point_entries, 8);
            CHECK_EQ_INT(st.depth, 1);
            check_tree("single", &s.ps, 8, 10, t, NULL);
        }
        insitu__octree_free(&t);
        /* Off-centre in a box set by a second, tiny particle: the big one is in exactly the
         * children it overlaps, the tiny one in one. */
        scene_free(&s);
        scene_alloc(&s, 2);
        s.pos[0] = 0.3; s.pos[1] = 0.3; s.pos[2] = 0.3;
        s.radius[0] = 0.3;
        s.pos[3] = 1.0; s.pos[4] = 1.0; s.pos[5] = 1.0;
        s.radius[1] = 1e-3;
        t = build_or_fail("two", &s.ps, 1, 1);
        if (t) {
            insitu__octree_stats st;
            insitu__octree_get_stats(t, &st);
            CHECK_EQ_INT(st.leaves, 8);
            CHECK_EQ_INT(st.depth, 1);
            printf("  two particles, T 1, max_depth 1: %zu entries, %zu empty leaves\n",
                   st.point_entries, st.empty_leaves);
            CHECK(st.point_entries >= 2 && st.point_entries < 9);
            check_tree("two", &s.ps, 1, 1, t, NULL);
        }
        insitu__octree_free(&t);
        scene_free(&s);
    }

    /* Bad input, named in the message. */
    {
        scene s;
        scene_alloc(&s, 3);
        for (size_t i = 0; i < 3; ++i) {
            s.pos[3 * i] = (double)i;
            s.radius[i] = 0.1;
        }
        expect_invalid("threshold 0", &s.ps, 0, 10, "leaf_threshold", "0");
        expect_invalid("threshold -3", &s.ps, -3, 10, "leaf_threshold", "-3");
        expect_invalid("max_depth 0", &s.ps, 8, 0, "max_depth", "0");
        expect_invalid("max_depth 22", &s.ps, 8, 22, "max_depth", "22");
        s.pos[4] = NAN;
        expect_invalid("NaN position", &s.ps, 8, 10, "particle 1", "nan");
        s.pos[4] = INFINITY;
        expect_invalid("Inf position", &s.ps, 8, 10, "particle 1", "inf");
        s.pos[4] = 0.0;
        s.radius[2] = 0.0;
        expect_invalid("zero radius", &s.ps, 8, 10, "particle 2", "radius 0");
        s.radius[2] = -1.5;
        expect_invalid("negative radius", &s.ps, 8, 10, "particle 2", "-1.5");
        s.radius[2] = NAN;
        expect_invalid("NaN radius", &s.ps, 8, 10, "particle 2", "nan");
        s.radius[2] = INFINITY;
        expect_invalid("Inf radius", &s.ps, 8, 10, "particle 2", "inf");
        s.radius[2] = 0.1;
        s.pos[0] = -1e308;
        s.pos[3] = 1e308;
        expect_invalid("extent overflows", &s.ps, 8, 10, "too large", NULL);
        s.pos[0] = 0.0;
        s.pos[3] = 1.0;
        expect_invalid("NULL set", NULL, 8, 10, "NULL", NULL);
        s.ps.radius = NULL;
        expect_invalid("NULL radius", &s.ps, 8, 10, "NULL", NULL);
        s.ps.radius = s.radius;
        insitu__msg m = {{0}};
        CHECK(insitu__octree_build(&s.ps, 8, 10, NULL, &m) == INSITU_ERR_INVALID_ARGUMENT);
        /* Valid again, at both ends of max_depth. */
        insitu__octree *t = build_or_fail("max_depth 21", &s.ps, 1, 21);
        insitu__octree_free(&t);
        t = build_or_fail("max_depth 1", &s.ps, 1, 1);
        insitu__octree_free(&t);
        scene_free(&s);
    }
}


/* leaf_threshold = auto: the sizes at a coarser threshold computed from a fine tree equal a
 * real build's at that threshold, and the pick is the smallest threshold that fits. */
static void auto_threshold(void)
{
    static const int fine[2] = {1, 8}, coarse[6] = {8, 12, 16, 32, 64, 1000};
    for (int kind = 0; kind < 2; ++kind)
        for (int sc = 0; sc < 3; ++sc) {
            scene s;
            size_t n = sc == 0 ? 300 : sc == 1 ? 5000 : 40000;
            scene_random(&s, n, kind, 0.002, sc == 2 ? 0.01 : 0.08, 0x5A17u + 31u * (uint64_t)sc + (uint64_t)kind);
            for (int f = 0; f < 2; ++f) {
                insitu__octree *tf = build_or_fail("fine", &s.ps, fine[f], 12);
                if (!tf)
                    continue;
                for (int c = 0; c < 6; ++c) {
                    if (coarse[c] < fine[f])
                        continue;
                    insitu__octree *tc = build_or_fail("coarse", &s.ps, coarse[c], 12);
                    if (!tc)
                        continue;
                    size_t nw, ew, nw2, ew2;
                    insitu__octree_gpu_sizes(tc, &nw, &ew);
                    insitu__octree_sizes_at(tf, coarse[c], &nw2, &ew2);
                    if (nw != nw2 || ew != ew2)
                        fprintf(stderr, "kind %d n %zu: fine %d -> %d: sizes_at %zu/%zu words, a "
                                "build %zu/%zu\n", kind, n, fine[f], coarse[c], nw2, ew2, nw, ew);
                    CHECK(nw == nw2 && ew == ew2);
                    insitu__octree_free(&tc);
                }
                /* below the tree's own threshold: nothing */
                size_t nw = 1, ew = 1;
                insitu__octree_sizes_at(tf, fine[f] - 1, &nw, &ew);
                CHECK(nw == 0 && ew == 0);
                insitu__octree_free(&tf);
            }
            /* The pick: the smallest of 8, 16, 32, 64 within the budget (64 if none). */
            size_t bytes[4];
            static const int cand[4] = {8, 16, 32, 64};
            for (int c = 0; c < 4; ++c) {
                insitu__octree *t = build_or_fail("candidate", &s.ps, cand[c], 16);
                size_t nw = 0, ew = 0;
                insitu__octree_gpu_sizes(t, &nw, &ew);
                bytes[c] = 4 * (nw + ew);
                insitu__octree_free(&t);
            }
            for (int want = 0; want < 5; ++want) {
                /* a budget just fitting candidate `want` (none for want == 4) */
                size_t budget = want < 4 ? bytes[want] : 0;
                int expect = 64;
                for (int c = 0; c < 4; ++c)
                    if (bytes[c] <= budget) {
                        expect = cand[c];
                        break;
                    }
                insitu__octree *t = NULL;
                insitu__msg m = {{0}};
                size_t tb = 0;
                CHECK(insitu__octree_build_auto(&s.ps, 16, budget, 1 + want % 2, 0, &t, &tb, &m) == INSITU_OK);
                CHECK_EQ_INT(insitu__octree_threshold(t), expect);
                size_t nw = 0, ew = 0;
                insitu__octree_gpu_sizes(t, &nw, &ew);
                CHECK(tb == 4 * (nw + ew));
                insitu__octree_free(&t);
            }
            scene_free(&s);
        }
}

CHECK_MAIN({"invariants_random", invariants_random}, {"coincident_max_depth", coincident_max_depth},
           {"root_box_fits", root_box_fits}, {"encode_decode", encode_decode},
           {"far_from_origin", far_from_origin}, {"empty_and_single", empty_and_single},
           {"auto_threshold", auto_threshold})
