/* test_octree_build.c -- the octree build against a plain reference build, word for word.
 *
 * The octree's build is tuned (Morton order at the top, local index-ordered copies below 4096
 * particles, an AVX2 child-mask pass); what it produces is fixed by the rules in
 * octree/octree_int.h (MEMBERSHIP, CPU TREE) plus the order the blocks and lists are laid out in, which the GPU encoding
 * carries: depth first, a node's 8 children in one block appended when it splits, the
 * children that are leaves at once (count <= T or at max_depth) written in child order right
 * after the split, the others built from the last child to the first. The reference here
 * builds that with the canonical membership test written out independently, from ascending
 * lists, and the library's encoding must equal it in every node word and entry. */
#define _GNU_SOURCE 1          /* sched_setaffinity, CPU_SET */
#include "util.h"
#include "params.h"
#include "scene.h"
#include "parallel.h"
#include "octree/octree.h"
#include "testing.h"

#include "check.h"

#include <sched.h>
#include <stdint.h>

typedef struct rng {
    uint64_t s;
} rng;

static uint64_t rng_next(rng *r)
{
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

typedef struct u32buf {
    uint32_t *v;
    size_t n, cap;
} u32buf;

static void buf_push(u32buf *b, uint32_t x)
{
    if (b->n == b->cap) {
        b->cap = b->cap ? 2 * b->cap : 1024;
        b->v = realloc(b->v, b->cap * sizeof *b->v);
        if (!b->v) {
            fprintf(stderr, "out of memory\n");
            exit(1);
        }
    }
    b->v[b->n++] = x;
}

/* The canonical membership test (octree/octree_int.h, MEMBERSHIP). */
static bool in_cell(const insitu__particle_set *ps, size_t i, const double rmin[3], double size,
                    int depth, const uint32_t q[3])
{
    double cell = ldexp(size, -depth), d[3];
    for (int k = 0; k < 3; ++k) {
        double p = ps->pos[3 * i + k] - rmin[k];
        double lo = (double)q[k] * cell, hi = (double)(q[k] + 1) * cell;
        d[k] = p < lo ? lo - p : (p > hi ? p - hi : 0.0);
    }
    double r = ps->radius[i];
    return d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= r * r;
}

typedef struct rtask {
    size_t slot;               /* GPU slot of the node */
    int depth;
    uint32_t q[3];
    uint32_t *list;            /* ascending particle indices in its cell, malloc'd */
    size_t n;
} rtask;

static void child_q(const uint32_t q[3], unsigned ch, uint32_t out[3])
{
    for (int k = 0; k < 3; ++k)
        out[k] = 2u * q[k] + ((ch >> k) & 1u);
}

static void ref_leaf(u32buf *nodes, u32buf *entries, size_t slot, const uint32_t *list, size_t n)
{
    if (n > 0) {
        nodes->v[2 * slot] = 1u | (uint32_t)n << 2;
        nodes->v[2 * slot + 1] = (uint32_t)entries->n;
        for (size_t j = 0; j < n; ++j)
            buf_push(entries, list[j]);
    }
}

/* The reference encoding of the tree of ps (with the library's root box). */
static void ref_build(const insitu__particle_set *ps, const double rmin[3], double size, int T,
                      int D, u32buf *nodes, u32buf *entries)
{
    size_t blocks = 0;
    rtask stack[8 * 24];
    int sp = 0;
    rtask root = {SIZE_MAX, 0, {0, 0, 0}, malloc((ps->count + 1) * sizeof(uint32_t)), ps->count};
    for (size_t i = 0; i < ps->count; ++i)
        root.list[i] = (uint32_t)i;
    stack[sp++] = root;
    while (sp > 0) {
        rtask tk = stack[--sp];
        uint32_t *cl[8];
        size_t cn[8], sum = 0;
        for (unsigned ch = 0; ch < 8; ++ch) {
            uint32_t cq[3];
            child_q(tk.q, ch, cq);
            cl[ch] = malloc((tk.n + 1) * sizeof(uint32_t));
            cn[ch] = 0;
            for (size_t j = 0; j < tk.n; ++j)
                if (in_cell(ps, tk.list[j], rmin, size, tk.depth + 1, cq))
                    cl[ch][cn[ch]++] = tk.list[j];
            sum += cn[ch];
        }
        if (tk.depth > 0 && !(sum + 4 * (size_t)T < 4 * tk.n)) {
            ref_leaf(nodes, entries, tk.slot, tk.list, tk.n);
        } else {
            size_t b = blocks++;
            if (tk.slot != SIZE_MAX) {
                nodes->v[2 * tk.slot] = 2u;
                nodes->v[2 * tk.slot + 1] = (uint32_t)b;
            }
            for (int w = 0; w < 16; ++w)
                buf_push(nodes, 0u);
            for (unsigned ch = 0; ch < 8; ++ch) {
                if (cn[ch] <= (size_t)T || tk.depth + 1 >= D) {
                    ref_leaf(nodes, entries, 8 * b + ch, cl[ch], cn[ch]);
                    continue;
                }
                rtask c = {8 * b + ch, tk.depth + 1, {0, 0, 0}, cl[ch], cn[ch]};
                child_q(tk.q, ch, c.q);
                cl[ch] = NULL;
                stack[sp++] = c;
            }
        }
        for (unsigned ch = 0; ch < 8; ++ch)
            free(cl[ch]);
        free(tk.list);
    }
}

typedef struct bscene {
    const char *name;
    size_t n;
    int T, D;
} bscene;

static insitu__particle_set make_scene(int kind, size_t n, uint64_t seed)
{
    insitu__particle_set ps;
    memset(&ps, 0, sizeof ps);
    ps.count = n;
    ps.pos = malloc((3 * n + 3) * sizeof(double));
    ps.radius = malloc((n + 1) * sizeof(double));
    double *pos = (double *)ps.pos, *rad = (double *)ps.radius;
    rng r = {seed};
    double bc[5][3], bs[5];
    for (int b = 0; b < 5; ++b) {
        for (int k = 0; k < 3; ++k)
            bc[b][k] = 0.2 + 0.6 * rng_uniform(&r);
        bs[b] = 0.04 + 0.08 * rng_uniform(&r);
    }
    for (size_t i = 0; i < n; ++i) {
        int b = (int)(rng_uniform(&r) * 5) % 5;
        for (int k = 0; k < 3; ++k) {
            double x;
            switch (kind) {
            case 0: x = fmin(fmax(bc[b][k] + bs[b] * rng_normal(&r), 0.0), 1.0); break;
            case 1: x = rng_uniform(&r); break;
            case 2: x = i % 3 ? 0.5 : rng_uniform(&r); break;         /* 2/3 coincident */
            case 4: x = (double)(rng_next(&r) % 33) / 32.0; break;  /* on a dyadic lattice */
            default: x = 1e6 + 1e-3 * rng_uniform(&r); break;          /* far from 0 */
            }
            pos[3 * i + k] = x;
        }
        switch (kind) {
        case 0: rad[i] = 0.004 * pow(5.0, rng_uniform(&r)); break;   /* the bench scene's */
        case 1: rad[i] = 1e-4 * pow(300.0, rng_uniform(&r)); break;
        case 2: rad[i] = i % 3 ? 1e-4 : 0.01; break;
        case 4: rad[i] = (double)(1 + rng_next(&r) % 8) / 64.0; break;
        default: rad[i] = 1e-6 * pow(20.0, rng_uniform(&r)); break;
        }
    }
    return ps;
}

static void free_scene(insitu__particle_set *ps)
{
    free((void *)ps->pos);
    free((void *)ps->radius);
}

/* Builds ps with the library and compares its encoding with want (node words, entries). */
static bool same_encoding(const char *what, const insitu__particle_set *ps, int T, int D,
                          const u32buf *nodes, const u32buf *entries, insitu__octree_gpu *out)
{
    insitu__octree *t = NULL;
    insitu__msg m;
    insitu_result res = insitu__octree_build(ps, T, D, &t, &m);
    CHECK_MSG(res == INSITU_OK, "%s: build: %s", what, m.text);
    if (res != INSITU_OK)
        return false;
    res = insitu__octree_encode(t, out, &m);
    insitu__octree_free(&t);
    CHECK_MSG(res == INSITU_OK, "%s: encode: %s", what, m.text);
    if (res != INSITU_OK)
        return false;
    bool ok = true;
    if (out->node_words != nodes->n || out->entry_count != entries->n) {
        CHECK_MSG(false, "%s: %zu node words and %zu entries, want %zu and %zu", what,
                  out->node_words, out->entry_count, nodes->n, entries->n);
        ok = false;
    }
    for (size_t w = 0; ok && w < nodes->n; ++w)
        if (out->nodes[w] != nodes->v[w]) {
            CHECK_MSG(false, "%s: node word %zu is %u, want %u", what, w, out->nodes[w],
                      nodes->v[w]);
            ok = false;
        }
    for (size_t w = 0; ok && w < entries->n; ++w)
        if (out->entries[w] != entries->v[w]) {
            CHECK_MSG(false, "%s: entry %zu is %u, want %u", what, w, out->entries[w],
                      entries->v[w]);
            ok = false;
        }
    return ok;
}

static const struct {
    const char *name;
    int kind;
    size_t n;
    int T, D;
    uint64_t seed;
} cases[] = {
    {"bench scene, 30000, T 64", 0, 30000, 64, 16, 11},
    {"bench scene, 12000, T 8", 0, 12000, 8, 16, 12},
    {"bench scene, 3000, T 1, max_depth 5", 0, 3000, 1, 5, 13},
    {"uniform, 9000, radii 1e-4 .. 0.03, T 4", 1, 9000, 4, 21, 14},
    {"2/3 coincident, 7000 (one leaf of 4666 at max_depth), T 8", 2, 7000, 8, 12, 15},
    {"far from the origin, 5000, T 16", 3, 5000, 16, 21, 16},
    {"4097 (one over the local copy size), T 2", 0, 4097, 2, 16, 17},
    {"1 particle", 0, 1, 1, 16, 18},
    /* Dyadic centres and radii: distances and squares are exact, so spheres touching a cell's
     * face, edge or corner tie (d^2 == r^2) and the test's <= decides. */
    {"lattice, 6000, exact ties, T 8", 4, 6000, 8, 8, 19},
    {"lattice, 800, exact ties, T 1", 4, 800, 1, 10, 20},
};

/* simd: insitu__octree_set_simd's level (2 the default, 1 AVX2 at most, 0 scalar). */
static void run_cases(int simd)
{
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; ++c) {
        insitu__particle_set ps = make_scene(cases[c].kind, cases[c].n, cases[c].seed);
        insitu__octree *t = NULL;
        insitu__msg m;
        if (insitu__octree_build(&ps, cases[c].T, cases[c].D, &t, &m) != INSITU_OK) {
            CHECK_MSG(false, "%s: build: %s", cases[c].name, m.text);
            free_scene(&ps);
            continue;
        }
        double rmin[3], size;
        insitu__octree_root(t, rmin, &size);
        insitu__octree_free(&t);
        u32buf nodes = {0}, entries = {0};
        ref_build(&ps, rmin, size, cases[c].T, cases[c].D, &nodes, &entries);
        insitu__octree_gpu g;
        insitu__octree_set_simd(simd);
        bool ok = same_encoding(cases[c].name, &ps, cases[c].T, cases[c].D, &nodes, &entries, &g);
        insitu__octree_set_simd(2);
        printf("  %s%s: %zu node words, %zu entries (%.2f per particle): %s\n", cases[c].name,
               simd == 0 ? " (scalar pass)" : simd == 1 ? " (AVX2 pass at most)" : "", nodes.n, entries.n,
               (double)entries.n / (double)cases[c].n, ok ? "identical" : "DIFFERENT");
        insitu__octree_gpu_free(&g);
        free(nodes.v);
        free(entries.v);
        free_scene(&ps);
    }
}

/* The build as it runs (the AVX-512 pass where the CPU has it, else AVX2). */
static void matches_reference(void)
{
    run_cases(2);
}

/* The AVX2 pass (the default where the CPU has no AVX-512), bit for bit the same. */
static void avx2_matches_reference(void)
{
    run_cases(1);
}

/* The scalar child-mask pass, which the vector ones must match bit for bit. */
static void scalar_matches_reference(void)
{
    run_cases(0);
}

/* ------------------------------------------------------------------ threaded builds
 * insitu__octree_build_threads must give the same tree for every thread count: the
 * encoding word for word the reference's, and the CPU tree node for node (every field,
 * the ones the incremental update reads included) the 1-thread build's. Sets of at least
 * 60,000 particles, so that 3 threads run (a build gives a thread ~20,000 particles), with
 * several jobs per thread of every size (clustered, uniform, coincident, ties). */
static const struct {
    const char *name;
    int kind;
    size_t n;
    int T, D;
    uint64_t seed;
} tcases[] = {
    {"bench scene, 150000, T 64", 0, 150000, 64, 16, 31},
    {"bench scene, 61000, T 8", 0, 61000, 8, 16, 32},
    {"uniform, 80000, radii 1e-4 .. 0.03, T 4", 1, 80000, 4, 21, 33},
    {"2/3 coincident, 66000, T 8", 2, 66000, 8, 12, 34},
    {"far from the origin, 64000, T 16", 3, 64000, 16, 21, 35},
    {"lattice, 70000, exact ties, T 8", 4, 70000, 8, 8, 36},
};

static bool same_as(const char *what, int threads, const insitu__particle_set *ps, int T, int D,
                    const insitu__octree *want, const u32buf *nodes, const u32buf *entries)
{
    insitu__octree *t = NULL;
    insitu__msg m;
    insitu_result res = insitu__octree_build_threads(ps, T, D, threads, &t, &m);
    CHECK_MSG(res == INSITU_OK, "%s, %d threads: build: %s", what, threads, m.text);
    if (res != INSITU_OK)
        return false;
    bool ok = insitu__octree_same(t, want);
    CHECK_MSG(ok, "%s: the %d-thread CPU tree differs from the 1-thread one", what, threads);
    insitu__octree_gpu g;
    res = insitu__octree_encode(t, &g, &m);
    insitu__octree_free(&t);
    CHECK_MSG(res == INSITU_OK, "%s: encode: %s", what, m.text);
    if (res != INSITU_OK)
        return false;
    if (g.node_words != nodes->n || g.entry_count != entries->n) {
        CHECK_MSG(false, "%s, %d threads: %zu node words and %zu entries, want %zu and %zu",
                  what, threads, g.node_words, g.entry_count, nodes->n, entries->n);
        ok = false;
    }
    for (size_t w = 0; ok && w < nodes->n; ++w)
        if (g.nodes[w] != nodes->v[w]) {
            CHECK_MSG(false, "%s, %d threads: node word %zu is %u, want %u", what, threads, w,
                      g.nodes[w], nodes->v[w]);
            ok = false;
        }
    for (size_t w = 0; ok && w < entries->n; ++w)
        if (g.entries[w] != entries->v[w]) {
            CHECK_MSG(false, "%s, %d threads: entry %zu is %u, want %u", what, threads, w,
                      g.entries[w], entries->v[w]);
            ok = false;
        }
    insitu__octree_gpu_free(&g);
    return ok;
}

/* Every case with 1, 2 and 3 threads; limit >= 0: builds may start only that many threads
 * of their own (as if pthread_create failed for the others). */
static void run_thread_cases(int limit, size_t first, size_t last)
{
    if (limit >= 0)
        insitu__octree_set_thread_limit(limit);
    for (size_t c = first; c <= last && c < sizeof tcases / sizeof tcases[0]; ++c) {
        insitu__particle_set ps = make_scene(tcases[c].kind, tcases[c].n, tcases[c].seed);
        insitu__octree *one = NULL;
        insitu__msg m;
        if (insitu__octree_build_threads(&ps, tcases[c].T, tcases[c].D, 1, &one, &m) != INSITU_OK) {
            CHECK_MSG(false, "%s: build: %s", tcases[c].name, m.text);
            free_scene(&ps);
            continue;
        }
        double rmin[3], size;
        insitu__octree_root(one, rmin, &size);
        u32buf nodes = {0}, entries = {0};
        ref_build(&ps, rmin, size, tcases[c].T, tcases[c].D, &nodes, &entries);
        bool ok = true;
        for (int th = 1; th <= 3; ++th)
            ok &= same_as(tcases[c].name, th, &ps, tcases[c].T, tcases[c].D, one, &nodes,
                          &entries);
        printf("  %s%s: %zu node words, %zu entries, 1 2 3 threads: %s\n", tcases[c].name,
               limit >= 0 ? " (threads fail to start)" : "", nodes.n, entries.n,
               ok ? "identical" : "DIFFERENT");
        insitu__octree_free(&one);
        free(nodes.v);
        free(entries.v);
        free_scene(&ps);
    }
    insitu__octree_set_thread_limit(64);
}

static void threads_match_reference(void)
{
    run_thread_cases(-1, 0, SIZE_MAX);
    insitu__octree_set_simd(0);        /* the scalar pass in pieces, one scatter */
    printf("  scalar pass:\n");
    run_thread_cases(-1, 0, 0);
    insitu__octree_set_simd(2);
}

/* No thread starts, or one of two: the calling thread does the rest, same tree. Then the
 * threads run out of memory in every job they take: the calling thread redoes them. */
static void thread_start_fails(void)
{
    run_thread_cases(0, 0, 1);
    run_thread_cases(1, 0, 0);
    insitu__octree_set_worker_oom(1);
    printf("  threads out of memory:\n");
    run_thread_cases(-1, 0, 1);
    insitu__octree_set_worker_oom(0);
}

/* Bad particles found by the threads' checks: the error of a 1-thread build, word for word
 * (the first bad particle is named), for a NaN centre and a zero radius late in the set. */
static void threads_bad_particle(void)
{
    for (int what = 0; what < 2; ++what) {
        insitu__particle_set ps = make_scene(0, 90000, 41);
        if (what == 0)
            ((double *)ps.pos)[3 * 70001 + 1] = NAN;
        else
            ((double *)ps.radius)[88888] = 0.0;
        ((double *)ps.radius)[89999] = -1.0;    /* a later one, not the one named */
        insitu__msg m1, m3;
        insitu__octree *t = NULL;
        insitu_result r1 = insitu__octree_build_threads(&ps, 64, 16, 1, &t, &m1);
        insitu_result r3 = insitu__octree_build_threads(&ps, 64, 16, 3, &t, &m3);
        CHECK_MSG(r1 == INSITU_ERR_INVALID_ARGUMENT && r3 == r1, "results %d and %d, want %d",
                  (int)r1, (int)r3, (int)INSITU_ERR_INVALID_ARGUMENT);
        CHECK_MSG(!strcmp(m1.text, m3.text), "1 thread: '%s', 3 threads: '%s'", m1.text, m3.text);
        CHECK_MSG(strstr(m3.text, what == 0 ? "particle 70001" : "particle 88888"),
                  "message '%s'", m3.text);
        CHECK(t == NULL);
        printf("  %s\n", m3.text);
        free_scene(&ps);
    }
}

/* auto: the CPUs of the affinity mask, at most 8; pinned to one CPU, one thread. */
static void auto_threads_affinity(void)
{
    int a = insitu__octree_auto_threads();
    CHECK_MSG(a >= 1 && a <= 8, "auto threads %d, want 1 .. 8", a);
    cpu_set_t old, one;
    /* Linux, where this test is built: the call must work (a failure is a failure, not a
     * case left out) */
    CHECK(sched_getaffinity(0, sizeof old, &old) == 0);
    int cpu = 0;
    while (cpu < CPU_SETSIZE && !CPU_ISSET(cpu, &old))
        ++cpu;
    CPU_ZERO(&one);
    CPU_SET(cpu, &one);
    CHECK(sched_setaffinity(0, sizeof one, &one) == 0);
    int pinned = insitu__octree_auto_threads();
    CHECK_MSG(pinned == 1, "pinned to CPU %d: auto threads %d, want 1", cpu, pinned);
    CHECK(sched_setaffinity(0, sizeof old, &old) == 0);
    printf("  auto: %d threads (%d CPUs in the mask), pinned: %d\n", a, CPU_COUNT(&old), pinned);
}

/* [render] build_threads: auto or 1 .. 64; anything else an error naming the key. */
static void build_threads_param(void)
{
    static const char *base = "[camera c]\nposition = 0, 0, 3\nlook_at = 0, 0, 0\n[grid]\n[render]\n";
    static const struct {
        const char *value;
        int want;              /* -1: an error */
    } v[] = {{"auto", 0}, {"AUTO", 0}, {"1", 1}, {"3", 3}, {"64", 64}, {"0", -1}, {"65", -1},
             {"-2", -1}, {"two", -1}, {"2.5", -1}, {"", -1}};
    for (size_t i = 0; i < sizeof v / sizeof v[0]; ++i) {
        char text[512];
        snprintf(text, sizeof text, "%sbuild_threads = %s\n", base, v[i].value);
        insitu__config cfg;
        insitu__msg m;
        insitu_result res = insitu__config_parse(text, "sim.ini", ".", &cfg, &m);
        if (v[i].want >= 0) {
            CHECK_MSG(res == INSITU_OK, "build_threads = '%s': %s", v[i].value, m.text);
            if (res == INSITU_OK)
                CHECK_MSG(cfg.render.build_threads == v[i].want, "build_threads = '%s': got %d, want %d",
                          v[i].value, cfg.render.build_threads, v[i].want);
        } else {
            CHECK_MSG(res == INSITU_ERR_PARAMS, "build_threads = '%s': result %d, want a params error",
                      v[i].value, (int)res);
            CHECK_MSG(strstr(m.text, "sim.ini:6:") && strstr(m.text, "build_threads") &&
                      strstr(m.text, "auto or an integer from 1 to 64"),
                      "build_threads = '%s': message '%s'", v[i].value, m.text);
        }
        if (res == INSITU_OK)
            insitu__config_free(&cfg);
    }
    /* Unset: auto, whatever the preset. */
    char text[512];
    snprintf(text, sizeof text, "%squality = high\n", base);
    insitu__config cfg;
    insitu__msg m;
    CHECK_MSG(insitu__config_parse(text, "sim.ini", ".", &cfg, &m) == INSITU_OK, "%s", m.text);
    CHECK_MSG(cfg.render.build_threads == 0, "unset: build_threads %d, want 0 (auto)",
              cfg.render.build_threads);
    insitu__config_free(&cfg);
}

/* BUILD REUSE: insitu__octree_build_reuse builds in an old tree's arrays. For 1, 2 and 3
 * threads, with and without the leaves' slack, from old trees smaller than the new one (their
 * arrays grow), larger, and of other scenes (their words differ from the new tree's): the tree
 * is the fresh build's node for node and word for word (the slack words too), the old tree is
 * consumed, and the build says it took the memory. The same when the threads run out of
 * memory (the calling thread redoes their jobs). The arrays of an old tree of far more
 * particles are not kept. Particles that fail validation leave the old tree untouched. */
static void build_reuse(void)
{
    static const struct {
        int kind;
        size_t n;
        int T;
        uint64_t seed;
    } olds[] = {{0, 2000, 8, 51}, {1, 200000, 4, 52}, {4, 70000, 8, 53}};
    static const size_t news_at[] = {0, 5};   /* tcases: the bench scene, the lattice */
    insitu__msg m;
    size_t builds = 0, differ = 0;
    for (size_t c = 0; c < sizeof news_at / sizeof news_at[0]; ++c) {
        const __typeof__(tcases[0]) *nc = &tcases[news_at[c]];
        insitu__particle_set ps = make_scene(nc->kind, nc->n, nc->seed);
        for (int oom = 0; oom < 2; ++oom)
            for (unsigned flags = 0; flags <= INSITU__BUILD_SLACK; flags += INSITU__BUILD_SLACK)
                for (int th = oom ? 2 : 1; th <= (oom ? 2 : 3); ++th) {
                    insitu__octree *fresh = NULL;
                    CHECK_MSG(insitu__octree_build_flags(&ps, nc->T, nc->D, th, flags,
                                                         &fresh, &m) == INSITU_OK, "%s", m.text);
                    insitu__octree_set_worker_oom(oom);
                    for (size_t o = 0; o < sizeof olds / sizeof olds[0]; ++o) {
                        insitu__particle_set po = make_scene(olds[o].kind, olds[o].n, olds[o].seed);
                        insitu__octree *old = NULL, *t = NULL;
                        CHECK_MSG(insitu__octree_build_flags(&po, olds[o].T, 16, 2, flags ^ 1u, &old,
                                                             &m) == INSITU_OK, "%s", m.text);
                        insitu_result res = insitu__octree_build_reuse(&ps, nc->T, nc->D, th,
                                                                       flags, &old, &t, &m);
                        CHECK_MSG(res == INSITU_OK, "%s: %s", nc->name, m.text);
                        CHECK_MSG(old == NULL, "%s: the old tree was not consumed", nc->name);
                        CHECK_MSG(insitu__octree_reused(t), "%s, %d threads, old tree %zu: its "
                                  "memory not taken", nc->name, th, o);
                        differ += !insitu__octree_same(t, fresh);
                        CHECK_MSG(insitu__octree_same(t, fresh), "%s, %d threads, flags %u, old "
                                  "tree %zu%s: differs from the fresh build", nc->name, th,
                                  flags, o, oom ? ", threads out of memory" : "");
                        insitu__octree_free(&t);
                        insitu__octree_free(&old);
                        free_scene(&po);
                        ++builds;
                    }
                    insitu__octree_set_worker_oom(0);
                    insitu__octree_free(&fresh);
                }
        free_scene(&ps);
    }
    /* An old tree of 40 times the particles: its arrays are not kept (they would stay that
     * large), and the tree is still the fresh build's. */
    {
        insitu__particle_set big = make_scene(1, 200000, 52), small = make_scene(0, 5000, 57);
        insitu__octree *old = NULL, *t = NULL, *fresh = NULL;
        CHECK(insitu__octree_build_threads(&big, 4, 16, 2, &old, &m) == INSITU_OK);
        CHECK(insitu__octree_build_threads(&small, 64, 16, 1, &fresh, &m) == INSITU_OK);
        CHECK(insitu__octree_build_reuse(&small, 64, 16, 1, 0, &old, &t, &m) == INSITU_OK);
        CHECK(old == NULL);
        CHECK_MSG(!insitu__octree_reused(t), "the arrays of a tree of 40x the particles were kept");
        CHECK(insitu__octree_same(t, fresh));
        insitu__octree_free(&t);
        insitu__octree_free(&fresh);
        free_scene(&big);
        free_scene(&small);
    }
    /* A fresh build says it took nothing. */
    insitu__particle_set ps = make_scene(0, 90000, 41);
    insitu__octree *old = NULL, *t = NULL, *again = NULL;
    CHECK(insitu__octree_build_threads(&ps, 64, 16, 2, &old, &m) == INSITU_OK);
    CHECK(!insitu__octree_reused(old));
    /* Bad particles: the error of a build, and the old tree as it was. */
    ((double *)ps.pos)[3 * 70001 + 1] = NAN;
    for (int th = 1; th <= 2; ++th) {
        insitu_result res = insitu__octree_build_reuse(&ps, 64, 16, th, 0, &old, &t, &m);
        CHECK_MSG(res == INSITU_ERR_INVALID_ARGUMENT && strstr(m.text, "particle 70001"),
                  "%d threads: result %d, '%s'", th, (int)res, m.text);
        CHECK(t == NULL && old != NULL);
    }
    ((double *)ps.pos)[3 * 70001 + 1] = 0.5;
    insitu__particle_set po = make_scene(0, 90000, 41);
    CHECK(insitu__octree_build_threads(&po, 64, 16, 2, &again, &m) == INSITU_OK);
    CHECK_MSG(insitu__octree_same(old, again), "the old tree changed under a refused build");
    /* No old tree: a fresh build. */
    insitu__octree *none = NULL;
    CHECK(insitu__octree_build_reuse(&po, 64, 16, 2, 0, &none, &t, &m) == INSITU_OK);
    CHECK(!insitu__octree_reused(t) && insitu__octree_same(t, again));
    printf("  %zu builds in old trees' memory, %zu differ from the fresh builds; bad particles "
           "leave the old tree\n", builds, differ);
    insitu__octree_free(&t);
    insitu__octree_free(&old);
    insitu__octree_free(&again);
    free_scene(&ps);
    free_scene(&po);
}

CHECK_MAIN({"matches_reference", matches_reference},
           {"avx2_matches_reference", avx2_matches_reference},
           {"scalar_matches_reference", scalar_matches_reference},
           {"threads_match_reference", threads_match_reference},
           {"thread_start_fails", thread_start_fails},
           {"threads_bad_particle", threads_bad_particle},
           {"auto_threads_affinity", auto_threads_affinity},
           {"build_threads_param", build_threads_param}, {"build_reuse", build_reuse})
