/* octree.c -- the point octree: build, GPU encoding, decoding (DESIGN.md "The octree").
 *
 * ROOT BOX. A function of the particle set alone (so an updated tree can equal a fresh build)
 * that stays put while particles move a little. In double: lo = min(c - r), hi = max(c + r)
 * per axis, ext = max(hi - lo); G = 2^(ilogb(ext) - 4) (1/16 to 1/32 of ext); the box
 * [floor(lo / G) G, ceil(hi / G) G] per axis, and the cube of its largest side centred on it:
 * root_size = max(side), root_min = box centre - root_size / 2, all multiples of G / 2, so
 * exact (a scene moved by a multiple of G builds the same tree), at most 2G = ext / 8 larger
 * than the spheres' extent. The box changes only when lo or hi crosses a multiple of G or ext
 * crosses a power of two; insitu__octree_update then leaves the tree alone and the caller
 * rebuilds (every cell boundary moves: nothing of the old tree survives). Why not keep a
 * grown box between steps: then the tree would depend on history, and a fresh build (a
 * restart, a second renderer) would give a different tree and different pixels. When G is
 * below the coordinates' resolution (|coordinate| / G >= 2^52) the box is not snapped. If a
 * sphere still pokes out, the cube is grown until all fit. An update given the changed slots
 * (insitu__octree_update_listed) keeps the root without a pass over all particles when no
 * changed sphere made a face of the spheres' box or its smallest radius before, none reaches
 * past them now, and the first cube tried fitted every centre (listed_root_same); otherwise
 * the box is found again from all of them.
 * Zero particles: root_min = 0, size = 1, and the root's 8 children are empty leaves.
 *
 * MEMBERSHIP (the one overlap test, used everywhere, relative to root_min in double):
 *   p    = c - root_min                       (per axis)
 *   cell = ldexp(root_size, -depth)
 *   lo   = (double)coord * cell,  hi = (double)(coord + 1) * cell
 *   d    = p < lo ? lo - p : (p > hi ? p - hi : 0)
 *   particle in node  <=>  dx*dx + dy*dy + dz*dz <= r*r   (summed x, y, z, left to right)
 * A particle is in every leaf its sphere overlaps by this test, and in no other leaf.
 *
 * SPLITTING. The root (depth 0) is always split, so leaves are at depth >= 1. A node at
 * depth d >= 1 holding n particles stays a leaf when n <= T (leaf_threshold) or d == max_depth.
 * Otherwise its 8 children's counts n_c are computed, and it is split only if
 *     sum(n_c) / 4 + T < n.
 * Why: a ray that crosses a cube crosses a given octant with probability 1/4 on average (the
 * ratio of their surface areas, Cauchy), so a split turns the n entries a ray reads in that
 * box into sum(n_c)/4 on average, at the price of visiting more leaves, priced at T entries
 * (the budget the caller set per leaf). Without this rule, wherever more than T spheres
 * overlap one point (the cores of dense clusters; coincident particles, whose sphere fills
 * the root) the tree refines to max_depth over a whole volume: ~8^max_depth leaves. So every
 * leaf satisfies
 *     count <= T,  or  depth == max_depth,  or  sum(its would-be children's counts) >= 4 (count - T).
 * Coincident particles whose sphere is small against the box still go down to max_depth
 * (they fall into one child per level) and stop there.
 *
 * CPU TREE. nodes[0] is the root; every split appends a block of 8 contiguous children, so
 * block b is nodes[1 + 8b .. 8 + 8b] (child slot = (index - 1) % 8) and a node's GPU slot is
 * its index - 1. Each node keeps its parent and depth; integer coordinates follow from the
 * path (the build and the leaf walks carry them). A leaf's particles are
 * entries[link .. link + count), a set: ascending after a build, in any order after updates
 * (DENSE LISTS; a list with holes: HOLES). An incremental update can edit this in place:
 * re-point a leaf's (link, count) at a new range appended to entries (leaving a hole), turn a
 * leaf into an internal node by appending a block, or free a block (a free list); each edit
 * touches the GPU slots of one block, 8 * 2 words at 16 * b, and one entries range.
 * Every node keeps `count`, the number of particles overlapping its cell (for a leaf, its
 * list), which is all the split rule needs; free blocks are marked and skipped.
 *
 * INCREMENTAL UPDATE (insitu__octree_update). A node's particle set is a function of its cell
 * alone, and the split rule a function of the counts of its cell and its 8 children's cells;
 * so the fresh build's tree is fixed by those counts, and an update that gets them right and
 * applies the rule top down wherever they changed gives exactly that tree. Steps:
 *  1. For every slot whose centre or radius changed (or that was born or died), walk the
 *     current tree with the old sphere and with the new one, by the build's own child_mask
 *     (so membership is decided bit for bit as in the build; WALK VIEW decides the same, a
 *     node's grandchildren at once). Every such slot is walked, so a step that moves every
 *     particle a little walks them all (then a rebuild is cheaper). Same leaves: only those
 *     leaves' would-be children counts can change. A leaf that the split rule looked at (count > T
 *     below max_depth) keeps that sum (csum, NODE_CSUM), and each walk adds or takes off the
 *     sphere's share of it (the popcount of its child_mask in the leaf's cell), so looking
 *     at the leaf again costs nothing, not a pass over its list; leaves whose sum changed are
 *     marked for re-evaluation. Otherwise the particle "moved": every internal node walked
 *     gets count -1 (old) / +1 (new), and each leaf gets a removal / an addition.
 *  2. Each leaf's list gets its removals and additions once, as DENSE LISTS says (or, with
 *     holes on, HOLES: the list stays sorted).
 *     A removal that is not in the list or an addition that already is (and is not also
 *     removed) fails with INSITU_ERR_INTERNAL: the caller rebuilds.
 *  3. Top down through the marked nodes: an internal node that the rule now makes a leaf
 *     becomes one holding the union of its subtree's lists (a sphere overlaps a cell iff it
 *     overlaps one of its children, exactly, since the children's bounds are the parent's
 *     halves in exact arithmetic; the union's size must equal the node's count), its blocks
 *     freed; a leaf that the rule now splits is split by build_tree from its own list.
 * The edited node slots and entry ranges are collected, sorted and merged (gaps of up to
 * NODE_RANGE_GAP / ENTRY_RANGE_GAP words uploaded rather than split) into the delta's word
 * ranges. The root box must be the one the new set fits (else no update, see ROOT BOX); when
 * holes outnumber live entries the update declines too (a rebuild compacts).
 *
 * DENSE LISTS (insitu__octree_set_holes off, a build's default). The shader renders a leaf's
 * list the same in any order, bit for bit (raycast_frag.glsl, ORDER-FREE LISTS), so a list
 * is a set and an edit writes one word: an addition takes a removed particle's word, a
 * removal left over takes the list's last word (one not removed), the additions left over go
 * after the list (edit_dense). Places are found by one pass over the list comparing each word
 * with all the leaf's edits at once (scan_edits), which also checks that a removal is there
 * and an addition is not; a leaf with more than DENSE_SEARCH_MAX edits finds them through a
 * sorted copy of its list, and one with edits for an eighth of its list or more has the list
 * sorted, merged with them and written whole instead.
 * A list that outgrows its reservation moves to the end of the entries with 25% room to grow
 * (relocate), leaving a hole, and is written whole. At 1% of 150,000 particles moved an update
 * uploads 2.5% of a rebuild's bytes (with sorted lists, the words from the first edit on: 38%).
 * The pass costs the list's length, not the edits' count: at 1M particles, where most leaves
 * get an edit or two, it reads every list once a step.
 *
 * HOLES (insitu__octree_set_holes on). A list the update edits gets holes: a
 * hole is a word holding the slot it keeps the order for (a removed particle's, or its left
 * neighbour's) with ENTRY_GAP (the top bit) set, so slot values, flag cleared, never decrease
 * along the list and a binary search finds places. A removal sets the flag (one word); an addition
 * takes the hole at its place, or moves the words between its place and the nearest hole (at most
 * SHIFT_MAX, the room after the list counting as one) by one. A list without holes (a build's),
 * one with no hole near enough, one with edits for more than an eighth of its particles (then the
 * edits cost more than the rewrite), or one left with more holes than a quarter of its particles
 * is rewritten with a hole after every GAP_EVERY particles (in place if it fits its reservation,
 * else at the end of the entries with 25% room to grow, leaving a hole; a dense list, in any
 * order, sorted first). Its last word is always a
 * particle. A list with holes has one more word first, its word count ("span"); it is a type-3
 * slot (GPU ENCODING). Slots must be below 2^31 (else the update declines). The shader goes
 * through holes without counting them against its loop budget, so a ray's passes end where they
 * would on the fresh build's tree and frames stay equal bit for bit; the holes' quarter is the
 * room that budget leaves (render_gl.c).
 *
 * GPU ENCODING (insitu__octree_encode; the fragment shader reads exactly this):
 *   nodes:   uint32 pairs, one "slot" (a GLSL uvec2) each; node_words = 2 * slots.
 *            Internal node n owns slots [8n, 8n + 8); the root is internal node 0. Child
 *            slot c = xbit | (ybit << 1) | (zbit << 2), a bit being 1 for the upper half of
 *            its parent on that axis.
 *            slot.x & 3  = type: 0 empty leaf (no particles, not refined),
 *                                1 leaf with particles, 2 internal node,
 *                                3 leaf with particles whose list has holes (HOLES).
 *            slot.x >> 2 = types 1, 3: the leaf's particle count (>= 1, < 2^30); else 0.
 *            slot.y      = type 2: the child node index n' (its slots are 8n' .. 8n' + 7);
 *                          type 1: offset into entries of the leaf's first particle index;
 *                          type 3: offset of its word count w (count <= w < 2^30), the w
 *                          words of its list after it (holes: the top bit set);
 *                          type 0: 0.
 *   entries: uint32 particle indices into the particle arrays, each leaf's list contiguous, no
 *            particle twice, in any order (a fresh build's ascending; a list with holes
 *            ascending, holes aside). A fresh build has no holes. entry_count = the
 *            point entries of a fresh build; after updates it also counts the holes (words no
 *            slot refers to, and the holes in lists).
 *   A slot's box: depth l and integer coordinates q (0 .. 2^l - 1 per axis) found on the way
 *   down; box = root_min + [q, q + 1] * root_size * 2^-l. Byte sizes: node_words * 4 and
 *   entry_count * 4.
 */
#define _DEFAULT_SOURCE 1      /* posix_memalign, madvise (MADV_HUGEPAGE), pthread_sigmask */
#define _GNU_SOURCE 1          /* sched_getaffinity, CPU_COUNT */
#include "internal.h"

#include <float.h>
#include <math.h>
#include <pthread.h>
#include <sched.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
#include <immintrin.h>
#endif
#if defined(__linux__)
#include <sys/mman.h>
#endif

#define NONE UINT32_MAX
#define SPLIT_GAIN 4         /* 1 / (chance a ray through a cube crosses one octant) */
#define MAX_DEPTH_LIMIT 21
#define GPU_COUNT_LIMIT (UINT32_C(1) << 30)
#define ENTRY_RESERVE 24      /* entries reserved per particle by a build (see there) */
#define ROOT_SNAP_BITS 4     /* root box snapped to 1/16 .. 1/32 of the extent */

typedef struct onode {
    uint32_t parent;           /* NONE for the root */
    uint32_t link;             /* internal: first of its 8 children; leaf: offset in entries */
    uint32_t count;            /* particles overlapping the node's cell (a leaf: its list) */
    uint32_t cap;              /* leaf: entries reserved at link (>= count) */
    uint32_t csum;             /* leaf with NODE_CSUM: its would-be children's counts, summed */
    uint32_t span;             /* leaf with NODE_GAPS: the words of its list, holes included */
    uint8_t depth;
    uint8_t internal;
    uint8_t flags;             /* NODE_FREE, NODE_TOUCHED, NODE_DIRTY */
    uint8_t unused;
} onode;

enum { NODE_FREE = 1, NODE_TOUCHED = 2, NODE_DIRTY = 4, NODE_CSUM = 8, NODE_GAPS = 16 };

/* A hole in a list with holes (HOLES at the top): the slot it keeps for order, flagged. */
#define ENTRY_GAP UINT32_C(0x80000000)

typedef struct u32vec {
    uint32_t *v;
    size_t n, cap;
} u32vec;

typedef struct u64vec {
    uint64_t *v;
    size_t n, cap;
} u64vec;

/* One thread's walks of an update (WALKS): its spheres' inner nodes and leaves, and the
 * records of the particles it walked. */
#define WALK_THREADS 8
typedef struct walker {
    u32vec inner[2];
    u64vec leaves[2];
    u64vec rec;
    bool oom;
} walker;

/* An update's working buffers, kept from one update to the next: allocated afresh each step,
 * their pages were faulted in again each step (at 1,000,000 particles, 1% moved, ~16 MB). */
typedef struct scratch {
    u32vec tmp, stack, list;
    u64vec rem, add, sort;
    u64vec keys;               /* radix_sort_ranges: keys, then the ranges' copy */
    u32vec hist, hist2;        /* sort_edits: a count per node (of the removals, the additions) */
    u32vec view;               /* the walks' view of the nodes (WALK VIEW) */
    walker w[WALK_THREADS];    /* after keys: insitu__octree_update_listed keeps them here */
} scratch;

#define SCRATCH_KEEP ((size_t)32 << 20)   /* bytes: a larger buffer (a big step's) is freed */

/* Frees u32vec or u64vec *v's buffer when keep is 0 or it holds more than keep bytes. */
#define DROP_BIG(vec, keep)                                                                  \
    do {                                                                                     \
        if (!(keep) || (vec)->cap * sizeof *(vec)->v > (keep)) {                             \
            free((vec)->v);                                                                  \
            (vec)->v = NULL;                                                                 \
            (vec)->n = (vec)->cap = 0;                                                       \
        }                                                                                    \
    } while (0)

/* Frees the buffers of more than `keep` bytes (0: all). */
static void scratch_release(scratch *sc, size_t keep)
{
    DROP_BIG(&sc->tmp, keep);
    DROP_BIG(&sc->stack, keep);
    DROP_BIG(&sc->list, keep);
    DROP_BIG(&sc->rem, keep);
    DROP_BIG(&sc->add, keep);
    DROP_BIG(&sc->sort, keep);
    DROP_BIG(&sc->keys, keep);
    DROP_BIG(&sc->hist, keep);
    DROP_BIG(&sc->hist2, keep);
    DROP_BIG(&sc->view, keep);
    for (int i = 0; i < WALK_THREADS; ++i) {
        walker *w = &sc->w[i];
        DROP_BIG(&w->inner[0], keep);
        DROP_BIG(&w->inner[1], keep);
        DROP_BIG(&w->leaves[0], keep);
        DROP_BIG(&w->leaves[1], keep);
        DROP_BIG(&w->rec, keep);
    }
}

#define FREE_CLASSES 33        /* size classes of free reservations (floor(log2) of 32-bit counts) */

struct insitu__octree {
    double root_min[3];
    double root_size;
    int leaf_threshold, max_depth;
    size_t particle_count;
    onode *nodes;
    size_t node_count, node_cap;
    uint32_t *entries;
    size_t entry_count, entry_cap;
    size_t entry_live;         /* sum of the live leaves' caps; the rest are holes */
    insitu__octree_stats stats;
    /* Incremental update state (see insitu__octree_update). */
    bool tracking;             /* record the nodes and entries an edit touches */
    bool dirty_failed;         /* a record was lost to out of memory: upload everything */
    insitu__word_range *eranges;   /* entry ranges written by the update */
    size_t erange_count, erange_cap;
    u32vec free_blocks;        /* first node of each freed block of 8 */
    u32vec dirty_nodes;
    insitu__word_range *ranges;/* node ranges, then entry ranges, of the last update */
    size_t range_cap;
    insitu__octree_delta delta;
    double cell[MAX_DEPTH_LIMIT + 3];   /* ldexp(root_size, -d): the update's walks */
    /* The spheres' box the root was fitted to (sphere_box's 7 values) and whether the first
     * cube tried fitted every centre: then a listed update whose changed spheres neither made
     * nor reach past that box keeps the root without a pass over all particles (ROOT BOX). */
    double sbox[7];
    bool sbox_first;
    bool holes;                /* updates edit lists with holes (HOLES), else dense */
    bool slack;                /* leaves made with room for an update (LEAF SLACK) */
    int threads;               /* the build's thread count: the update's walks (WALKS) */
    /* The reservations lists left (moved, split, merged), by size class (floor(log2 words)):
     * off << 32 | words, taken again by alloc_entries_least (REUSE). */
    u64vec free_ents[FREE_CLASSES];
    bool no_reuse;             /* tests: every new reservation at the end, as before REUSE */
    bool reused;               /* built in an old tree's arrays (BUILD REUSE) */
    scratch sc;
};

/* A leaf's list (HOLES at the top): its words and their count, holes included. */
static inline bool leaf_gapped(const onode *nd)
{
    return (nd->flags & NODE_GAPS) != 0;
}

static inline size_t leaf_span(const onode *nd)
{
    return leaf_gapped(nd) ? nd->span : nd->count;
}

static inline uint32_t *leaf_words(const insitu__octree *t, const onode *nd)
{
    return t->entries + nd->link + (leaf_gapped(nd) ? 1 : 0);
}

/* A leaf's particles into out (room for its count); returns how many. Ascending from a list
 * with holes; a dense list's are in its own order (DENSE LISTS). */
static size_t leaf_live(const insitu__octree *t, const onode *nd, uint32_t *out)
{
    const uint32_t *w = leaf_words(t, nd);
    size_t span = leaf_span(nd), n = 0;
    if (!leaf_gapped(nd)) {
        if (span > 0)
            memcpy(out, w, span * sizeof *out);
        return span;
    }
    for (size_t j = 0; j < span; ++j)
        if (!(w[j] & ENTRY_GAP))
            out[n++] = w[j];
    return n;
}

/* A particle relative to root_min (the canonical p), packed: one half cache line. */
typedef struct prel {
    double p[3];
    double r;
} prel;

typedef struct task {
    uint32_t node;
    uint32_t coord[3];
    size_t off, count;
} task;

/* The build's large buffers (the particles in build order, the lists, the entries) are
 * written once, front to back, right after they are allocated; at 4 KiB pages the page
 * faults of those first touches were a fifth of the build (a fault costs microseconds in a
 * VM). On Linux a buffer of 2 MiB and more is aligned to 2 MiB and asked for transparent huge
 * pages (the "madvise" mode most distributions ship), one fault per 2 MiB. free() frees it. */
#define BIG_ALLOC ((size_t)2 << 20)
static void *big_malloc(size_t bytes)
{
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    if (bytes >= BIG_ALLOC) {
        void *p = NULL;
        if (posix_memalign(&p, BIG_ALLOC, bytes) != 0)
            return NULL;
        (void)madvise(p, bytes & ~(BIG_ALLOC - 1), MADV_HUGEPAGE);  /* a hint: errors harmless */
        return p;
    }
#endif
    return malloc(bytes ? bytes : 1);
}

void *insitu__big_malloc(size_t bytes)
{
    return big_malloc(bytes);
}

void *insitu__big_realloc(void *p, size_t bytes)
{
    if (!p)
        return big_malloc(bytes);
    void *q = realloc(p, bytes ? bytes : 1);
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    /* a block realloc moved out of the heap into a mapping of its own has no advice: its
     * whole 2 MiB pieces get it now, for the pages not written yet */
    if (q && bytes >= 2 * BIG_ALLOC) {
        uintptr_t a = ((uintptr_t)q + BIG_ALLOC - 1) & ~(uintptr_t)(BIG_ALLOC - 1);
        uintptr_t b = ((uintptr_t)q + bytes) & ~(uintptr_t)(BIG_ALLOC - 1);
        if (b > a)
            (void)madvise((void *)a, b - a, MADV_HUGEPAGE);   /* a hint: errors harmless */
    }
#endif
    return q;
}

static bool grow(void **buf, size_t *cap, size_t need, size_t elem)
{
    if (need <= *cap)
        return true;
    size_t c = *cap ? *cap : 64;
    while (c < need) {
        if (c > SIZE_MAX / 2)
            return false;
        c *= 2;
    }
    size_t bytes;
    if (!insitu__mul_size(c, elem, &bytes))
        return false;
    void *nb = *buf ? realloc(*buf, bytes) : big_malloc(bytes);
    if (!nb)
        return false;
    *buf = nb;
    *cap = c;
    return true;
}

static inline double dmax(double a, double b)
{
    return a > b ? a : b;
}

/* The canonical per-axis distance from p to [lo, hi] (see the top of the file), computed as
 * max(a, 0) with a = max(lo - p, p - hi): the same value. (a + |a|) / 2 is exact (the scene's
 * extent is below DBL_MAX / 4, checked when fitting the root) and keeps compilers from
 * branching on the sign, a misprediction per axis at the levels where spheres straddle. */
static inline double axis_dist(double p, double lo, double hi)
{
    double a = dmax(lo - p, p - hi);
    return (a + fabs(a)) * 0.5;
}

/* ------------------------------------------------------------------ root box */

/* The spheres' box (lo, hi per axis) and smallest radius of particles [i0, i1), into
 * box[0..2], box[3..5], box[6]. */
static void sphere_box(const insitu__particle_set *ps, size_t i0, size_t i1, double box[7])
{
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    double rmin = INFINITY;
    for (size_t i = i0; i < i1; ++i) {
        const double *c = ps->pos + 3 * i;
        double r = ps->radius[i];
        for (int k = 0; k < 3; ++k) {
            double a = c[k] - r, b = c[k] + r;
            if (a < lo[k]) lo[k] = a;
            if (b > hi[k]) hi[k] = b;
        }
        if (r < rmin) rmin = r;
    }
    for (int k = 0; k < 3; ++k) {
        box[k] = lo[k];
        box[3 + k] = hi[k];
    }
    box[6] = rmin;
}

/* Whether centres [i0, i1) pass the root's test (relative to t's root_min, in [0, size]). */
static bool centres_fit(const insitu__particle_set *ps, const insitu__octree *t, size_t i0,
                        size_t i1)
{
    const double size = t->root_size;
    for (size_t i = i0; i < i1; ++i) {
        const double *c = ps->pos + 3 * i;
        for (int k = 0; k < 3; ++k) {
            double p = c[k] - t->root_min[k];
            if (!(p >= 0.0 && p <= size))
                return false;
        }
    }
    return true;
}

static bool centres_fit_threads(const insitu__particle_set *ps, const insitu__octree *t,
                                int threads);

/* box: sphere_box of all particles, or NULL (found here); threads: for the check that every
 * centre fits. */
static insitu_result fit_root_box(const insitu__particle_set *ps, insitu__octree *t,
                                  const double *box, int threads, insitu__msg *m)
{
    size_t n = ps->count;
    if (n == 0) {
        t->root_min[0] = t->root_min[1] = t->root_min[2] = 0.0;
        t->root_size = 1.0;
        return INSITU_OK;
    }
    double all[7];
    if (!box) {
        sphere_box(ps, 0, n, all);
        box = all;
    }
    memcpy(t->sbox, box, sizeof t->sbox);
    t->sbox_first = false;
    double lo[3] = {box[0], box[1], box[2]}, hi[3] = {box[3], box[4], box[5]};
    double rmin = box[6];
    double ext = 0.0, mag = 0.0;
    for (int k = 0; k < 3; ++k) {
        double e = hi[k] - lo[k];
        if (!isfinite(lo[k]) || !isfinite(hi[k]) || !(e < DBL_MAX / 4))
            return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                                "particles: the spheres' bounding box on axis %d, [%g, %g], "
                                "is too large for double (extent >= DBL_MAX / 4)", k, lo[k],
                                hi[k]);
        if (e > ext) ext = e;
        if (fabs(lo[k]) > mag) mag = fabs(lo[k]);
        if (fabs(hi[k]) > mag) mag = fabs(hi[k]);
    }
    /* Snap the spheres' box outwards to the grid of G = 2^(ilogb(ext) - ROOT_SNAP_BITS) (see
     * the top of the file), then take the cube centred on the snapped box. */
    double slo[3], shi[3], size = 0.0;
    double g = isnormal(ext) ? ldexp(1.0, ilogb(ext) - ROOT_SNAP_BITS) : 0.0;
    for (int k = 0; k < 3; ++k) {
        slo[k] = lo[k];
        shi[k] = hi[k];
        if (g > 0.0 && isnormal(g) && mag / g < 0x1p52) {
            slo[k] = floor(lo[k] / g) * g;
            shi[k] = ceil(hi[k] / g) * g;
        }
        if (shi[k] - slo[k] > size)
            size = shi[k] - slo[k];
    }
    if (!(size > 0.0))
        size = rmin;
    for (int k = 0; k < 3; ++k) {
        lo[k] = slo[k];
        hi[k] = shi[k];
    }
    /* Grow until every sphere lies in the cube and every centre passes the root's test. */
    for (int attempt = 0; attempt < 64; ++attempt) {
        if (!isfinite(size))
            break;
        bool ok = true;
        for (int k = 0; k < 3 && ok; ++k) {
            double centre = lo[k] + (hi[k] - lo[k]) * 0.5;
            t->root_min[k] = centre - size * 0.5;
            if (!(t->root_min[k] <= lo[k] && t->root_min[k] + size >= hi[k]))
                ok = false;
        }
        t->root_size = size;
        if (ok)
            ok = threads > 1 ? centres_fit_threads(ps, t, threads) : centres_fit(ps, t, 0, n);
        if (ok) {
            t->sbox_first = attempt == 0;
            return INSITU_OK;
        }
        size += fmax(fmax(size * 0x1p-20, mag * DBL_EPSILON * 4.0), DBL_TRUE_MIN);
    }
    return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                        "particles: cannot fit a root cube around spheres spanning [%g, %g] x "
                        "[%g, %g] x [%g, %g] in double", lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]);
}

static insitu_result fit_root(const insitu__particle_set *ps, insitu__octree *t, insitu__msg *m)
{
    return fit_root_box(ps, t, NULL, 1, m);
}

/* The listed slots' particles are scattered (a miss each at 1M particles): each is asked for
 * this many slots ahead (listed_root_same, validate_listed). */
#define LISTED_AHEAD 16

/* Asks for particle i's centre and radius (when ps has it). */
static inline void prefetch_particle(const insitu__particle_set *ps, size_t i)
{
    if (i < ps->count) {
        __builtin_prefetch(ps->pos + 3 * i);
        __builtin_prefetch(ps->radius + i);
    }
}

/* Whether the root fitted to the particles after a listed update (slots list[0 .. n), the only
 * ones that differ between prev and next) is t's, found from those slots alone: when t's
 * root came from the first cube tried, no old sphere of a listed slot touched the spheres'
 * box (so the others still make every face of it and its smallest radius), and every new
 * one lies in that box with its centre passing the root's test, then next's spheres have
 * the same box and the same first cube fits every centre: the same root. False: unknown
 * (fit_root over all particles decides). */
static bool listed_root_same(const insitu__octree *t, const insitu__particle_set *prev,
                             const insitu__particle_set *next, const uint32_t *list, size_t n)
{
    if (!t->sbox_first)
        return false;
    const double *b = t->sbox;
    for (size_t k = 0; k < n; ++k) {
        size_t s = list[k];
        if (k + LISTED_AHEAD < n)
            prefetch_particle(prev, list[k + LISTED_AHEAD]);
        if (s < prev->count) {
            const double *c = prev->pos + 3 * s;
            double r = prev->radius[s];
            if (!(r > b[6]))
                return false;
            for (int a = 0; a < 3; ++a)
                if (!(c[a] - r > b[a] && c[a] + r < b[3 + a]))
                    return false;
        }
        if (s < next->count) {
            const double *c = next->pos + 3 * s;
            double r = next->radius[s];
            if (!(r >= b[6]))
                return false;
            for (int a = 0; a < 3; ++a) {
                double p = c[a] - t->root_min[a];
                if (!(c[a] - r >= b[a] && c[a] + r <= b[3 + a] && p >= 0.0 && p <= t->root_size))
                    return false;
            }
        }
    }
    return true;
}

/* ------------------------------------------------------------------ build */

/* The first particle of [i0, i1) that is not finite or has a radius not > 0, or i1. */
static size_t first_bad(const insitu__particle_set *ps, size_t i0, size_t i1)
{
    for (size_t i = i0; i < i1; ++i) {
        const double *c = ps->pos + 3 * i;
        double r = ps->radius[i];
        if (!isfinite(c[0]) || !isfinite(c[1]) || !isfinite(c[2]) || !(r > 0.0) || !isfinite(r))
            return i;
    }
    return i1;
}

/* One particle's centre finite and radius finite and > 0; particle_error names what is not. */
static inline bool particle_ok(const insitu__particle_set *ps, size_t i)
{
    const double *c = ps->pos + 3 * i;
    double r = ps->radius[i];
    return isfinite(c[0]) && isfinite(c[1]) && isfinite(c[2]) && r > 0.0 && isfinite(r);
}

static insitu_result particle_error(const insitu__particle_set *ps, size_t i, insitu__msg *m)
{
    const double *c = ps->pos + 3 * i;
    double r = ps->radius[i];
    if (!isfinite(c[0]) || !isfinite(c[1]) || !isfinite(c[2]))
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "particle %zu: position (%g, %g, %g) is not finite", i, c[0], c[1],
                            c[2]);
    return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                        "particle %zu: radius %g must be finite and > 0", i, r);
}

/* each: false: only the count and the pointers (the caller scans the particles). */
static insitu_result check_particles(const insitu__particle_set *ps, bool each, insitu__msg *m)
{
    if (ps->count > UINT32_MAX)
        return insitu__fail(m, INSITU_ERR_OVERFLOW,
                            "octree build: %zu particles: indices are 32-bit (at most %lu)",
                            ps->count, (unsigned long)UINT32_MAX);
    if (ps->count > 0 && (!ps->pos || !ps->radius))
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "octree build: %zu particles but pos or radius is NULL", ps->count);
    for (size_t i = each ? 0 : ps->count; i < ps->count; ++i)
        if (!particle_ok(ps, i))
            return particle_error(ps, i, m);
    return INSITU_OK;
}

static insitu_result validate_particles(const insitu__particle_set *ps, insitu__msg *m)
{
    return check_particles(ps, true, m);
}

static insitu_result validate(const insitu__particle_set *ps, int leaf_threshold, int max_depth,
                              bool each, insitu__octree **out, insitu__msg *m)
{
    if (!out)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "octree build: out is NULL");
    *out = NULL;
    if (!ps)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "octree build: particle set is NULL");
    if (leaf_threshold < 1)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "octree build: leaf_threshold %d: must be >= 1", leaf_threshold);
    if (max_depth < 1 || max_depth > MAX_DEPTH_LIMIT)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "octree build: max_depth %d: must be in 1..%d", max_depth,
                            MAX_DEPTH_LIMIT);
    return check_particles(ps, each, m);
}

/* The children of a node (box [lo, hi], split at mid) that a particle overlaps, as a bit
 * mask; branch-free, every child's distance summed as the canonical test sums it
 * ((x + y) + z). Written out per child, with no arrays, so that it stays in registers. */
#if defined(__GNUC__)
#define ALWAYS_INLINE inline __attribute__((always_inline))
#else
#define ALWAYS_INLINE inline
#endif

static ALWAYS_INLINE unsigned child_mask(const double p[3], double r, const double lo[3],
                                  const double mid[3], const double hi[3])
{
    double r2 = r * r;
    double dl0 = axis_dist(p[0], lo[0], mid[0]), du0 = axis_dist(p[0], mid[0], hi[0]);
    double dl1 = axis_dist(p[1], lo[1], mid[1]), du1 = axis_dist(p[1], mid[1], hi[1]);
    double dl2 = axis_dist(p[2], lo[2], mid[2]), du2 = axis_dist(p[2], mid[2], hi[2]);
    double sl0 = dl0 * dl0, su0 = du0 * du0, sl1 = dl1 * dl1, su1 = du1 * du1;
    double sl2 = dl2 * dl2, su2 = du2 * du2;
    double xy0 = sl0 + sl1, xy1 = su0 + sl1, xy2 = sl0 + su1, xy3 = su0 + su1;
    return (unsigned)(xy0 + sl2 <= r2) | (unsigned)(xy1 + sl2 <= r2) << 1 |
           (unsigned)(xy2 + sl2 <= r2) << 2 | (unsigned)(xy3 + sl2 <= r2) << 3 |
           (unsigned)(xy0 + su2 <= r2) << 4 | (unsigned)(xy1 + su2 <= r2) << 5 |
           (unsigned)(xy2 + su2 <= r2) << 6 | (unsigned)(xy3 + su2 <= r2) << 7;
}

/* The set bits of a child mask (no popcnt instruction is assumed: __builtin_popcount is then
 * a library call). */
static inline unsigned popcount8(unsigned x)
{
    x = x - ((x >> 1) & 0x55u);
    x = (x & 0x33u) + ((x >> 2) & 0x33u);
    return (x + (x >> 4)) & 0x0fu;
}

/* The 4 bits of a nibble spread to 4 16-bit counters of a word: the child counts of a node are
 * summed 4 at a time, two adds per particle instead of 8 (flushed before a field can wrap). */
static const uint64_t nibble_spread[16] = {
#define SP(v) ((uint64_t)((v) & 1) | (uint64_t)(((v) >> 1) & 1) << 16 | \
               (uint64_t)(((v) >> 2) & 1) << 32 | (uint64_t)(((v) >> 3) & 1) << 48)
    SP(0), SP(1), SP(2), SP(3), SP(4), SP(5), SP(6), SP(7),
    SP(8), SP(9), SP(10), SP(11), SP(12), SP(13), SP(14), SP(15)
#undef SP
};

static inline void flush_counts(uint64_t *lo4, uint64_t *hi4, size_t cnt[8])
{
    for (unsigned ch = 0; ch < 4; ++ch) {
        cnt[ch] += (size_t)((*lo4 >> (16 * ch)) & 0xffffu);
        cnt[ch + 4] += (size_t)((*hi4 >> (16 * ch)) & 0xffffu);
    }
    *lo4 = *hi4 = 0;
}

/* One pass over a node's list: each particle's child_mask (mask[j]) and the children's
 * counts. */
static void mask_pass_scalar(const prel *P, const uint32_t *list, size_t n, const double lo[3],
                             const double mid[3], const double hi[3], uint8_t *mask,
                             size_t cnt[8])
{
    uint64_t lo4 = 0, hi4 = 0;
    for (size_t j0 = 0; j0 < n; j0 += 65535) {
        size_t j1 = n - j0 > 65535 ? j0 + 65535 : n;
        for (size_t j = j0; j < j1; ++j) {
            const prel *q = &P[list[j]];
            unsigned mk = child_mask(q->p, q->r, lo, mid, hi);
            mask[j] = (uint8_t)mk;
            lo4 += nibble_spread[mk & 15u];
            hi4 += nibble_spread[mk >> 4];
        }
        flush_counts(&lo4, &hi4, cnt);
    }
}

/* The same pass with AVX2, where the CPU has it (chosen at run time), a particle at a time
 * in one register (x, y, z, r): the per-axis distances of both halves in two vectors, the
 * eight sums (x + y) + z as two vectors of four. Every lane computes exactly what
 * child_mask computes (the same IEEE operations in the same order: no FMA, max_pd picks as
 * dmax does; axis_dist's (a + |a|) / 2 is max(a, 0) exactly, but for the sign of a zero,
 * which squaring drops), so the masks are bit for bit the scalar ones; the tests compare
 * trees built with both (insitu__octree_set_simd). A third of the build's time as scalar
 * code at 1M particles. */
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
#define HAVE_MASK_PASS_AVX2 1
__attribute__((target("avx2")))
static void mask_pass_avx2(const prel *P, const uint32_t *list, size_t n, const double lo[3],
                           const double mid[3], const double hi[3], uint8_t *mask,
                           size_t cnt[8])
{
    const __m256d vlo = _mm256_setr_pd(lo[0], lo[1], lo[2], 0.0);
    const __m256d vmid = _mm256_setr_pd(mid[0], mid[1], mid[2], 0.0);
    const __m256d vhi = _mm256_setr_pd(hi[0], hi[1], hi[2], 0.0);
    const __m256d zero = _mm256_setzero_pd();
    __m256i c0 = _mm256_setzero_si256(), c1 = _mm256_setzero_si256();
    for (size_t j = 0; j < n; ++j) {
        __m256d v = _mm256_loadu_pd((const double *)&P[list[j]]);
        __m256d al = _mm256_max_pd(_mm256_sub_pd(vlo, v), _mm256_sub_pd(v, vmid));
        __m256d au = _mm256_max_pd(_mm256_sub_pd(vmid, v), _mm256_sub_pd(v, vhi));
        __m256d dl = _mm256_max_pd(al, zero), du = _mm256_max_pd(au, zero);
        __m256d sl = _mm256_mul_pd(dl, dl), su = _mm256_mul_pd(du, du);
        __m256d t0 = _mm256_unpacklo_pd(sl, su);             /* sl0 su0 sl2 su2 */
        __m256d t1 = _mm256_unpackhi_pd(sl, su);             /* sl1 su1 . . */
        __m256d x = _mm256_permute4x64_pd(t0, 0x44);         /* sl0 su0 sl0 su0 */
        __m256d y = _mm256_permute4x64_pd(t1, 0x50);         /* sl1 sl1 su1 su1 */
        __m256d xy = _mm256_add_pd(x, y);                    /* xy0 xy1 xy2 xy3 */
        __m256d zl = _mm256_permute4x64_pd(t0, 0xaa), zu = _mm256_permute4x64_pd(t0, 0xff);
        __m256d r = _mm256_permute4x64_pd(v, 0xff);
        __m256d r2 = _mm256_mul_pd(r, r);
        __m256d k0 = _mm256_cmp_pd(_mm256_add_pd(xy, zl), r2, _CMP_LE_OQ);
        __m256d k1 = _mm256_cmp_pd(_mm256_add_pd(xy, zu), r2, _CMP_LE_OQ);
        mask[j] = (uint8_t)(_mm256_movemask_pd(k0) | _mm256_movemask_pd(k1) << 4);
        c0 = _mm256_sub_epi64(c0, _mm256_castpd_si256(k0));
        c1 = _mm256_sub_epi64(c1, _mm256_castpd_si256(k1));
    }
    uint64_t w[8];
    _mm256_storeu_si256((__m256i *)w, c0);
    _mm256_storeu_si256((__m256i *)(w + 4), c1);
    for (int ch = 0; ch < 8; ++ch)
        cnt[ch] += (size_t)w[ch];
}
#endif

#if HAVE_MASK_PASS_AVX2
/* Four particles at a time: their (x, y, z, r) loaded and transposed to one vector per
 * coordinate, so that each lane does one particle's child_mask with no shuffles in between
 * (the pass above spends most of its time in the permutations that line up one particle's
 * eight sums). The same IEEE operations in the same order as child_mask, lane by lane. A
 * child's 4 result bits (one per particle) become bit ch of 4 mask bytes by a table
 * (spread_ch); the counts come after, from the mask bytes, 32 at a time (a movemask and a
 * popcount per child). The last n % 4 by mask_pass_avx2. */
static const uint32_t spread_nibble[16] = {
#define SN(v) ((uint32_t)((v) & 1) | (uint32_t)(((v) >> 1) & 1) << 8 | \
               (uint32_t)(((v) >> 2) & 1) << 16 | (uint32_t)(((v) >> 3) & 1) << 24)
    SN(0), SN(1), SN(2), SN(3), SN(4), SN(5), SN(6), SN(7),
    SN(8), SN(9), SN(10), SN(11), SN(12), SN(13), SN(14), SN(15)
#undef SN
};

/* The children's counts from mask[j0 .. j1) (a multiple of 8 bytes), 8 mask bytes at a time. */
__attribute__((target("popcnt")))
static inline void count_mask8(const uint8_t *mask, size_t j0, size_t j1, size_t cnt[8])
{
    for (size_t j = j0; j < j1; j += 8) {
        uint64_t w;
        memcpy(&w, mask + j, sizeof w);
        for (int ch = 0; ch < 8; ++ch)
            cnt[ch] += (size_t)__builtin_popcountll(w & (0x0101010101010101ull << ch));
    }
}

__attribute__((target("avx2,popcnt")))
static void mask_pass_avx2x4(const prel *P, const uint32_t *list, size_t n, const double lo[3],
                             const double mid[3], const double hi[3], uint8_t *mask,
                             size_t cnt[8])
{
    const __m256d zero = _mm256_setzero_pd();
    const __m256d lo0 = _mm256_set1_pd(lo[0]), lo1 = _mm256_set1_pd(lo[1]), lo2 = _mm256_set1_pd(lo[2]);
    const __m256d mi0 = _mm256_set1_pd(mid[0]), mi1 = _mm256_set1_pd(mid[1]), mi2 = _mm256_set1_pd(mid[2]);
    const __m256d hi0 = _mm256_set1_pd(hi[0]), hi1 = _mm256_set1_pd(hi[1]), hi2 = _mm256_set1_pd(hi[2]);
    size_t n4 = n & ~(size_t)3;
    for (size_t j = 0; j < n4; j += 4) {
        __m256d v0 = _mm256_loadu_pd((const double *)&P[list[j]]);
        __m256d v1 = _mm256_loadu_pd((const double *)&P[list[j + 1]]);
        __m256d v2 = _mm256_loadu_pd((const double *)&P[list[j + 2]]);
        __m256d v3 = _mm256_loadu_pd((const double *)&P[list[j + 3]]);
        __m256d t0 = _mm256_unpacklo_pd(v0, v1);              /* x0 x1 z0 z1 */
        __m256d t1 = _mm256_unpackhi_pd(v0, v1);              /* y0 y1 r0 r1 */
        __m256d t2 = _mm256_unpacklo_pd(v2, v3);
        __m256d t3 = _mm256_unpackhi_pd(v2, v3);
        __m256d cx = _mm256_permute2f128_pd(t0, t2, 0x20);
        __m256d cz = _mm256_permute2f128_pd(t0, t2, 0x31);
        __m256d cy = _mm256_permute2f128_pd(t1, t3, 0x20);
        __m256d r = _mm256_permute2f128_pd(t1, t3, 0x31);
        /* per axis: squared distances to the lower (sl) and upper (su) half */
#define AXIS(c, vl, vm, vh, sl, su)                                                        \
        __m256d sl, su;                                                                    \
        {                                                                                  \
            __m256d dl = _mm256_max_pd(_mm256_max_pd(_mm256_sub_pd(vl, c),                 \
                                                     _mm256_sub_pd(c, vm)), zero);         \
            __m256d du = _mm256_max_pd(_mm256_max_pd(_mm256_sub_pd(vm, c),                 \
                                                     _mm256_sub_pd(c, vh)), zero);         \
            sl = _mm256_mul_pd(dl, dl);                                                    \
            su = _mm256_mul_pd(du, du);                                                    \
        }
        AXIS(cx, lo0, mi0, hi0, sl0, su0)
        AXIS(cy, lo1, mi1, hi1, sl1, su1)
        AXIS(cz, lo2, mi2, hi2, sl2, su2)
#undef AXIS
        __m256d r2 = _mm256_mul_pd(r, r);
        __m256d xy0 = _mm256_add_pd(sl0, sl1), xy1 = _mm256_add_pd(su0, sl1);
        __m256d xy2 = _mm256_add_pd(sl0, su1), xy3 = _mm256_add_pd(su0, su1);
#define BITS(xy, z, ch) (spread_nibble[_mm256_movemask_pd(_mm256_cmp_pd(_mm256_add_pd(xy, z), r2, _CMP_LE_OQ))] << (ch))
        uint32_t w = BITS(xy0, sl2, 0) | BITS(xy1, sl2, 1) | BITS(xy2, sl2, 2) |
                     BITS(xy3, sl2, 3) | BITS(xy0, su2, 4) | BITS(xy1, su2, 5) |
                     BITS(xy2, su2, 6) | BITS(xy3, su2, 7);
#undef BITS
        memcpy(mask + j, &w, sizeof w);
    }
    size_t j = 0;
    for (; j + 32 <= n4; j += 32) {
        __m256i v = _mm256_loadu_si256((const __m256i *)(mask + j));
        for (int ch = 0; ch < 8; ++ch) {
            unsigned mm = (unsigned)_mm256_movemask_epi8(_mm256_slli_epi16(v, 7 - ch));
            cnt[ch] += (size_t)__builtin_popcount(mm);
        }
    }
    size_t j8 = j + ((n4 - j) & ~(size_t)7);
    count_mask8(mask, j, j8, cnt);
    for (j = j8; j < n4; ++j)
        for (int ch = 0; ch < 8; ++ch)
            cnt[ch] += (mask[j] >> ch) & 1u;
    if (n4 < n)
        mask_pass_avx2(P, list + n4, n - n4, lo, mid, hi, mask + n4, cnt);
}
#endif

#if HAVE_MASK_PASS_AVX2 && defined(__GNUC__) && __GNUC__ >= 9 && defined(__x86_64__)
#define HAVE_MASK_PASS_AVX512 1
/* Eight particles at a time with AVX-512, where the CPU has it (F, BW, VL; chosen at run
 * time): their (x, y, z, r) loaded in pairs and transposed to one 8-lane vector per
 * coordinate by permutations, then lane by lane the same IEEE operations in the same order
 * as child_mask (as mask_pass_avx2x4). A child's compare gives a mask register of 8
 * particles; the 8 of them are turned into the 8 mask bytes by masked byte moves, and the
 * counts come after from the mask bytes, 64 (then 8) at a time. The last n % 8 by
 * mask_pass_avx2x4. */
__attribute__((target("avx512f,avx512bw,avx512vl,avx2,popcnt")))
static void mask_pass_avx512(const prel *P, const uint32_t *list, size_t n, const double lo[3],
                             const double mid[3], const double hi[3], uint8_t *mask,
                             size_t cnt[8])
{
    const __m512d zero = _mm512_setzero_pd();
    const __m512d lo0 = _mm512_set1_pd(lo[0]), lo1 = _mm512_set1_pd(lo[1]), lo2 = _mm512_set1_pd(lo[2]);
    const __m512d mi0 = _mm512_set1_pd(mid[0]), mi1 = _mm512_set1_pd(mid[1]), mi2 = _mm512_set1_pd(mid[2]);
    const __m512d hi0 = _mm512_set1_pd(hi[0]), hi1 = _mm512_set1_pd(hi[1]), hi2 = _mm512_set1_pd(hi[2]);
    /* two pairs (x0 y0 z0 r0 x1 y1 z1 r1 | x2 .. r3) to x0 x1 x2 x3 y0 .. y3 and z0 .. r3 */
    const __m512i pick_xy = _mm512_setr_epi64(0, 4, 8, 12, 1, 5, 9, 13);
    const __m512i pick_zr = _mm512_setr_epi64(2, 6, 10, 14, 3, 7, 11, 15);
    /* the lower or upper halves of two such vectors: particles 0-3 then 4-7 */
    const __m512i low4 = _mm512_setr_epi64(0, 1, 2, 3, 8, 9, 10, 11);
    const __m512i high4 = _mm512_setr_epi64(4, 5, 6, 7, 12, 13, 14, 15);
    const __m128i one = _mm_set1_epi8(1);
    size_t n8 = n & ~(size_t)7;
    for (size_t j = 0; j < n8; j += 8) {
#define PAIR(k) _mm512_insertf64x4(_mm512_castpd256_pd512(_mm256_loadu_pd((const double *)&P[list[j + (k)]])), \
                                   _mm256_loadu_pd((const double *)&P[list[j + (k) + 1]]), 1)
        __m512d a01 = PAIR(0), a23 = PAIR(2), a45 = PAIR(4), a67 = PAIR(6);
#undef PAIR
        __m512d b0 = _mm512_permutex2var_pd(a01, pick_xy, a23);
        __m512d b1 = _mm512_permutex2var_pd(a01, pick_zr, a23);
        __m512d c0 = _mm512_permutex2var_pd(a45, pick_xy, a67);
        __m512d c1 = _mm512_permutex2var_pd(a45, pick_zr, a67);
        __m512d cx = _mm512_permutex2var_pd(b0, low4, c0);
        __m512d cy = _mm512_permutex2var_pd(b0, high4, c0);
        __m512d cz = _mm512_permutex2var_pd(b1, low4, c1);
        __m512d r = _mm512_permutex2var_pd(b1, high4, c1);
#define AXIS(c, vl, vm, vh, sl, su)                                                        \
        __m512d sl, su;                                                                    \
        {                                                                                  \
            __m512d dl = _mm512_max_pd(_mm512_max_pd(_mm512_sub_pd(vl, c),                 \
                                                     _mm512_sub_pd(c, vm)), zero);         \
            __m512d du = _mm512_max_pd(_mm512_max_pd(_mm512_sub_pd(vm, c),                 \
                                                     _mm512_sub_pd(c, vh)), zero);         \
            sl = _mm512_mul_pd(dl, dl);                                                    \
            su = _mm512_mul_pd(du, du);                                                    \
        }
        AXIS(cx, lo0, mi0, hi0, sl0, su0)
        AXIS(cy, lo1, mi1, hi1, sl1, su1)
        AXIS(cz, lo2, mi2, hi2, sl2, su2)
#undef AXIS
        __m512d r2 = _mm512_mul_pd(r, r);
        __m512d xy0 = _mm512_add_pd(sl0, sl1), xy1 = _mm512_add_pd(su0, sl1);
        __m512d xy2 = _mm512_add_pd(sl0, su1), xy3 = _mm512_add_pd(su0, su1);
#define BITS(xy, z, ch) _mm_maskz_mov_epi8(_mm512_cmp_pd_mask(_mm512_add_pd(xy, z), r2, _CMP_LE_OQ), \
                                           _mm_slli_epi16(one, ch))
        __m128i w = _mm_or_si128(_mm_or_si128(_mm_or_si128(BITS(xy0, sl2, 0), BITS(xy1, sl2, 1)),
                                              _mm_or_si128(BITS(xy2, sl2, 2), BITS(xy3, sl2, 3))),
                                 _mm_or_si128(_mm_or_si128(BITS(xy0, su2, 4), BITS(xy1, su2, 5)),
                                              _mm_or_si128(BITS(xy2, su2, 6), BITS(xy3, su2, 7))));
#undef BITS
        _mm_storel_epi64((__m128i *)(mask + j), w);
    }
    size_t j = 0;
    for (; j + 64 <= n8; j += 64) {
        __m512i v = _mm512_loadu_si512((const void *)(mask + j));
        for (int ch = 0; ch < 8; ++ch)
            cnt[ch] += (size_t)__builtin_popcountll(
                _mm512_test_epi8_mask(v, _mm512_set1_epi8((char)(1 << ch))));
    }
    count_mask8(mask, j, n8, cnt);
    if (n8 < n)
        mask_pass_avx2x4(P, list + n8, n - n8, lo, mid, hi, mask + n8, cnt);
}
#endif

/* 2: the widest pass the CPU has (AVX-512, else AVX2; the default); 1: AVX2 at most; 0:
 * scalar only (tests). */
static _Atomic int use_simd = 2;

void insitu__octree_set_simd(int level)
{
    use_simd = level;
}

#if HAVE_MASK_PASS_AVX512
static bool have_avx512(void)
{
    return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
           __builtin_cpu_supports("avx512vl");
}
#endif

static void mask_pass(const prel *P, const uint32_t *list, size_t n, const double lo[3],
                      const double mid[3], const double hi[3], uint8_t *mask, size_t cnt[8])
{
#if HAVE_MASK_PASS_AVX512
    if (use_simd >= 2 && have_avx512()) {
        mask_pass_avx512(P, list, n, lo, mid, hi, mask, cnt);
        return;
    }
#endif
#if HAVE_MASK_PASS_AVX2
    if (use_simd && __builtin_cpu_supports("avx2")) {
        mask_pass_avx2x4(P, list, n, lo, mid, hi, mask, cnt);
        return;
    }
#endif
    mask_pass_scalar(P, list, n, lo, mid, hi, mask, cnt);
}

/* The split's scatter: particle list[j] goes to the end of child ch's list (dst + pos[ch])
 * for every bit ch of mask[j], in list order (stable: see builder). The branch-free scalar
 * version stores to every child and advances the ones the bit is set for: a store past a
 * list's end lands in its spare slots, later overwritten. The AVX2 version (run-time choice
 * as mask_pass) goes a child at a time through chunks of the list, 8 entries per store:
 * bit ch of 16 mask bytes by one movemask, the set lanes packed to the front by a
 * permutation from pack_lanes (lane numbers of the set bits of the byte, 4 bits each), the
 * stores' junk lanes again in the child's spare slots. Both need SCATTER_PAD spare slots per
 * child list, mask[n .. n + SCATTER_PAD) zero and list[n .. n + SCATTER_PAD) readable. */
#define SCATTER_PAD 16

static void scatter_scalar(const uint32_t *list, const uint8_t *mask, size_t n, uint32_t *dst,
                           size_t pos[8])
{
    for (size_t j = 0; j < n; ++j) {
        unsigned bits = mask[j];
        uint32_t idx = list[j];
        for (unsigned ch = 0; ch < 8; ++ch) {
            dst[pos[ch]] = idx;
            pos[ch] += (bits >> ch) & 1u;
        }
    }
}

#if HAVE_MASK_PASS_AVX2
static const uint32_t pack_lanes[256] = {
    0x00000000u, 0x00000000u, 0x00000001u, 0x00000010u, 0x00000002u, 0x00000020u, 0x00000021u, 0x00000210u,
    0x00000003u, 0x00000030u, 0x00000031u, 0x00000310u, 0x00000032u, 0x00000320u, 0x00000321u, 0x00003210u,
    0x00000004u, 0x00000040u, 0x00000041u, 0x00000410u, 0x00000042u, 0x00000420u, 0x00000421u, 0x00004210u,
    0x00000043u, 0x00000430u, 0x00000431u, 0x00004310u, 0x00000432u, 0x00004320u, 0x00004321u, 0x00043210u,
    0x00000005u, 0x00000050u, 0x00000051u, 0x00000510u, 0x00000052u, 0x00000520u, 0x00000521u, 0x00005210u,
    0x00000053u, 0x00000530u, 0x00000531u, 0x00005310u, 0x00000532u, 0x00005320u, 0x00005321u, 0x00053210u,
    0x00000054u, 0x00000540u, 0x00000541u, 0x00005410u, 0x00000542u, 0x00005420u, 0x00005421u, 0x00054210u,
    0x00000543u, 0x00005430u, 0x00005431u, 0x00054310u, 0x00005432u, 0x00054320u, 0x00054321u, 0x00543210u,
    0x00000006u, 0x00000060u, 0x00000061u, 0x00000610u, 0x00000062u, 0x00000620u, 0x00000621u, 0x00006210u,
    0x00000063u, 0x00000630u, 0x00000631u, 0x00006310u, 0x00000632u, 0x00006320u, 0x00006321u, 0x00063210u,
    0x00000064u, 0x00000640u, 0x00000641u, 0x00006410u, 0x00000642u, 0x00006420u, 0x00006421u, 0x00064210u,
    0x00000643u, 0x00006430u, 0x00006431u, 0x00064310u, 0x00006432u, 0x00064320u, 0x00064321u, 0x00643210u,
    0x00000065u, 0x00000650u, 0x00000651u, 0x00006510u, 0x00000652u, 0x00006520u, 0x00006521u, 0x00065210u,
    0x00000653u, 0x00006530u, 0x00006531u, 0x00065310u, 0x00006532u, 0x00065320u, 0x00065321u, 0x00653210u,
    0x00000654u, 0x00006540u, 0x00006541u, 0x00065410u, 0x00006542u, 0x00065420u, 0x00065421u, 0x00654210u,
    0x00006543u, 0x00065430u, 0x00065431u, 0x00654310u, 0x00065432u, 0x00654320u, 0x00654321u, 0x06543210u,
    0x00000007u, 0x00000070u, 0x00000071u, 0x00000710u, 0x00000072u, 0x00000720u, 0x00000721u, 0x00007210u,
    0x00000073u, 0x00000730u, 0x00000731u, 0x00007310u, 0x00000732u, 0x00007320u, 0x00007321u, 0x00073210u,
    0x00000074u, 0x00000740u, 0x00000741u, 0x00007410u, 0x00000742u, 0x00007420u, 0x00007421u, 0x00074210u,
    0x00000743u, 0x00007430u, 0x00007431u, 0x00074310u, 0x00007432u, 0x00074320u, 0x00074321u, 0x00743210u,
    0x00000075u, 0x00000750u, 0x00000751u, 0x00007510u, 0x00000752u, 0x00007520u, 0x00007521u, 0x00075210u,
    0x00000753u, 0x00007530u, 0x00007531u, 0x00075310u, 0x00007532u, 0x00075320u, 0x00075321u, 0x00753210u,
    0x00000754u, 0x00007540u, 0x00007541u, 0x00075410u, 0x00007542u, 0x00075420u, 0x00075421u, 0x00754210u,
    0x00007543u, 0x00075430u, 0x00075431u, 0x00754310u, 0x00075432u, 0x00754320u, 0x00754321u, 0x07543210u,
    0x00000076u, 0x00000760u, 0x00000761u, 0x00007610u, 0x00000762u, 0x00007620u, 0x00007621u, 0x00076210u,
    0x00000763u, 0x00007630u, 0x00007631u, 0x00076310u, 0x00007632u, 0x00076320u, 0x00076321u, 0x00763210u,
    0x00000764u, 0x00007640u, 0x00007641u, 0x00076410u, 0x00007642u, 0x00076420u, 0x00076421u, 0x00764210u,
    0x00007643u, 0x00076430u, 0x00076431u, 0x00764310u, 0x00076432u, 0x00764320u, 0x00764321u, 0x07643210u,
    0x00000765u, 0x00007650u, 0x00007651u, 0x00076510u, 0x00007652u, 0x00076520u, 0x00076521u, 0x00765210u,
    0x00007653u, 0x00076530u, 0x00076531u, 0x00765310u, 0x00076532u, 0x00765320u, 0x00765321u, 0x07653210u,
    0x00007654u, 0x00076540u, 0x00076541u, 0x00765410u, 0x00076542u, 0x00765420u, 0x00765421u, 0x07654210u,
    0x00076543u, 0x00765430u, 0x00765431u, 0x07654310u, 0x00765432u, 0x07654320u, 0x07654321u, 0x76543210u,
};

__attribute__((target("avx2,popcnt")))
static void scatter_avx2(const uint32_t *list, const uint8_t *mask, size_t n, uint32_t *dst,
                         size_t pos[8], const size_t cnt[8])
{
    const __m256i shifts = _mm256_setr_epi32(0, 4, 8, 12, 16, 20, 24, 28);
    for (size_t j0 = 0; j0 < n; j0 += 1024) {
        size_t j1 = n - j0 > 1024 ? j0 + 1024 : n;
        for (unsigned ch = 0; ch < 8; ++ch) {
            if (cnt[ch] == 0)
                continue;
            const __m128i sh = _mm_cvtsi32_si128(7 - (int)ch);
            uint32_t *d = dst + pos[ch];
            for (size_t j = j0; j < j1; j += 16) {
                __m128i v = _mm_loadu_si128((const __m128i *)(mask + j));
                unsigned mm = (unsigned)_mm_movemask_epi8(_mm_sll_epi16(v, sh));
                if (mm == 0)
                    continue;
                unsigned lo = mm & 0xffu, hi = mm >> 8;
                __m256i a = _mm256_loadu_si256((const __m256i *)(list + j));
                __m256i pa = _mm256_srlv_epi32(_mm256_set1_epi32((int)pack_lanes[lo]), shifts);
                _mm256_storeu_si256((__m256i *)d, _mm256_permutevar8x32_epi32(a, pa));
                d += __builtin_popcount(lo);
                __m256i c = _mm256_loadu_si256((const __m256i *)(list + j + 8));
                __m256i pc = _mm256_srlv_epi32(_mm256_set1_epi32((int)pack_lanes[hi]), shifts);
                _mm256_storeu_si256((__m256i *)d, _mm256_permutevar8x32_epi32(c, pc));
                d += __builtin_popcount(hi);
            }
            pos[ch] = (size_t)(d - dst);
        }
    }
}
#endif

static void scatter(const uint32_t *list, const uint8_t *mask, size_t n, uint32_t *dst,
                    size_t pos[8], const size_t cnt[8])
{
#if HAVE_MASK_PASS_AVX2
    if (use_simd && __builtin_cpu_supports("avx2")) {
        scatter_avx2(list, mask, n, dst, pos, cnt);
        return;
    }
#endif
    (void)cnt;
    scatter_scalar(list, mask, n, dst, pos);
}

/* A build works on a copy of the particles (P, relative to root_min) in its own order, orig
 * mapping that order to particle indices. With `ascending` set, orig is ascending: the lists,
 * which start as 0 .. n-1 and are split by a stable scatter, are then ascending too, and a
 * leaf's entries are orig[list[j]] as they stand. The top of a build runs on the particles in
 * Morton order (the gathers of a node's particles stay close in memory) and sorts a leaf's
 * entries; a node of at most LOCAL_MAX particles is built from a local copy of them in index
 * order (`local`, reused): one sort of its n pairs instead of one per leaf below it, whose
 * lists hold the duplicates of every sphere that straddles their cells (at 1M particles of
 * the bench scene the leaves hold 20 entries per particle; the nodes where the build goes
 * local hold 2), and every later gather in the cache. */
#define LOCAL_MAX 4096

typedef struct builder {
    insitu__octree *t;
    const prel *P;             /* in build order */
    const uint32_t *orig;      /* build order -> particle index */
    bool ascending;            /* orig is ascending (see above) */
    uint32_t *lists;
    size_t lists_cap;
    uint8_t *mask;
    size_t mask_cap;
    uint32_t *tmp;             /* make_leaf's sort buffer */
    size_t tmp_cap;
    struct builder *local;     /* NULL, or the builder of the local copies */
    prel *lp;                  /* a local builder's particles and indices (its P and orig) */
    uint32_t *lid;
    size_t local_cap;
    uint64_t *pairs;           /* (index, list position) pairs being sorted, 2 * LOCAL_MAX */
    const uint32_t *init;      /* build_tree's first list; NULL: 0 .. n - 1 */
    struct deferral *defer;    /* the top of a threaded build (see there), or NULL */
    size_t lists_top;          /* with defer: end of the lists used so far (none is reused) */
} builder;

static void builder_free(builder *b)
{
    free(b->lists);
    free(b->mask);
    free(b->tmp);
    free(b->lp);
    free(b->lid);
    free(b->pairs);
    if (b->local) {
        builder_free(b->local);
        free(b->local);
    }
}

static void insertion_sort_u64(uint64_t *a, size_t n)
{
    for (size_t j = 1; j < n; ++j) {
        uint64_t v = a[j];
        size_t k = j;
        for (; k > 0 && a[k - 1] > v; --k)
            a[k] = a[k - 1];
        a[k] = v;
    }
}

static void insertion_sort_u32(uint32_t *e, size_t n)
{
    for (size_t j = 1; j < n; ++j) {
        uint32_t v = e[j];
        size_t k = j;
        for (; k > 0 && e[k - 1] > v; --k)
            e[k] = e[k - 1];
        e[k] = v;
    }
}

/* Writes the particle indices orig[list[j]] of a leaf's n entries to e, ascending (they are
 * distinct): insertion sort for short lists, else a least significant digit radix sort
 * (8-bit digits, as many as the largest index needs; a digit all n share is skipped), whose
 * first pass reads orig[list[j]] itself and which alternates between e and tmp[0 .. n) so
 * that the last pass lands in e. The lists come out of the build in spatial order,
 * unrelated to the index order; as a quicksort this was a fifth of the build's time. */
static void sort_entries(uint32_t *e, uint32_t *tmp, const uint32_t *orig, const uint32_t *list,
                         size_t n)
{
    if (n <= 48) {
        for (size_t j = 0; j < n; ++j)
            e[j] = orig[list[j]];
        insertion_sort_u32(e, n);
        return;
    }
    /* (the bytes that are the same everywhere left out, as in sort_pairs) */
    uint32_t any = 0, all = ~0u;
    for (size_t j = 0; j < n; ++j) {
        uint32_t v = orig[list[j]];
        any |= v;
        all &= v;
    }
    uint32_t differ = any ^ all;
    int pass[4], passes = 0;
    for (int d = 0; d < 4; ++d)
        if ((differ >> (8 * d)) & 0xffu)
            pass[passes++] = d;
    if (passes == 0) {         /* cannot happen for distinct indices; kept total */
        for (size_t j = 0; j < n; ++j)
            e[j] = orig[list[j]];
        return;
    }
    size_t hist[4][256];
    memset(hist, 0, sizeof hist);
    for (size_t j = 0; j < n; ++j) {
        uint32_t v = orig[list[j]];
        for (int pi = 0; pi < passes; ++pi)
            hist[pi][(v >> (8 * pass[pi])) & 0xffu]++;
    }
    uint32_t *dst = passes % 2 ? e : tmp, *src = NULL;
    for (int pi = 0; pi < passes; ++pi) {
        int d = pass[pi];
        size_t *h = hist[pi], sum = 0;
        for (int k = 0; k < 256; ++k) {
            size_t c = h[k];
            h[k] = sum;
            sum += c;
        }
        if (pi == 0) {
            for (size_t j = 0; j < n; ++j) {
                uint32_t v = orig[list[j]];
                dst[h[(v >> (8 * d)) & 0xffu]++] = v;
            }
        } else {
            for (size_t j = 0; j < n; ++j) {
                uint32_t v = src[j];
                dst[h[(v >> (8 * d)) & 0xffu]++] = v;
            }
        }
        src = dst;
        dst = dst == e ? tmp : e;
    }
}

static bool vec_push(u32vec *v, uint32_t x)
{
    if (v->n == v->cap && !grow((void **)&v->v, &v->cap, v->n + 1, sizeof *v->v))
        return false;
    v->v[v->n++] = x;
    return true;
}

static void note_dirty(insitu__octree *t, uint32_t node)
{
    if (!t->tracking || (t->nodes[node].flags & NODE_DIRTY))
        return;
    /* Out of memory here only loses the mark: the caller checks dirty_failed. */
    if (vec_push(&t->dirty_nodes, node))
        t->nodes[node].flags |= NODE_DIRTY;
    else
        t->dirty_failed = true;
}

/* A block of 8 children: a freed one when there is one, else appended. NONE when out of
 * memory or out of 32-bit indices. */
static uint32_t alloc_block(insitu__octree *t)
{
    if (t->free_blocks.n > 0)
        return t->free_blocks.v[--t->free_blocks.n];
    if (t->node_count > (size_t)NONE - 8)
        return NONE;
    if (!grow((void **)&t->nodes, &t->node_cap, t->node_count + 8, sizeof *t->nodes))
        return NONE;
    uint32_t first = (uint32_t)t->node_count;
    t->node_count += 8;
    return first;
}

static bool note_entries(insitu__octree *t, size_t first, size_t count)
{
    if (t->erange_count == t->erange_cap &&
        !grow((void **)&t->eranges, &t->erange_cap, t->erange_count + 1, sizeof *t->eranges))
        return false;
    t->eranges[t->erange_count++] = (insitu__word_range){first, count};
    return true;
}

/* A threaded build (see insitu__octree_build_threads) runs the top of the tree on one thread
 * and leaves every node of at most `cut` particles, with its whole subtree, to the workers: a
 * job. The sequential build makes such a subtree's node blocks and entries in one run, right
 * when it pops the node; so the job's output goes back in at the node and entry counts the
 * top had when it deferred the job, and everything the top made after it moves up by the
 * job's size. jobs_before of a top block (blk_jobs) or leaf (leaf_jobs: for its entries) is
 * the number of jobs deferred before it was made; that and the jobs' sizes place it. */
typedef struct job {
    task tk;                   /* tk.off: in the top builder's lists, which stay put */
    size_t nodes_at, entries_at;   /* the top's node and entry counts when it was deferred */
    int arena;                 /* -1 until done: the worker whose arena holds its output */
    size_t root, node_end;     /* arena nodes: its root, then its blocks up to node_end */
    size_t e0, e1;             /* arena entries */
    bool direct;               /* built in place in the final arrays (see build_jobs) */
    onode root_state;          /* direct: its root as built (links final) */
} job;

#define JOB_ROOT UINT32_MAX    /* leaf_jobs of a job's root */

typedef struct deferral {
    size_t cut;
    int threads;               /* the build's (for mask_pass_threads) */
    job *jobs;
    size_t njobs, jobs_cap;
    u32vec blk_jobs;           /* per top block */
    u32vec leaf_jobs;          /* per top node; JOB_ROOT for a job's root */
} deferral;

/* LEAF SLACK. A fresh build packs its lists end to end, so the first update after it found
 * no room in any list it edited: each moved to the end of the entries (a copy of most of them,
 * the entries and their GPU buffer grown, their new pages faulted in), and that first update
 * cost 5 to 7 rebuilds at 1M particles. The automatic choice (render_gl.c) measured that
 * cost, rebuilt from then on and re-measured the same cost at every probe. A build for a
 * renderer that updates (INSITU__BUILD_SLACK) reserves each leaf of n particles
 * n + 2 + n / GAP_EVERY words, zeros after the list: the list rewritten with holes (a header
 * word and a hole every GAP_EVERY, HOLES) with one more particle, or dense with 2 + n / 8
 * more, fits in place; a list that grew past that keeps fewer holes (lay_out_gapped). An
 * eighth more entry words, beyond what the auto threshold's budget counts (the packed tree:
 * insitu__octree_build_auto; without the slack at 150,000 and 1,000,000 bench particles it
 * was the default settings that went without it). */
#define GAP_EVERY 8

static inline size_t gapped_span(size_t n)
{
    return n + (n - 1) / GAP_EVERY;
}

static inline size_t leaf_slack_words(size_t n)
{
    return n > 0 ? n + 2 + n / GAP_EVERY : 0;
}

static inline size_t leaf_reserve(const insitu__octree *t, size_t n)
{
    return t->slack ? leaf_slack_words(n) : n;
}

static bool alloc_entries_least(insitu__octree *t, size_t least, size_t *cap, uint32_t *off);

static insitu_result make_leaf(builder *b, uint32_t node, const uint32_t *list, size_t n,
                               insitu__msg *m)
{
    insitu__octree *t = b->t;
    size_t cap = leaf_reserve(t, n);
    uint32_t off;
    if (t->tracking && n > 0) {
        /* an update's split: a reservation another list gave up first (REUSE) */
        if (!alloc_entries_least(t, n + 2 + n / 32, &cap, &off))
            return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                                "octree update: no room for %zu more point entries (out of "
                                "memory, or past 2^32 - 1)", cap);
    } else {
        if (t->entry_count + cap > UINT32_MAX)
            return insitu__fail(m, INSITU_ERR_OVERFLOW,
                                "octree build: more than 2^32 - 1 point entries (32-bit offsets)");
        if (!grow((void **)&t->entries, &t->entry_cap, t->entry_count + cap, sizeof *t->entries))
            return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                                "octree build: out of memory for %zu point entries",
                                t->entry_count + cap);
        off = (uint32_t)t->entry_count;
        t->entry_count += cap;
        t->entry_live += cap;
    }
    onode *nd = &t->nodes[node];
    nd->internal = 0;
    nd->link = off;
    nd->count = (uint32_t)n;
    nd->cap = (uint32_t)cap;
    uint32_t *e = t->entries + off;
    if (b->ascending) {
        for (size_t j = 0; j < n; ++j)
            e[j] = b->orig[list[j]];
    } else {
        if (!grow((void **)&b->tmp, &b->tmp_cap, n > 0 ? n : 1, sizeof *b->tmp))
            return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                                "octree build: out of memory for a leaf of %zu particles", n);
        sort_entries(e, b->tmp, b->orig, list, n);
    }
    if (cap > n)
        memset(e + n, 0, (cap - n) * sizeof *e);
    if (b->defer)
        b->defer->leaf_jobs.v[node] = (uint32_t)b->defer->njobs;
    note_dirty(t, node);
    if (t->tracking && n > 0 && !note_entries(t, nd->link, n))
        t->dirty_failed = true;
    return INSITU_OK;
}

/* Sorts n (index << 32 | list position) pairs by index (distinct): insertion sort for short runs,
 * else a radix sort on the index bytes that differ; tmp holds n pairs. */
static void sort_pairs(uint64_t *a, uint64_t *tmp, size_t n)
{
    if (n <= 48) {
        insertion_sort_u64(a, n);
        return;
    }
    /* Only the bytes that differ somewhere get a histogram and a pass: counting a byte that
     * is the same everywhere (the top one, below 2^24 particles) is a chain of increments of
     * one counter, which was most of this sort's time. */
    uint32_t any = 0, all = ~0u;
    for (size_t j = 0; j < n; ++j) {
        uint32_t v = (uint32_t)(a[j] >> 32);
        any |= v;
        all &= v;
    }
    uint32_t differ = any ^ all;
    size_t hist[4][256];
    uint64_t *src = a, *dst = tmp;
    for (int d = 0; d < 4; ++d) {
        if (((differ >> (8 * d)) & 0xffu) == 0)
            continue;
        size_t *h = hist[d], sum = 0;
        memset(h, 0, sizeof hist[d]);
        for (size_t j = 0; j < n; ++j)
            h[(src[j] >> (32 + 8 * d)) & 0xffu]++;
        for (int k = 0; k < 256; ++k) {
            size_t c = h[k];
            h[k] = sum;
            sum += c;
        }
        for (size_t j = 0; j < n; ++j)
            dst[h[(src[j] >> (32 + 8 * d)) & 0xffu]++] = src[j];
        uint64_t *sw = src;
        src = dst;
        dst = sw;
    }
    if (src != a)
        memcpy(a, src, n * sizeof *a);
}

/* Sorts n uint32 ascending: insertion sort for short runs, else a radix sort on the bytes
 * that differ (as sort_pairs); tmp holds n. */
static void sort_u32(uint32_t *a, uint32_t *tmp, size_t n)
{
    if (n <= 48) {
        insertion_sort_u32(a, n);
        return;
    }
    uint32_t any = 0, all = ~0u;
    for (size_t j = 0; j < n; ++j) {
        any |= a[j];
        all &= a[j];
    }
    uint32_t differ = any ^ all, *src = a, *dst = tmp;
    for (int d = 0; d < 4; ++d) {
        if (((differ >> (8 * d)) & 0xffu) == 0)
            continue;
        size_t h[256] = {0}, sum = 0;
        for (size_t j = 0; j < n; ++j)
            h[(src[j] >> (8 * d)) & 0xffu]++;
        for (int k = 0; k < 256; ++k) {
            size_t c = h[k];
            h[k] = sum;
            sum += c;
        }
        for (size_t j = 0; j < n; ++j)
            dst[h[(src[j] >> (8 * d)) & 0xffu]++] = src[j];
        uint32_t *sw = src;
        src = dst;
        dst = sw;
    }
    if (src != a)
        memcpy(a, src, n * sizeof *a);
}

static insitu_result build_tree(builder *b, task start, size_t n, insitu__msg *m);
static void mask_pass_threads(int threads, const prel *P, const uint32_t *list, size_t n,
                              const double lo[3], const double mid[3], const double hi[3],
                              uint8_t *mask, size_t cnt[8]);

/* Builds the subtree of task tk (b->P[list[j]], not ascending) from a local copy of its
 * particles in index order (see builder). */
static insitu_result build_local(builder *b, const task *tk, insitu__msg *m)
{
    size_t n = tk->count;
    if (!b->local && !(b->local = calloc(1, sizeof *b->local)))
        goto oom;
    builder *lb = b->local;
    if (!lb->pairs) {
        lb->lp = malloc(LOCAL_MAX * sizeof *lb->lp);
        lb->lid = malloc(LOCAL_MAX * sizeof *lb->lid);
        lb->pairs = malloc(2 * LOCAL_MAX * sizeof *lb->pairs);
        if (!lb->lp || !lb->lid || !lb->pairs)
            goto oom;
    }
    /* Sort (index, j) pairs; then the rank of list entry j is where its pair landed, and
     * the particles are copied in list order (P read front to back, the copy in the cache). */
    const uint32_t *list = b->lists + tk->off;
    uint64_t *a = lb->pairs;
    uint32_t *rank = (uint32_t *)(a + LOCAL_MAX);
    for (size_t j = 0; j < n; ++j)
        a[j] = (uint64_t)b->orig[list[j]] << 32 | j;
    sort_pairs(a, a + LOCAL_MAX, n);
    for (size_t k = 0; k < n; ++k) {
        lb->lid[k] = (uint32_t)(a[k] >> 32);
        rank[(uint32_t)a[k]] = (uint32_t)k;
    }
    for (size_t j = 0; j < n; ++j)
        lb->lp[rank[j]] = b->P[list[j]];
    lb->t = b->t;
    lb->P = lb->lp;
    lb->orig = lb->lid;
    lb->ascending = true;
    task lt = *tk;
    lt.off = 0;
    return build_tree(lb, lt, n, m);
oom:
    return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                        "octree build: out of memory for a node of %zu particles", n);
}

/* Split rule (see the top of the file): a node holding n > T particles, below max_depth, is
 * split unless its children's counts sum to at least SPLIT_GAIN * (n - T). */
static bool worth_splitting(size_t n, size_t sum, size_t T)
{
    return (uint64_t)sum + (uint64_t)SPLIT_GAIN * T < (uint64_t)SPLIT_GAIN * n;
}

/* Builds the subtree of task `start` from b->P[0 .. n) (the particles in the task's cell). */
static insitu_result build_tree(builder *b, task start, size_t n, insitu__msg *m)
{
    insitu__octree *t = b->t;
    const size_t T = (size_t)t->leaf_threshold;
    const int D = t->max_depth;
    insitu_result res;
    /* Pending nodes: at most 8 per level. */
    task stack[8 * (MAX_DEPTH_LIMIT + 2)];
    int sp = 0;

    /* Room for the lists stacked above the first one from the start (the children's lists
     * of the top levels add up to ~3n here; a threaded build's top keeps all of its lists,
     * ~5n): growing by realloc copies them. Address space: only the pages used are backed. */
    size_t room = b->defer ? 8 : 4;
    if (n > (SIZE_MAX - 64) / room ||
        !grow((void **)&b->lists, &b->lists_cap, room * n + 64, sizeof *b->lists))
        goto oom;
    if (b->init) {
        memcpy(b->lists, b->init, n * sizeof *b->lists);
    } else {
        for (size_t i = 0; i < n; ++i)
            b->lists[i] = (uint32_t)i;
    }
    b->lists_top = n;
    stack[sp++] = start;

    while (sp > 0) {
        task tk = stack[--sp];
        if (b->defer && tk.count <= b->defer->cut && tk.node != start.node) {
            deferral *d = b->defer;
            if (d->njobs == d->jobs_cap &&
                !grow((void **)&d->jobs, &d->jobs_cap, d->njobs + 1, sizeof *d->jobs))
                goto oom;
            d->jobs[d->njobs++] = (job){tk, t->node_count, t->entry_count, -1, 0, 0, 0, 0, false,
                                (onode){0, 0, 0, 0, 0, 0, 0, 0, 0, 0}};
            d->leaf_jobs.v[tk.node] = JOB_ROOT;
            continue;
        }
        if (!b->ascending && tk.count <= LOCAL_MAX) {
            if ((res = build_local(b, &tk, m)) != INSITU_OK)
                return res;
            continue;
        }
        int depth = t->nodes[tk.node].depth;
        /* Every list above this one is dead, but for a deferred job's. */
        size_t top = b->defer ? b->lists_top : tk.off + tk.count;

        if (!grow((void **)&b->mask, &b->mask_cap, tk.count + SCATTER_PAD, 1))
            goto oom;
        double h = ldexp(t->root_size, -(depth + 1));
        double lo[3], mid[3], hi[3];
        for (int k = 0; k < 3; ++k) {
            lo[k] = (double)(2u * tk.coord[k]) * h;
            mid[k] = (double)(2u * tk.coord[k] + 1u) * h;
            hi[k] = (double)(2u * tk.coord[k] + 2u) * h;
        }
        const uint32_t *list = b->lists + tk.off;
        uint8_t *mask = b->mask;
        size_t cnt[8] = {0};
        if (b->defer)
            mask_pass_threads(b->defer->threads, b->P, list, tk.count, lo, mid, hi, mask, cnt);
        else
            mask_pass(b->P, list, tk.count, lo, mid, hi, mask, cnt);
        size_t sum = 0;
        for (int ch = 0; ch < 8; ++ch)
            sum += cnt[ch];
        if (depth > 0 && !worth_splitting(tk.count, sum, T)) {
            if ((res = make_leaf(b, tk.node, list, tk.count, m)) != INSITU_OK)
                return res;
            t->nodes[tk.node].csum = (uint32_t)sum;
            t->nodes[tk.node].flags |= NODE_CSUM;
            continue;
        }

        /* Split: a block of 8 children, their lists stacked above this one. */
        if (t->node_count > (size_t)NONE - 8 && t->free_blocks.n == 0)
            return insitu__fail(m, INSITU_ERR_OVERFLOW, "octree build: more than 2^32 nodes");
        uint32_t first_child = alloc_block(t);
        if (first_child == NONE)
            goto oom;
        if (b->defer) {
            deferral *d = b->defer;
            if (!vec_push(&d->blk_jobs, (uint32_t)d->njobs))
                goto oom;
            for (int ch = 0; ch < 8; ++ch)
                if (!vec_push(&d->leaf_jobs, 0))
                    goto oom;
        }
        /* Each child's list gets SCATTER_PAD spare slots, the target of the scatter's stores
         * past its end (see scatter), and the list one as much room to be read past its end. */
        if (top > SIZE_MAX - sum - 9 * SCATTER_PAD ||
            !grow((void **)&b->lists, &b->lists_cap, top + sum + 9 * SCATTER_PAD, sizeof *b->lists))
            goto oom;
        list = b->lists + tk.off;
        t->nodes[tk.node].internal = 1;
        t->nodes[tk.node].flags &= (uint8_t)~NODE_CSUM;
        t->nodes[tk.node].link = first_child;
        t->nodes[tk.node].count = (uint32_t)tk.count;
        t->nodes[tk.node].cap = 0;
        note_dirty(t, tk.node);
        size_t pos[8], o = top;
        for (unsigned ch = 0; ch < 8; ++ch) {
            t->nodes[first_child + ch] = (onode){tk.node, 0, 0, 0, 0, 0, (uint8_t)(depth + 1), 0, 0, 0};
            note_dirty(t, first_child + ch);
            pos[ch] = o;
            o += cnt[ch] + SCATTER_PAD;
        }
        b->lists_top = o;
        memset(mask + tk.count, 0, SCATTER_PAD);
        scatter(list, mask, tk.count, b->lists, pos, cnt);
        for (unsigned ch = 0; ch < 8; ++ch) {
            size_t off = pos[ch] - cnt[ch];
            if (cnt[ch] <= T || depth + 1 >= D) {
                if ((res = make_leaf(b, first_child + ch, b->lists + off, cnt[ch], m)) != INSITU_OK)
                    return res;
                continue;
            }
            task c = {first_child + ch,
                      {2u * tk.coord[0] + (ch & 1u), 2u * tk.coord[1] + ((ch >> 1) & 1u),
                       2u * tk.coord[2] + (ch >> 2)},
                      off, cnt[ch]};
            stack[sp++] = c;
        }
    }
    return INSITU_OK;
oom:
    return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                        "octree build: out of memory (%zu nodes, %zu point entries so far)",
                        t->node_count, t->entry_count);
}

static void compute_stats(insitu__octree *t)
{
    insitu__octree_stats *s = &t->stats;
    memset(s, 0, sizeof *s);
    s->nodes = t->node_count;
    s->entry_words = t->entry_count;
    s->reserved_words = t->entry_live;
    for (size_t i = 0; i < t->node_count; ++i) {
        const onode *nd = &t->nodes[i];
        if (nd->flags & NODE_FREE) {
            s->nodes--;
            continue;
        }
        if (nd->internal) {
            s->internal_nodes++;
            continue;
        }
        s->leaves++;
        if (nd->count == 0)
            s->empty_leaves++;
        s->point_entries += nd->count;
        if (nd->depth > s->depth)
            s->depth = nd->depth;
        if (nd->count > s->max_leaf_count)
            s->max_leaf_count = nd->count;
    }
}

/* ------------------------------------------------------------------ threaded build */

#define MAX_BUILD_THREADS 64
#define AUTO_THREADS_CAP 8     /* `auto`: the CPUs the process may run on, at most this */
#define MIN_PER_THREAD 20000   /* particles per extra thread, below which it costs more */

/* Tests: at most this many threads are started by a build (the rest "fail to start"). */
static _Atomic int thread_start_limit = MAX_BUILD_THREADS;

void insitu__octree_set_thread_limit(int k)
{
    thread_start_limit = k < 0 ? 0 : k;
}

/* Tests: every job a started thread takes fails as out of memory (after building half). */
static _Atomic int worker_oom = 0;

void insitu__octree_set_worker_oom(int on)
{
    worker_oom = on;
}

int insitu__octree_auto_threads(void)
{
#if defined(__linux__) && defined(CPU_COUNT)
    cpu_set_t set;
    if (sched_getaffinity(0, sizeof set, &set) == 0) {
        int c = CPU_COUNT(&set);
        return c < 1 ? 1 : c > AUTO_THREADS_CAP ? AUTO_THREADS_CAP : c;
    }
#endif
    return 1;
}

typedef void (*par_fn)(void *ctx, int id);
typedef struct par_arg {
    par_fn fn;
    void *ctx;
    int id;
} par_arg;

static void *par_main(void *p)
{
    par_arg *a = p;
    a->fn(a->ctx, a->id);
    return NULL;
}

/* Runs fn(ctx, id) for id = 0 .. k-1 at once, 0 on the calling thread, and returns k when
 * all have returned: want, or fewer when a thread could not be started (fn takes its work in
 * pieces from a shared counter, so any k does all of it). The threads block every signal:
 * the simulation's handlers run on its own threads. None outlives the call. */
static int run_parallel(int want, par_fn fn, void *ctx)
{
    pthread_t th[MAX_BUILD_THREADS];
    par_arg args[MAX_BUILD_THREADS];
    int started = 0, limit = thread_start_limit;
    if (want > MAX_BUILD_THREADS)
        want = MAX_BUILD_THREADS;
    if (want > 1) {
        sigset_t all, old;
        sigfillset(&all);
        bool masked = pthread_sigmask(SIG_SETMASK, &all, &old) == 0;
        for (int i = 1; i < want && started < limit; ++i) {
            args[i] = (par_arg){fn, ctx, i};
            if (pthread_create(&th[i], NULL, par_main, &args[i]) != 0)
                break;
            started++;
        }
        if (masked)
            pthread_sigmask(SIG_SETMASK, &old, NULL);
    }
    fn(ctx, 0);
    for (int i = 1; i <= started; ++i)
        pthread_join(th[i], NULL);
    return started + 1;
}

int insitu__run_parallel(int want, insitu__par_fn fn, void *ctx)
{
    return run_parallel(want, fn, ctx);
}

int insitu__octree_threads(const insitu__octree *t)
{
    return t->threads;
}

/* fn(ctx, k) for the pieces k = 0 .. count-1, each taken once, by whichever of `threads`
 * threads (run_parallel) asks for it next. */
typedef void (*piece_fn)(void *ctx, size_t k);
typedef struct pieces_pass {
    piece_fn fn;
    void *ctx;
    size_t count;
    _Atomic size_t next;
} pieces_pass;

static void pieces_worker(void *ctx, int id)
{
    (void)id;
    pieces_pass *pp = ctx;
    for (size_t k; (k = atomic_fetch_add(&pp->next, 1)) < pp->count;)
        pp->fn(pp->ctx, k);
}

static void run_pieces(int threads, size_t count, piece_fn fn, void *ctx)
{
    pieces_pass pp = {fn, ctx, count, 0};
    run_parallel(threads, pieces_worker, &pp);
}

void insitu__run_pieces(int threads, size_t count, insitu__piece_fn fn, void *ctx)
{
    run_pieces(threads, count, fn, ctx);
}

/* A threaded build's top (the nodes above its jobs, built on the calling thread) passes over a
 * big node's list in pieces on the build's threads. That top is a serial tenth of a 2-thread
 * build at 1M particles (13-16 ms); the passes in pieces took 1-3 ms off it (the scatters
 * and the first touch of the lists' pages stay serial). The masks are the same whoever
 * computes them, and the counts are summed piece by piece, so the tree is too. Out of
 * memory: the serial pass. */
#define PAR_MASK_MIN 65536
#define PAR_MASK_PIECE 16384

typedef struct mask_job {
    const prel *P;
    const uint32_t *list;
    size_t n;
    const double *lo, *mid, *hi;
    uint8_t *mask;
    size_t (*cnt)[8];          /* per piece */
} mask_job;

static void mask_piece(void *ctx, size_t k)
{
    const mask_job *j = ctx;
    size_t j0 = k * PAR_MASK_PIECE, j1 = j->n - j0 > PAR_MASK_PIECE ? j0 + PAR_MASK_PIECE : j->n;
    mask_pass(j->P, j->list + j0, j1 - j0, j->lo, j->mid, j->hi, j->mask + j0, j->cnt[k]);
}

static void mask_pass_threads(int threads, const prel *P, const uint32_t *list, size_t n,
                              const double lo[3], const double mid[3], const double hi[3],
                              uint8_t *mask, size_t cnt[8])
{
    size_t pieces = (n + PAR_MASK_PIECE - 1) / PAR_MASK_PIECE;
    size_t (*pc)[8] = threads > 1 && n >= PAR_MASK_MIN ? calloc(pieces, sizeof *pc) : NULL;
    if (!pc) {
        mask_pass(P, list, n, lo, mid, hi, mask, cnt);
        return;
    }
    mask_job j = {P, list, n, lo, mid, hi, mask, pc};
    run_pieces(threads, pieces, mask_piece, &j);
    for (size_t k = 0; k < pieces; ++k)
        for (int ch = 0; ch < 8; ++ch)
            cnt[ch] += pc[k][ch];
    free(pc);
}

/* The bits of a 4-bit value spread to every third bit. */
static uint32_t spread4(uint32_t v)
{
    v &= 0xfu;
    v = (v | (v << 4)) & 0x0c3u;
    v = (v | (v << 2)) & 0x249u;
    return v;
}

#define ORDER_BITS 4           /* per axis: 2^12 cells in the build order */

/* The top of the build (nodes of more than LOCAL_MAX particles) visits a node's particles in
 * list order; in the order of a coarse Morton code of their centres (a 16^3 grid over the
 * root box, one counting pass), the particles of one node lie in a few runs of P instead of
 * all over it, and so do the ones a local copy gathers (the order only affects speed, never
 * the tree). One pass reads the particles in index order and writes each to its cell's run
 * (4096 write streams, which the cache holds), instead of sorting finer codes and gathering
 * the particles in that order (a fifth of the build at 1M particles). Fills P in that order
 * and returns order -> particle index (malloc'd), or NULL when out of memory. */
#define ORDER_CHUNKS 16        /* pieces of the particle range a threaded order runs in */

typedef struct order_pass {
    const insitu__particle_set *ps;
    const insitu__octree *t;
    prel *P;
    uint32_t *idx;
    uint16_t *key;
    size_t *hist;              /* per piece: CELLS counts, then (after the sums) offsets */
    size_t pieces;
    int stage;                 /* 0: keys and counts, 1: scatter */
} order_pass;

static void order_fn(void *ctx, size_t k)
{
    enum { CELLS = 1 << (3 * ORDER_BITS) };
    order_pass *o = ctx;
    const insitu__particle_set *ps = o->ps;
    const size_t n = ps->count;
    const double scale = (double)(1 << ORDER_BITS) / o->t->root_size, top = (1 << ORDER_BITS) - 1;
    {
        size_t i0 = n * k / o->pieces, i1 = n * (k + 1) / o->pieces;
        size_t *hist = o->hist + k * CELLS;
        if (o->stage == 0) {
            for (size_t i = i0; i < i1; ++i) {
                uint32_t code = 0;
                for (int a = 0; a < 3; ++a) {
                    double q = (ps->pos[3 * i + a] - o->t->root_min[a]) * scale;
                    uint32_t c = q <= 0.0 ? 0u : q >= top ? (uint32_t)top : (uint32_t)q;
                    code |= spread4(c) << a;
                }
                o->key[i] = (uint16_t)code;
                hist[code]++;
            }
        } else {
            for (size_t i = i0; i < i1; ++i) {
                size_t at = hist[o->key[i]]++;
                for (int a = 0; a < 3; ++a)
                    o->P[at].p[a] = ps->pos[3 * i + a] - o->t->root_min[a];
                o->P[at].r = ps->radius[i];
                o->idx[at] = (uint32_t)i;
            }
        }
    }
}

/* The top of the build (nodes of more than LOCAL_MAX particles) visits a node's particles in
 * list order; in the order of a coarse Morton code of their centres (a 16^3 grid over the
 * root box, one counting pass), the particles of one node lie in a few runs of P instead of
 * all over it, and so do the ones a local copy gathers (the order only affects speed, never
 * the tree). One pass reads the particles in index order and writes each to its cell's run
 * (4096 write streams, which the cache holds), instead of sorting finer codes and gathering
 * the particles in that order (a fifth of the build at 1M particles). With threads, the
 * particle range is cut in pieces, counted and scattered on every thread, a cell's run
 * holding its particles piece by piece: in index order, as one pass would. Fills P in that
 * order and returns order -> particle index (malloc'd), or NULL when out of memory. */
static uint32_t *spatial_order(const insitu__particle_set *ps, const insitu__octree *t, prel *P,
                               int threads)
{
    enum { CELLS = 1 << (3 * ORDER_BITS) };
    size_t n = ps->count;
    order_pass o = {0};
    o.ps = ps;
    o.t = t;
    o.P = P;
    o.pieces = threads > 1 ? ORDER_CHUNKS : 1;
    o.key = big_malloc(n * sizeof *o.key);
    o.idx = big_malloc(n * sizeof *o.idx);
    o.hist = calloc(o.pieces * CELLS, sizeof *o.hist);
    if (!o.key || !o.idx || !o.hist) {
        free(o.key); free(o.idx); free(o.hist);
        return NULL;
    }
    run_pieces(threads, o.pieces, order_fn, &o);
    size_t sum = 0;
    for (size_t c = 0; c < CELLS; ++c)
        for (size_t k = 0; k < o.pieces; ++k) {
            size_t h = o.hist[k * CELLS + c];
            o.hist[k * CELLS + c] = sum;
            sum += h;
        }
    o.stage = 1;
    run_pieces(threads, o.pieces, order_fn, &o);
    free(o.key);
    free(o.hist);
    return o.idx;
}

/* A threaded build's first pass: validate_particles' checks and sphere_box, in pieces. */
typedef struct scan_pass {
    const insitu__particle_set *ps;
    size_t pieces;
    size_t bad[ORDER_CHUNKS];  /* first bad particle of the piece, or its end */
    double box[ORDER_CHUNKS][7];
} scan_pass;

static void scan_fn(void *ctx, size_t k)
{
    scan_pass *sp = ctx;
    size_t n = sp->ps->count;
    size_t i0 = n * k / sp->pieces, i1 = n * (k + 1) / sp->pieces;
    sp->bad[k] = first_bad(sp->ps, i0, i1);
    if (sp->bad[k] == i1)
        sphere_box(sp->ps, i0, i1, sp->box[k]);
}

/* Checks the particles and finds their box (sphere_box) on `threads` threads; on bad input
 * the sequential check's message. Min and max are exact, so the box is the same. */
static insitu_result scan_particles(const insitu__particle_set *ps, int threads, double box[7],
                                    insitu__msg *m)
{
    scan_pass sp = {0};
    sp.ps = ps;
    sp.pieces = ORDER_CHUNKS;
    run_pieces(threads, sp.pieces, scan_fn, &sp);
    size_t n = ps->count;
    for (size_t k = 0; k < sp.pieces; ++k)
        if (sp.bad[k] != n * (k + 1) / sp.pieces)
            return validate_particles(ps, m);
    memcpy(box, sp.box[0], 7 * sizeof *box);
    for (size_t k = 1; k < sp.pieces; ++k) {
        if (n * (k + 1) / sp.pieces == n * k / sp.pieces)
            continue;                      /* an empty piece */
        for (int a = 0; a < 3; ++a) {
            if (sp.box[k][a] < box[a]) box[a] = sp.box[k][a];
            if (sp.box[k][3 + a] > box[3 + a]) box[3 + a] = sp.box[k][3 + a];
        }
        if (sp.box[k][6] < box[6]) box[6] = sp.box[k][6];
    }
    return INSITU_OK;
}

typedef struct fit_pass {
    const insitu__particle_set *ps;
    const insitu__octree *t;
    _Atomic bool bad;
} fit_pass;

static void fit_fn(void *ctx, size_t k)
{
    fit_pass *f = ctx;
    size_t n = f->ps->count;
    if (!atomic_load(&f->bad) &&
        !centres_fit(f->ps, f->t, n * k / ORDER_CHUNKS, n * (k + 1) / ORDER_CHUNKS))
        atomic_store(&f->bad, true);
}

static bool centres_fit_threads(const insitu__particle_set *ps, const insitu__octree *t,
                                int threads)
{
    fit_pass f = {0};
    f.ps = ps;
    f.t = t;
    run_pieces(threads, ORDER_CHUNKS, fit_fn, &f);
    return !atomic_load(&f.bad);
}

/* One worker of a threaded build: the subtrees it built, one after another, in its arena (a
 * tree of its own: a job's root, then its blocks; its entries). */
typedef struct worker {
    insitu__octree arena;
    builder b;
    bool failed;               /* a job failed here (out of memory): it takes no more */
    insitu__msg m;
} worker;

/* BUILD REUSE. A rebuild's tree replaces the renderer's old one at once, and at 1,000,000
 * particles each build backed ~100 MB of fresh pages for its final nodes and entries while
 * the old tree's, as large, were freed a moment after: the kernel zeroing them (2 MiB a fault,
 * big_malloc) was a fifth to a third of a rebuild on this machine. insitu__octree_build_reuse
 * builds into the old tree's two arrays instead, their pages already backed. It holds no
 * more memory than a build beside the old tree did (less at the peak: the old tree's other
 * arrays go first), and it takes them only once the particles passed validation. */
typedef struct recycled {
    onode *nodes;
    size_t node_cap;
    uint32_t *entries;
    size_t entry_cap;
    bool taken;                /* some of it became the new tree's */
} recycled;

/* Gives what rc holds to the empty arrays *nodes and *entries (grown after as usual: a
 * large block grows by mremap, nothing copied). */
static void recycled_take(recycled *rc, onode **nodes, size_t *node_cap, uint32_t **entries,
                          size_t *entry_cap)
{
    if (!rc)
        return;
    if (rc->nodes && !*nodes) {
        *nodes = rc->nodes;
        *node_cap = rc->node_cap;
        rc->nodes = NULL;
        rc->taken = true;
    }
    if (rc->entries && !*entries) {
        *entries = rc->entries;
        *entry_cap = rc->entry_cap;
        rc->entries = NULL;
        rc->taken = true;
    }
}

static void recycled_free(recycled *rc)
{
    free(rc->nodes);
    free(rc->entries);
    rc->nodes = NULL;
    rc->entries = NULL;
}

typedef struct pbuild {
    insitu__octree *t;         /* the top */
    const uint32_t *lists;     /* the top builder's lists (the jobs' first lists) */
    deferral *d;
    worker *w;
    int nw;
    _Atomic unsigned char *claimed;    /* per job: taken by a thread */
    _Atomic long back;         /* the next job from the back is back - 1 */
    insitu__octree direct;     /* the final arrays, while the calling thread builds in them */
    insitu__msg dm;
    /* assembly */
    const size_t *pn, *pe;     /* node blocks' and entries' sizes of the jobs before job j */
    onode *nodes;              /* the final arrays */
    uint32_t *entries;
} pbuild;

static void worker_free(worker *w)
{
    free(w->arena.nodes);
    free(w->arena.entries);
    builder_free(&w->b);
}

/* Builds job j in w's arena. */
static insitu_result run_job(pbuild *pb, worker *w, int id, job *j)
{
    insitu__octree *a = &w->arena;
    if (!grow((void **)&a->nodes, &a->node_cap, a->node_count + 1, sizeof *a->nodes))
        return insitu__fail(&w->m, INSITU_ERR_OUT_OF_MEMORY,
                            "octree build: out of memory for a subtree's nodes");
    size_t r = a->node_count++, e0 = a->entry_count;
    a->nodes[r] = pb->t->nodes[j->tk.node];
    task s = j->tk;
    s.node = (uint32_t)r;
    s.off = 0;
    w->b.init = pb->lists + j->tk.off;
    insitu_result res = build_tree(&w->b, s, s.count, &w->m);
    w->b.init = NULL;
    if (res == INSITU_OK && id != 0 && worker_oom)   /* its output left in the arena, unused */
        res = insitu__fail(&w->m, INSITU_ERR_OUT_OF_MEMORY, "octree build: out of memory (test)");
    if (res == INSITU_OK) {
        j->root = r;
        j->node_end = a->node_count;
        j->e0 = e0;
        j->e1 = a->entry_count;
        j->arena = id;
    }
    return res;
}

/* The calling thread takes the jobs from the front, in order, and builds each in place in
 * the final arrays: all the jobs before it are its own, so it knows where it goes (see
 * build_jobs). It stops at the first job another thread took, or that failed. */
static void front_jobs(pbuild *pb)
{
    worker *w = &pb->w[0];
    insitu__octree *dt = &pb->direct;
    size_t spn = 0, spe = 0;
    for (size_t k = 0; k < pb->d->njobs; ++k) {
        if (atomic_exchange(&pb->claimed[k], 1))
            return;
        job *j = &pb->d->jobs[k];
        size_t base_n = j->nodes_at + spn, base_e = j->entries_at + spe;
        if (!grow((void **)&dt->nodes, &dt->node_cap, base_n, sizeof *dt->nodes))
            return;            /* left undone: built again after */
        /* The root in the slot before its blocks for the build (it belongs to the top, put
         * in place after), what was there kept. */
        onode saved = dt->nodes[base_n - 1];
        dt->nodes[base_n - 1] = pb->t->nodes[j->tk.node];
        dt->node_count = base_n;
        dt->entry_count = base_e;
        task s = j->tk;
        s.node = (uint32_t)(base_n - 1);
        s.off = 0;
        w->b.t = dt;
        w->b.init = pb->lists + j->tk.off;
        insitu_result res = build_tree(&w->b, s, s.count, &pb->dm);
        w->b.init = NULL;
        w->b.t = &w->arena;
        j->root_state = dt->nodes[base_n - 1];
        dt->nodes[base_n - 1] = saved;
        if (res != INSITU_OK)
            return;
        j->direct = true;
        j->arena = 0;
        j->root = base_n - 1;
        j->node_end = dt->node_count;
        j->e0 = base_e;
        j->e1 = dt->entry_count;
        spn += dt->node_count - base_n;
        spe += dt->entry_count - base_e;
    }
}

/* The other threads take the jobs from the back, each into its own arena. */
static void jobs_fn(void *ctx, int id)
{
    pbuild *pb = ctx;
    if (id == 0) {
        front_jobs(pb);
        return;
    }
    worker *w = &pb->w[id];
    for (;;) {
        long k = atomic_fetch_sub(&pb->back, 1) - 1;
        if (k < 0 || atomic_exchange(&pb->claimed[k], 1))
            return;
        if (run_job(pb, w, id, &pb->d->jobs[k]) != INSITU_OK)
            return;            /* the job is left undone: the caller builds it */
    }
}

/* Final index of top node i. */
static inline uint32_t top_final(const pbuild *pb, uint32_t i)
{
    if (i == 0 || i == NONE)
        return i;
    return (uint32_t)(i + pb->pn[pb->d->blk_jobs.v[(i - 1) / 8]]);
}

/* Copies job j's nodes (relocated) and entries into the final arrays. */
static void place_job(const pbuild *pb, size_t jx)
{
    const job *j = &pb->d->jobs[jx];
    if (j->direct)
        return;
    const insitu__octree *a = &pb->w[j->arena].arena;
    size_t base_n = j->nodes_at + pb->pn[jx], base_e = j->entries_at + pb->pe[jx];
    uint32_t root = top_final(pb, j->tk.node);
    uint32_t parent = top_final(pb, pb->t->nodes[j->tk.node].parent);
    for (size_t i = j->root; i < j->node_end; ++i) {
        onode nd = a->nodes[i];
        uint32_t at = i == j->root ? root : (uint32_t)(base_n + (i - j->root - 1));
        if (i == j->root)
            nd.parent = parent;
        else
            nd.parent = nd.parent == j->root ? root
                                             : (uint32_t)(base_n + (nd.parent - j->root - 1));
        if (nd.internal)
            nd.link = (uint32_t)(base_n + (nd.link - j->root - 1));
        else
            nd.link = (uint32_t)(base_e + (nd.link - j->e0));
        pb->nodes[at] = nd;
    }
    memcpy(pb->entries + base_e, a->entries + j->e0, (j->e1 - j->e0) * sizeof *pb->entries);
}

static void place_fn(void *ctx, size_t k)
{
    place_job(ctx, k);
}

/* The rest of a threaded build, after the top: the jobs on `threads` threads, the calling
 * one from the front in place in the final arrays, the others from the back each into an
 * arena; then the top's nodes and entries and the arenas' jobs copied into the final arrays
 * (the copies in parallel too), everything where the sequential build puts it. A job left
 * undone (a thread that ran out of memory) is built on the calling thread after. */
static insitu_result build_jobs(insitu__octree *t, builder *top, deferral *d, int threads,
                                recycled *rc, insitu__msg *m)
{
    insitu_result res = INSITU_OK;
    size_t J = d->njobs, n = t->particle_count;
    pbuild pb = {0};
    pb.t = t;
    pb.lists = top->lists;
    pb.d = d;
    size_t *pn = malloc((J + 1) * sizeof *pn), *pe = malloc((J + 1) * sizeof *pe);
    pb.claimed = calloc(J + 1, sizeof *pb.claimed);
    pb.w = calloc((size_t)threads, sizeof *pb.w);
    insitu__octree *dt = &pb.direct;
    if (!pn || !pe || !pb.claimed || !pb.w)
        goto oom;
    recycled_take(rc, &dt->nodes, &dt->node_cap, &dt->entries, &dt->entry_cap);
    /* The final arrays, reserved as the sequential build reserves its own. */
    if (!grow((void **)&dt->nodes, &dt->node_cap, t->node_count + n / 4 + 64, sizeof *dt->nodes))
        goto oom;
    if (n > SIZE_MAX / sizeof *dt->entries / ENTRY_RESERVE - 64 ||
        !grow((void **)&dt->entries, &dt->entry_cap, ENTRY_RESERVE * n + 64, sizeof *dt->entries))
        if (!grow((void **)&dt->entries, &dt->entry_cap, 2 * n + 64, sizeof *dt->entries))
            goto oom;
    dt->root_size = t->root_size;
    memcpy(dt->root_min, t->root_min, sizeof t->root_min);
    dt->leaf_threshold = t->leaf_threshold;
    dt->max_depth = t->max_depth;
    dt->slack = t->slack;
    pb.nw = threads;
    for (int i = 0; i < threads; ++i) {
        worker *w = &pb.w[i];
        w->arena.root_size = t->root_size;
        memcpy(w->arena.root_min, t->root_min, sizeof t->root_min);
        w->arena.leaf_threshold = t->leaf_threshold;
        w->arena.max_depth = t->max_depth;
        w->arena.slack = t->slack;
        w->b.t = &w->arena;
        w->b.P = top->P;
        w->b.orig = top->orig;
        /* Address space, as for the final entries (the calling thread's arena is only for
         * the jobs left over, if any). */
        if (i > 0 && (n > SIZE_MAX / sizeof(uint32_t) / ENTRY_RESERVE - 64 ||
                      !grow((void **)&w->arena.entries, &w->arena.entry_cap,
                            ENTRY_RESERVE * n + 64, sizeof(uint32_t))))
            (void)grow((void **)&w->arena.entries, &w->arena.entry_cap, 2 * n + 64,
                       sizeof(uint32_t));
    }
    atomic_store(&pb.back, (long)J);
    run_parallel(threads, jobs_fn, &pb);
    /* Whatever was left undone (a thread ran out of memory), here. */
    for (size_t k = 0; k < J; ++k) {
        if (d->jobs[k].arena >= 0)
            continue;
        if ((res = run_job(&pb, &pb.w[0], 0, &d->jobs[k])) != INSITU_OK) {
            if (m)
                memcpy(m->text, pb.w[0].m.text, sizeof m->text);
            goto done;
        }
    }
    /* Sizes, as the sequential build would have checked them. */
    pn[0] = pe[0] = 0;
    for (size_t k = 0; k < J; ++k) {
        pn[k + 1] = pn[k] + (d->jobs[k].node_end - d->jobs[k].root - 1);
        pe[k + 1] = pe[k] + (d->jobs[k].e1 - d->jobs[k].e0);
    }
    size_t nodes = t->node_count + pn[J], entries = t->entry_count + pe[J];
    if (nodes > (size_t)NONE) {
        res = insitu__fail(m, INSITU_ERR_OVERFLOW, "octree build: more than 2^32 nodes");
        goto done;
    }
    if (entries > UINT32_MAX) {
        res = insitu__fail(m, INSITU_ERR_OVERFLOW,
                           "octree build: more than 2^32 - 1 point entries (32-bit offsets)");
        goto done;
    }
    if (!grow((void **)&dt->nodes, &dt->node_cap, nodes, sizeof *dt->nodes) ||
        !grow((void **)&dt->entries, &dt->entry_cap, entries, sizeof *dt->entries)) {
        res = insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                           "octree build: out of memory for %zu nodes and %zu point entries",
                           nodes, entries);
        goto done;
    }
    pb.pn = pn;
    pb.pe = pe;
    pb.nodes = dt->nodes;
    pb.entries = dt->entries;
    /* The top's own nodes and entries (few), the roots of the jobs built in place, then
     * the other jobs. */
    for (uint32_t i = 0; i < t->node_count; ++i) {
        uint32_t lj = d->leaf_jobs.v[i];
        if (lj == JOB_ROOT)
            continue;
        onode nd = t->nodes[i];
        nd.parent = top_final(&pb, nd.parent);
        nd.link = nd.internal ? top_final(&pb, nd.link) : (uint32_t)(nd.link + pe[lj]);
        pb.nodes[top_final(&pb, i)] = nd;
    }
    for (size_t s = 0; s <= J; ++s) {
        size_t from = s == 0 ? 0 : d->jobs[s - 1].entries_at;
        size_t to = s < J ? d->jobs[s].entries_at : t->entry_count;
        if (to > from)
            memcpy(pb.entries + from + pe[s], t->entries + from, (to - from) * sizeof *pb.entries);
    }
    for (size_t k = 0; k < J; ++k) {
        const job *j = &d->jobs[k];
        if (!j->direct)
            continue;
        uint32_t root = top_final(&pb, j->tk.node);
        onode nd = j->root_state;
        nd.parent = top_final(&pb, t->nodes[j->tk.node].parent);
        pb.nodes[root] = nd;
        if (nd.internal)
            for (unsigned ch = 0; ch < 8; ++ch)
                pb.nodes[nd.link + ch].parent = root;
    }
    run_pieces(threads, J, place_fn, &pb);
    free(t->nodes);
    free(t->entries);
    t->nodes = dt->nodes;
    t->node_count = nodes;
    t->node_cap = dt->node_cap;
    t->entries = dt->entries;
    t->entry_count = t->entry_live = entries;
    t->entry_cap = dt->entry_cap;
    dt->nodes = NULL;
    dt->entries = NULL;
    goto done;
oom:
    res = insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "octree build: out of memory");
done:
    free(dt->nodes);
    free(dt->entries);
    if (pb.w)
        for (int i = 0; i < threads; ++i)
            worker_free(&pb.w[i]);
    free(pb.w);
    free((void *)pb.claimed);
    free(pn);
    free(pe);
    return res;
}

insitu_result insitu__octree_build(const insitu__particle_set *ps, int leaf_threshold, int max_depth,
                                   insitu__octree **out, insitu__msg *m)
{
    return insitu__octree_build_threads(ps, leaf_threshold, max_depth, 1, out, m);
}

insitu_result insitu__octree_build_threads(const insitu__particle_set *ps, int leaf_threshold,
                                           int max_depth, int threads, insitu__octree **out,
                                           insitu__msg *m)
{
    return insitu__octree_build_flags(ps, leaf_threshold, max_depth, threads, 0, out, m);
}

static insitu_result build_impl(const insitu__particle_set *ps, int leaf_threshold, int max_depth,
                                int threads, unsigned flags, insitu__octree **old,
                                insitu__octree **out, insitu__msg *m)
{
    insitu_result res = validate(ps, leaf_threshold, max_depth, false, out, m);
    if (res != INSITU_OK)
        return res;
    size_t n = ps->count;
    if (threads <= 0)
        threads = insitu__octree_auto_threads();
    if (threads > MAX_BUILD_THREADS)
        threads = MAX_BUILD_THREADS;
    int walk_threads = threads < WALK_THREADS ? threads : WALK_THREADS;
    if ((size_t)threads > n / MIN_PER_THREAD)
        threads = (int)(n / MIN_PER_THREAD);
    if (threads < 1 || n <= LOCAL_MAX)
        threads = 1;
    double box[7];
    if (threads > 1)
        res = scan_particles(ps, threads, box, m);
    else
        res = validate_particles(ps, m);
    if (res != INSITU_OK)
        return res;
    recycled rc = {0};
    if (old && *old) {         /* BUILD REUSE: its arrays, the rest of it freed */
        insitu__octree *o = *old;
        rc = (recycled){o->nodes, o->node_cap, o->entries, o->entry_cap, false};
        o->nodes = NULL;
        o->entries = NULL;
        insitu__octree_free(old);
        /* an old tree of many more particles: its arrays would stay that large (the nodes'
         * are never cut back), so they go */
        if (rc.node_cap / 2 > n / 4 + 1024) {
            free(rc.nodes);
            rc.nodes = NULL;
        }
        if (rc.entry_cap / 2 > ENTRY_RESERVE * n + 4096) {
            free(rc.entries);
            rc.entries = NULL;
        }
    }
    insitu__octree *t = calloc(1, sizeof *t);
    builder b = {0};
    deferral d = {0};
    if (!t)
        goto oom;
    t->leaf_threshold = leaf_threshold;
    t->holes = false;          /* dense lists (DENSE LISTS); holes: insitu__octree_set_holes */
    t->slack = (flags & INSITU__BUILD_SLACK) != 0;
    t->threads = walk_threads;
    t->max_depth = max_depth;
    t->particle_count = n;
    res = fit_root_box(ps, t, threads > 1 ? box : NULL, threads, m);
    if (res != INSITU_OK)
        goto fail;

    /* The entries: clustered scenes put 5 to 20 entries per particle, and growing by realloc
     * copied them (a tenth of the build). So reserve ENTRY_RESERVE per particle (address
     * space: only the pages written are backed), falling back to 2 per particle when that is
     * refused, and give back what is left over at the end. A threaded build's top makes few
     * entries (its workers reserve theirs). */
    if (threads == 1)          /* a threaded build's final arrays are build_jobs' */
        recycled_take(&rc, &t->nodes, &t->node_cap, &t->entries, &t->entry_cap);
    if (!grow((void **)&t->nodes, &t->node_cap, threads > 1 ? 1024 : n / 4 + 64, sizeof *t->nodes))
        goto oom;
    if (threads > 1) {
        if (!grow((void **)&t->entries, &t->entry_cap, 4096, sizeof *t->entries))
            goto oom;
    } else if (n > SIZE_MAX / sizeof *t->entries / ENTRY_RESERVE - 64 ||
               !grow((void **)&t->entries, &t->entry_cap, ENTRY_RESERVE * n + 64, sizeof *t->entries)) {
        if (!grow((void **)&t->entries, &t->entry_cap, 2 * n + 64, sizeof *t->entries))
            goto oom;
    }
    t->nodes[0] = (onode){NONE, 0, 0, 0, 0, 0, 0, 0, 0, 0};
    t->node_count = 1;

    b.t = t;
    prel *P = NULL;
    uint32_t *orig = NULL;
    if (n > 0 && !(P = big_malloc(n * sizeof *P)))
        goto oom;
    if (n > LOCAL_MAX) {
        if (!(orig = spatial_order(ps, t, P, threads))) {
            free(P);
            goto oom;
        }
    } else if (n > 0) {
        /* Small enough to be built in index order from the start (see builder). */
        if (!(orig = malloc(n * sizeof *orig))) {
            free(P);
            goto oom;
        }
        for (size_t i = 0; i < n; ++i) {
            orig[i] = (uint32_t)i;
            for (int k = 0; k < 3; ++k)
                P[i].p[k] = ps->pos[3 * i + k] - t->root_min[k];
            P[i].r = ps->radius[i];
        }
        b.ascending = true;
    }
    b.P = P;
    b.orig = orig;
    if (threads > 1) {
        size_t cut = n / (8 * (size_t)threads);
        d.cut = cut > LOCAL_MAX ? cut : LOCAL_MAX;
        d.threads = threads;
        if (!vec_push(&d.leaf_jobs, 0)) {
            free(P);
            free(orig);
            goto oom;
        }
        b.defer = &d;
    }
    res = build_tree(&b, (task){0, {0, 0, 0}, 0, n}, n, m);
    b.defer = NULL;
    if (res == INSITU_OK && threads > 1)
        res = build_jobs(t, &b, &d, threads, &rc, m);
    free(P);
    free(orig);
    builder_free(&b);
    free(d.jobs);
    free(d.blk_jobs.v);
    free(d.leaf_jobs.v);
    if (res != INSITU_OK)
        goto fail;
    /* Keep a quarter for the updates' appends; shrinking a large block moves nothing. */
    size_t keep = t->entry_count + t->entry_count / 4 + 64;
    if (keep < t->entry_cap) {
        uint32_t *e = realloc(t->entries, keep * sizeof *t->entries);
        if (e) {
            t->entries = e;
            t->entry_cap = keep;
        }
    }
    compute_stats(t);
    t->reused = rc.taken;
    recycled_free(&rc);
    *out = t;
    return INSITU_OK;
oom:
    builder_free(&b);
    free(d.jobs);
    free(d.blk_jobs.v);
    free(d.leaf_jobs.v);
    res = insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "octree build: out of memory (%zu particles)",
                       n);
fail:
    recycled_free(&rc);
    insitu__octree_free(&t);
    return res;
}

insitu_result insitu__octree_build_flags(const insitu__particle_set *ps, int leaf_threshold,
                                         int max_depth, int threads, unsigned flags,
                                         insitu__octree **out, insitu__msg *m)
{
    return build_impl(ps, leaf_threshold, max_depth, threads, flags, NULL, out, m);
}

insitu_result insitu__octree_build_reuse(const insitu__particle_set *ps, int leaf_threshold,
                                         int max_depth, int threads, unsigned flags,
                                         insitu__octree **old, insitu__octree **out, insitu__msg *m)
{
    return build_impl(ps, leaf_threshold, max_depth, threads, flags, old, out, m);
}

bool insitu__octree_reused(const insitu__octree *t)
{
    return t && t->reused;
}

bool insitu__octree_same(const insitu__octree *a, const insitu__octree *b)
{
    if (!a || !b || a->node_count != b->node_count || a->entry_count != b->entry_count ||
        a->entry_live != b->entry_live || a->particle_count != b->particle_count ||
        memcmp(a->root_min, b->root_min, sizeof a->root_min) != 0 ||
        a->root_size != b->root_size)
        return false;
    for (size_t i = 0; i < a->node_count; ++i) {
        const onode *x = &a->nodes[i], *y = &b->nodes[i];
        if (x->parent != y->parent || x->link != y->link || x->count != y->count ||
            x->cap != y->cap || x->csum != y->csum || x->depth != y->depth ||
            (leaf_gapped(x) && x->span != y->span) ||
            x->internal != y->internal || x->flags != y->flags)
            return false;
    }
    return a->entry_count == 0 ||
           memcmp(a->entries, b->entries, a->entry_count * sizeof *a->entries) == 0;
}

void insitu__octree_free(insitu__octree **t)
{
    if (!t || !*t)
        return;
    free((*t)->nodes);
    free((*t)->entries);
    free((*t)->free_blocks.v);
    for (int b = 0; b < FREE_CLASSES; ++b)
        free((*t)->free_ents[b].v);
    free((*t)->dirty_nodes.v);
    free((*t)->ranges);
    free((*t)->eranges);
    scratch_release(&(*t)->sc, 0);
    free(*t);
    *t = NULL;
}

void insitu__octree_get_stats(const insitu__octree *t, insitu__octree_stats *s)
{
    if (!s)
        return;
    if (!t) {
        memset(s, 0, sizeof *s);
        return;
    }
    *s = t->stats;
}

void insitu__octree_root(const insitu__octree *t, double min[3], double *size)
{
    if (!t)
        return;
    if (min)
        memcpy(min, t->root_min, sizeof t->root_min);
    if (size)
        *size = t->root_size;
}

void insitu__octree_for_each_leaf(const insitu__octree *t, insitu__leaf_fn fn, void *user)
{
    if (!t || !fn)
        return;
    struct { uint32_t node, coord[3]; } stack[8 * (MAX_DEPTH_LIMIT + 2)];
    int sp = 0;
    uint32_t *live = NULL;    /* a list with holes, without them */
    size_t live_cap = 0;
    stack[sp].node = 0;
    stack[sp].coord[0] = stack[sp].coord[1] = stack[sp].coord[2] = 0;
    sp++;
    while (sp > 0) {
        --sp;
        uint32_t i = stack[sp].node, q[3] = {stack[sp].coord[0], stack[sp].coord[1],
                                              stack[sp].coord[2]};
        const onode *nd = &t->nodes[i];
        if (nd->internal) {
            for (unsigned ch = 0; ch < 8; ++ch) {
                stack[sp].node = nd->link + ch;
                stack[sp].coord[0] = 2u * q[0] + (ch & 1u);
                stack[sp].coord[1] = 2u * q[1] + ((ch >> 1) & 1u);
                stack[sp].coord[2] = 2u * q[2] + (ch >> 2);
                sp++;
            }
        } else if (nd->count > 0) {
            const uint32_t *list = t->entries + nd->link;
            if (leaf_gapped(nd)) {
                if (!grow((void **)&live, &live_cap, nd->count, sizeof *live))
                    break;   /* out of memory: the leaves so far (a tests' function) */
                leaf_live(t, nd, live);
                list = live;
            }
            insitu__octree_leaf leaf = {nd->depth, {q[0], q[1], q[2]}, nd->count, list};
            fn(user, &leaf);
        }
    }
    free(live);
}

/* ------------------------------------------------------------------ incremental update */

static bool vec64_push(u64vec *v, uint64_t x)
{
    if (v->n == v->cap && !grow((void **)&v->v, &v->cap, v->n + 1, sizeof *v->v))
        return false;
    v->v[v->n++] = x;
    return true;
}

/* LSD radix sort of 64-bit keys on their bits from `from` up (passes of 8 bits, leaving out the
 * passes where every key has the same byte; stable, so keys equal in those bits keep their
 * order); tmp holds n keys. */
static void radix_sort_u64_from(uint64_t *a, uint64_t *tmp, size_t n, int from)
{
    if (n < 2)
        return;   /* (and a and tmp may be NULL: memcpy must not see them) */
    uint64_t all_or = 0, all_and = ~(uint64_t)0;
    for (size_t i = 0; i < n; ++i) {
        all_or |= a[i];
        all_and &= a[i];
    }
    uint64_t *src = a, *dst = tmp;
    for (int shift = from; shift < 64; shift += 8) {
        if ((((all_or ^ all_and) >> shift) & 0xffu) == 0)
            continue;
        size_t hist[256] = {0};
        for (size_t i = 0; i < n; ++i)
            hist[(src[i] >> shift) & 0xffu]++;
        size_t sum = 0;
        for (int b = 0; b < 256; ++b) {
            size_t c = hist[b];
            hist[b] = sum;
            sum += c;
        }
        for (size_t i = 0; i < n; ++i)
            dst[hist[(src[i] >> shift) & 0xffu]++] = src[i];
        uint64_t *sw = src;
        src = dst;
        dst = sw;
    }
    if (src != a)
        memcpy(a, src, n * sizeof *a);
}

static void radix_sort_u64(uint64_t *a, uint64_t *tmp, size_t n)
{
    radix_sort_u64_from(a, tmp, n, 0);
}

static int cmp_range(const void *a, const void *b)
{
    const insitu__word_range *x = a, *y = b;
    return x->first < y->first ? -1 : x->first > y->first;
}

/* The internal nodes a sphere's walk visits and the leaves (empty ones included) it reaches,
 * by the same child_mask the build uses, so membership is decided exactly as in the build. */
#define PC_NONE 15u   /* no would-be-children count kept for that leaf */

static bool walk_particle(const insitu__octree *t, const double c[3], double r, u32vec *inner,
                          u64vec *leaves)
{
    inner->n = leaves->n = 0;
    struct { uint32_t node, coord[3]; } stack[8 * (MAX_DEPTH_LIMIT + 2)];
    int sp = 0;
    double p[3];
    for (int k = 0; k < 3; ++k)
        p[k] = c[k] - t->root_min[k];
    stack[sp].node = 0;
    stack[sp].coord[0] = stack[sp].coord[1] = stack[sp].coord[2] = 0;
    sp++;
    while (sp > 0) {
        --sp;
        uint32_t node = stack[sp].node, q[3] = {stack[sp].coord[0], stack[sp].coord[1],
                                                 stack[sp].coord[2]};
        const onode *nd = &t->nodes[node];
        if (!vec_push(inner, node))
            return false;
        double h = t->cell[nd->depth + 1];
        double lo[3], mid[3], hi[3];
        for (int k = 0; k < 3; ++k) {
            lo[k] = (double)(2u * q[k]) * h;
            mid[k] = (double)(2u * q[k] + 1u) * h;
            hi[k] = (double)(2u * q[k] + 2u) * h;
        }
        unsigned mk = child_mask(p, r, lo, mid, hi);
        for (unsigned ch = 0; ch < 8; ++ch) {
            if (!((mk >> ch) & 1u))
                continue;
            uint32_t child = nd->link + ch;
            if (t->nodes[child].internal) {
                stack[sp].node = child;
                stack[sp].coord[0] = 2u * q[0] + (ch & 1u);
                stack[sp].coord[1] = 2u * q[1] + ((ch >> 1) & 1u);
                stack[sp].coord[2] = 2u * q[2] + (ch >> 2);
                sp++;
            } else {
                /* A leaf that keeps its would-be children's count sum also needs this
                 * sphere's share of it. */
                unsigned pc = PC_NONE;
                if (t->nodes[child].flags & NODE_CSUM) {
                    double h2 = h * 0.5, clo[3], cmid[3], chi[3];
                    for (int k = 0; k < 3; ++k) {
                        uint32_t cq = 2u * q[k] + ((ch >> k) & 1u);
                        clo[k] = (double)(2u * cq) * h2;
                        cmid[k] = (double)(2u * cq + 1u) * h2;
                        chi[k] = (double)(2u * cq + 2u) * h2;
                    }
                    pc = popcount8(child_mask(p, r, clo, cmid, chi));
                }
                if (!vec64_push(leaves, (uint64_t)child << 4 | pc))
                    return false;
            }
        }
    }
    return true;
}

/* WALK VIEW. walk_particle's time at 1M particles was not its arithmetic alone: a child_mask
 * for each inner node and another for each leaf that keeps a count sum (98% of them), and a
 * branch on each of a node's 8 children. Where the CPU has AVX-512, walk_view computes, at
 * each inner node, the sphere against its 64 grandchildren at once (grand_mask: the cell cut
 * in quarters along each axis, distances squared per axis, then (x + y) + z for every
 * quarter, 8 lanes a compare). A child's bit is the or of its 8 grandchildren's bits, and a
 * leaf child's share of its count sum their popcount, both exactly child_mask's:
 *   - the quarters' bounds (4q + m) h/4 are the children's (2q + c) h/2 and the grandchildren's
 *     (2(2q + c) + m') h/4 to the bit: the same real products, one rounding each, a power of
 *     two apart (walk_view is not used where a cell of the tree's depth would be subnormal);
 *   - along an axis a child's distance is the lesser of its two quarters' (the same
 *     subtraction, or 0), and rounding is monotone, so its (x + y) + z is the least of its
 *     grandchildren's: within r^2 exactly when one of them is.
 * The walk reads the nodes through `view`, a word per node made at the start of each update
 * (link << 2 | CSUM << 1 | internal: 280 KB at 1M particles, not the nodes' 2 MB), and its
 * children go to the stack or the leaves without a branch on which. Its leaves and inner
 * nodes, and their order, are walk_particle's (test: octree_update.walk_view_same). At 1M
 * particles it took a walk from ~1.2 to ~0.75 us on this machine (a probe of 20,000 walks). */
#if HAVE_MASK_PASS_AVX512
#define WALK_VIEW 1

/* bit i + 4j + 16k: the sphere (p, r^2) overlaps quarter (i, j, k) of the cell at q (cells of
 * 4 h4). */
__attribute__((target("avx512f,avx512bw,avx512vl,avx2,popcnt")))
static ALWAYS_INLINE uint64_t grand_mask(const double p[3], double r2, const uint32_t q[3],
                                         double h4)
{
    __m512d off = _mm512_set_pd(3, 2, 1, 0, 3, 2, 1, 0);
    __m512d base = _mm512_set_pd(4.0 * q[1], 4.0 * q[1], 4.0 * q[1], 4.0 * q[1], 4.0 * q[0],
                                 4.0 * q[0], 4.0 * q[0], 4.0 * q[0]);
    __m512d H = _mm512_set1_pd(h4), first = _mm512_add_pd(base, off);
    __m512d lo = _mm512_mul_pd(first, H);
    __m512d hi = _mm512_mul_pd(_mm512_add_pd(first, _mm512_set1_pd(1.0)), H);
    __m512d P = _mm512_set_pd(p[1], p[1], p[1], p[1], p[0], p[0], p[0], p[0]);
    /* axis_dist: max(lo - p, p - hi), then 0 for a negative (max with 0: the same value) */
    __m512d d = _mm512_max_pd(_mm512_max_pd(_mm512_sub_pd(lo, P), _mm512_sub_pd(P, hi)),
                              _mm512_setzero_pd());
    __m512d sq = _mm512_mul_pd(d, d);   /* x quarters in lanes 0-3, y in 4-7 */
    __m512d sx = _mm512_permutexvar_pd(_mm512_set_epi64(3, 2, 1, 0, 3, 2, 1, 0), sq);
    __m512d xy0 = _mm512_add_pd(sx, _mm512_permutexvar_pd(_mm512_set_epi64(5, 5, 5, 5, 4, 4, 4, 4), sq));
    __m512d xy1 = _mm512_add_pd(sx, _mm512_permutexvar_pd(_mm512_set_epi64(7, 7, 7, 7, 6, 6, 6, 6), sq));
    __m256d fz = _mm256_add_pd(_mm256_set1_pd(4.0 * q[2]), _mm256_set_pd(3, 2, 1, 0));
    __m256d hz = _mm256_set1_pd(h4), pz = _mm256_set1_pd(p[2]);
    __m256d lz = _mm256_mul_pd(fz, hz), uz = _mm256_mul_pd(_mm256_add_pd(fz, _mm256_set1_pd(1.0)), hz);
    __m256d dz = _mm256_max_pd(_mm256_max_pd(_mm256_sub_pd(lz, pz), _mm256_sub_pd(pz, uz)),
                               _mm256_setzero_pd());
    double sz[4];
    _mm256_storeu_pd(sz, _mm256_mul_pd(dz, dz));
    __m512d R2 = _mm512_set1_pd(r2);
    uint64_t m = 0;
    for (int k = 0; k < 4; ++k) {
        __m512d z = _mm512_set1_pd(sz[k]);
        uint64_t a = _mm512_cmp_pd_mask(_mm512_add_pd(xy0, z), R2, _CMP_LE_OQ);
        uint64_t b = _mm512_cmp_pd_mask(_mm512_add_pd(xy1, z), R2, _CMP_LE_OQ);
        m |= (a | b << 8) << (16 * k);
    }
    return m;
}

/* walk_particle through the view (see WALK VIEW); the same leaves and inner nodes in the same
 * order. */
__attribute__((target("avx512f,avx512bw,avx512vl,avx2,popcnt")))
static bool walk_view(const insitu__octree *t, const uint32_t *view, const double c[3], double r,
                      u32vec *inner, u64vec *leaves)
{
    inner->n = leaves->n = 0;
    struct { uint32_t node, depth, coord[3]; } stack[8 * (MAX_DEPTH_LIMIT + 2)];
    int sp = 0;
    double p[3], r2 = r * r;
    for (int k = 0; k < 3; ++k)
        p[k] = c[k] - t->root_min[k];
    stack[0].node = stack[0].depth = 0;
    stack[0].coord[0] = stack[0].coord[1] = stack[0].coord[2] = 0;
    sp = 1;
    while (sp > 0) {
        --sp;
        uint32_t node = stack[sp].node, depth = stack[sp].depth;
        uint32_t q[3] = {stack[sp].coord[0], stack[sp].coord[1], stack[sp].coord[2]};
        if (!vec_push(inner, node) ||
            (leaves->cap < leaves->n + 8 &&
             !grow((void **)&leaves->v, &leaves->cap, leaves->n + 8, sizeof *leaves->v)))
            return false;
        uint64_t g = grand_mask(p, r2, q, t->cell[depth + 2]);
        /* each child's 8 bits or'd onto its first, bit 2cx + 8cy + 32cz, then packed */
        uint64_t f = g | g >> 1;
        f |= f >> 4;
        f |= f >> 16;
        unsigned mk = (unsigned)((f & 1u) | (f >> 1 & 2u) | (f >> 6 & 4u) | (f >> 7 & 8u) |
                                 (f >> 28 & 16u) | (f >> 29 & 32u) | (f >> 34 & 64u) |
                                 (f >> 35 & 128u));
        uint32_t link = view[node] >> 2;
        uint64_t *lv = leaves->v;
        size_t ln = leaves->n;
        while (mk) {
            unsigned ch = (unsigned)__builtin_ctz(mk);
            mk &= mk - 1;
            unsigned sh = 2u * (ch & 1u) + 8u * ((ch >> 1) & 1u) + 32u * (ch >> 2);
            uint32_t child = link + ch, w = view[child], in = w & 1u;
            stack[sp].node = child;   /* kept when inner */
            stack[sp].depth = depth + 1;
            stack[sp].coord[0] = 2u * q[0] + (ch & 1u);
            stack[sp].coord[1] = 2u * q[1] + ((ch >> 1) & 1u);
            stack[sp].coord[2] = 2u * q[2] + (ch >> 2);
            sp += (int)in;
            unsigned pc = (unsigned)__builtin_popcountll(g & (UINT64_C(0x330033) << sh));
            lv[ln] = (uint64_t)child << 4 | (w & 2u ? pc : PC_NONE);   /* kept when a leaf */
            ln += !in;
        }
        leaves->n = ln;
    }
    return true;
}
#endif

/* The walk view of t into *view (see WALK VIEW); false where walk_particle walks instead (no
 * AVX-512, a scalar or AVX2 pass asked for, 2^30 nodes or more, a cell at the tree's depth
 * subnormal, out of memory). */
static bool make_view(const insitu__octree *t, u32vec *view)
{
#if WALK_VIEW
    if (use_simd < 2 || !have_avx512() || t->node_count >= (UINT32_C(1) << 30) ||
        !(t->cell[t->max_depth + 2] >= DBL_MIN) ||
        !grow((void **)&view->v, &view->cap, t->node_count, sizeof *view->v))
        return false;
    for (size_t i = 0; i < t->node_count; ++i) {
        const onode *nd = &t->nodes[i];
        view->v[i] = nd->internal ? nd->link << 2 | 1u : (nd->flags & NODE_CSUM) ? 2u : 0u;
    }
    view->n = t->node_count;
    return true;
#else
    (void)t;
    (void)view;
    return false;
#endif
}

/* Marks a node and its ancestors for the restructuring pass. */
static void touch_path(insitu__octree *t, uint32_t node)
{
    while (node != NONE && !(t->nodes[node].flags & NODE_TOUCHED)) {
        t->nodes[node].flags |= NODE_TOUCHED;
        node = t->nodes[node].parent;
    }
}

/* REUSE. A list that outgrows its reservation moves (relocate), and a leaf that splits or
 * merges away leaves its own; those words were holes for good, new reservations were appended
 * at the end of the entries, so the entries and their GPU buffer kept growing (at 1% of
 * 1,000,000 particles moved, 150,000 words a step: the GPU buffer regrown, a copy twice its
 * size, every 10 steps) until the update refused ("more holes than entries") and a rebuild
 * compacted them. Now a reservation given up goes to a free list by size class (floor(log2
 * words)), and a new one (a moved list, a split's children) is cut from the smallest class
 * whose every piece fits, or taken from a piece that holds at least what the list needs now
 * (`least`), else appended. A piece less than half again as big as asked is taken whole (the
 * list gets the room) rather than cut into a scrap; pieces under FREE_MIN words stay holes.
 * Neighbouring pieces are not joined, so scraps too small for what is asked still pile up,
 * slowly (test reuse_bounds_growth: a fifth of the words after 120 steps at leaf_threshold 16,
 * against one refused step at the 67th appending). */
#define FREE_MIN 4

static inline unsigned size_class(size_t words)
{
    return 63u - (unsigned)__builtin_clzll((unsigned long long)words);
}

static void release_entries(insitu__octree *t, size_t off, size_t words)
{
    if (words >= FREE_MIN)   /* out of memory here only keeps the words a hole */
        (void)vec64_push(&t->free_ents[size_class(words)], (uint64_t)off << 32 | words);
}

/* Piece i of size class b, cut to *cap words (all of it when the rest would be under
 * FREE_MIN: *cap grows), zeroed, at *off. */
static void take_piece(insitu__octree *t, unsigned b, size_t i, size_t *cap, uint32_t *off)
{
    u64vec *v = &t->free_ents[b];
    uint64_t e = v->v[i];
    v->v[i] = v->v[--v->n];
    size_t o = (size_t)(e >> 32), w = (size_t)(e & 0xffffffffu), want = *cap;
    if (w - want >= FREE_MIN && w - want >= want / 2)
        release_entries(t, o + want, w - want);
    else
        want = w;
    memset(t->entries + o, 0, want * sizeof *t->entries);
    *off = (uint32_t)o;
    *cap = want;
    t->entry_live += want;
}

/* Of the last FIT_SCAN pieces of class b, the first of at least `need` words; SIZE_MAX if
 * none. */
#define FIT_SCAN 16

static size_t fitting_piece(const insitu__octree *t, unsigned b, size_t need)
{
    const u64vec *v = &t->free_ents[b];
    for (size_t k = 0; k < v->n && k < FIT_SCAN; ++k)
        if ((v->v[v->n - 1 - k] & 0xffffffffu) >= need)
            return v->n - 1 - k;
    return SIZE_MAX;
}

/* A reservation of *cap words, at least `least` (<= *cap) where a piece given up by another
 * list has that much (*cap is then what was taken), zeroed, at *off: a piece of *cap words
 * from its own size class (the first that fits of the last FIT_SCAN) or the smallest class
 * above that has one (every piece there fits); else one of at least `least` words from the
 * classes of `least` and *cap; else at the end of the entries. False when out of memory or
 * past 32-bit offsets. */
static bool alloc_entries_least(insitu__octree *t, size_t least, size_t *cap, uint32_t *off)
{
    size_t want = *cap, i;
    if (want > 0 && !t->no_reuse) {
        unsigned own = size_class(want);
        if ((i = fitting_piece(t, own, want)) != SIZE_MAX) {
            take_piece(t, own, i, cap, off);
            return true;
        }
        for (unsigned b = own + 1; b < FREE_CLASSES; ++b)
            if (t->free_ents[b].n > 0) {
                take_piece(t, b, t->free_ents[b].n - 1, cap, off);
                return true;
            }
        if (least > 0 && least < want) {
            for (unsigned b = size_class(least); b <= own; ++b)
                if ((i = fitting_piece(t, b, least)) != SIZE_MAX) {
                    size_t w = (size_t)(t->free_ents[b].v[i] & 0xffffffffu);
                    *cap = w < want ? w : want;
                    take_piece(t, b, i, cap, off);
                    return true;
                }
        }
    }
    if (t->entry_count + want > UINT32_MAX ||
        !grow((void **)&t->entries, &t->entry_cap, t->entry_count + want, sizeof *t->entries))
        return false;
    *off = (uint32_t)t->entry_count;
    memset(t->entries + t->entry_count, 0, want * sizeof *t->entries);
    t->entry_count += want;
    t->entry_live += want;
    return true;
}

/* Gives `node` a new reservation of `words` and a quarter more at the end of the entries (its
 * old one, if a leaf's, becomes a hole); false when out of memory. */
static bool relocate(insitu__octree *t, uint32_t node, size_t words)
{
    size_t cap = words + words / 4 + 4;
    uint32_t off;
    /* never the node's own (given up after) */
    if (!alloc_entries_least(t, words + words / 16 + 2, &cap, &off))
        return false;
    onode *nd = &t->nodes[node];
    if (!nd->internal) {
        t->entry_live -= nd->cap;
        release_entries(t, nd->link, nd->cap);
    }
    nd->link = off;
    nd->cap = (uint32_t)cap;
    return true;
}

/* Gives leaf `node` (an internal node being collapsed, or a leaf) the list tmp[0 .. n) without
 * holes: in place when it fits its reservation, else in a new one with room to grow (the old
 * one becomes a hole). */
static bool set_leaf_list(insitu__octree *t, uint32_t node, const uint32_t *tmp, size_t n)
{
    onode *nd = &t->nodes[node];
    bool moved = false;
    if (n > nd->cap || nd->internal) {
        moved = true;
        if (!relocate(t, node, n))
            return false;
        nd = &t->nodes[node];
    }
    /* In place, only the words from the first difference to the last one (the GPU copy of
     * the words before and after is already right; words past the new count are unused). */
    size_t first = 0, end = n;
    if (!moved && !leaf_gapped(nd)) {
        size_t common = n < nd->count ? n : nd->count;
        const uint32_t *old = t->entries + nd->link;
        while (first < common && old[first] == tmp[first])
            first++;
        if (n == nd->count)
            while (end > first && old[end - 1] == tmp[end - 1])
                end--;
    }
    bool slot_changed = moved || nd->internal || nd->count != n || leaf_gapped(nd);
    nd->internal = 0;
    nd->count = (uint32_t)n;
    nd->flags &= (uint8_t)~NODE_GAPS;
    nd->span = 0;
    if (end > first) {
        memcpy(t->entries + nd->link + first, tmp + first, (end - first) * sizeof *tmp);
        if (!note_entries(t, nd->link + first, end - first))
            t->dirty_failed = true;
    }
    if (slot_changed)
        note_dirty(t, node);
    return true;
}

typedef struct updater {
    insitu__octree *t;
    const insitu__particle_set *next;
    u32vec tmp, stack, list;
    /* A worker of the threaded dense edits (APPLY THREADS): it edits only lists that stay in
     * their reservation, notes its dirty leaves and entry ranges here, and sets `deferred`
     * (touching nothing) for a leaf the calling thread must edit. */
    bool par, deferred, sink_failed;
    u32vec dirty;
    insitu__word_range *ranges;
    size_t range_n, range_cap;
} updater;

static void u_note_dirty(updater *u, uint32_t node)
{
    insitu__octree *t = u->t;
    if (!u->par) {
        note_dirty(t, node);
        return;
    }
    if (!t->tracking || (t->nodes[node].flags & NODE_DIRTY))
        return;
    if (vec_push(&u->dirty, node))
        t->nodes[node].flags |= NODE_DIRTY;
    else
        u->sink_failed = true;
}

static bool u_note_entries(updater *u, size_t first, size_t count)
{
    if (!u->par)
        return note_entries(u->t, first, count);
    if (u->range_n == u->range_cap &&
        !grow((void **)&u->ranges, &u->range_cap, u->range_n + 1, sizeof *u->ranges))
        return false;
    u->ranges[u->range_n++] = (insitu__word_range){first, count};
    return true;
}

/* What a worker of the threaded edits cannot do (APPLY THREADS) it leaves to the calling
 * thread: the leaf deferred, nothing said; on the calling thread, res. */
static insitu_result u_defer(updater *u, insitu_result res)
{
    if (!u->par)
        return res;
    u->deferred = true;
    return INSITU_OK;
}

/* A note that could not be kept: the delta then covers everything (dirty_failed). */
static void u_notes_failed(updater *u)
{
    if (u->par)
        u->sink_failed = true;
    else
        u->t->dirty_failed = true;
}

/* A rewritten list with holes: a hole after every GAP_EVERY particles, so that an addition
 * finds one within GAP_EVERY / 2 words on average; an addition moves at most SHIFT_MAX words
 * to reach one (else the list is rewritten). A list keeps at most a quarter as many holes as
 * particles (removals make holes): the shader's loops go through them uncounted, and its
 * iteration budget (render_gl.c) leaves that quarter spare. */
#define SHIFT_MAX 64

/* First j in w[0 .. n) whose slot (the flag cleared) is >= v; n if none. Without branches on
 * the data (a mispredicted branch per halving was half the time of the old sorted merge). */
static inline size_t lower_bound_slot(const uint32_t *w, size_t n, uint32_t v)
{
    if (n == 0)
        return 0;
    const uint32_t *b = w;
    while (n > 1) {
        size_t half = n / 2;
        b = (b[half] & ~ENTRY_GAP) < v ? b + half : b;
        n -= half;
    }
    return (size_t)(b - w) + ((*b & ~ENTRY_GAP) < v);
}

/* out = old[0 .. n) (ascending) less rem[0 .. nr), plus add[0 .. na) (both ascending);
 * SIZE_MAX when a removal is not in old or an addition is: *bad gets that slot, *in_it
 * whether it was an addition. */
static size_t merge_edits(const uint32_t *old, size_t n, const uint32_t *rem, size_t nr,
                          const uint32_t *add, size_t na, uint32_t *out, uint32_t *bad,
                          bool *in_it)
{
    *in_it = true;
    size_t i = 0, x = 0, y = 0, o = 0;
    while (i < n || y < na) {
        if (y < na && (i >= n || add[y] < old[i])) {
            out[o++] = add[y++];
            continue;
        }
        if (y < na && add[y] == old[i]) {
            *bad = add[y];
            return SIZE_MAX;
        }
        if (x < nr && rem[x] < old[i]) {
            *bad = rem[x];
            *in_it = false;
            return SIZE_MAX;
        }
        if (x < nr && rem[x] == old[i]) {
            x++;
            i++;
            continue;
        }
        out[o++] = old[i++];
    }
    if (x < nr) {
        *bad = rem[x];
        *in_it = false;
        return SIZE_MAX;
    }
    return o;
}

/* Leaf `node`'s list rewritten with holes (GAP_EVERY) from list[0 .. n), n >= 1: in place
 * when it fits its reservation, else in a new one with room to grow (the old one becomes a
 * hole). A reservation too small for a hole every GAP_EVERY but with room for the list and
 * one hole or more (a fresh build's, LEAF SLACK, after its list grew) takes the list with as
 * many holes as it holds, evenly apart. The whole list is one entry range. */
/* Whether lay_out_gapped keeps n particles in a reservation of cap words (else it moves). */
static bool gapped_fits(size_t cap, size_t n)
{
    return 1 + gapped_span(n) <= cap || (cap > n + 1 && n > 1);
}

static bool lay_out_gapped(updater *u, uint32_t node, const uint32_t *list, size_t n)
{
    insitu__octree *t = u->t;
    onode *nd = &t->nodes[node];
    size_t every = GAP_EVERY, span = gapped_span(n), words = 1 + span;
    if (words > nd->cap) {
        size_t holes = nd->cap > n + 1 ? nd->cap - 1 - n : 0;
        if (holes > 0 && n > 1) {
            every = (n - 1 + holes - 1) / holes;   /* (n - 1) / every <= holes */
            span = n + (n - 1) / every;
            words = 1 + span;
        } else {
            if (!relocate(t, node, words))
                return false;
            nd = &t->nodes[node];
        }
    }
    uint32_t *w = t->entries + nd->link;
    size_t k = 1;
    for (size_t i = 0; i < n; ++i) {
        if (i > 0 && i % every == 0)
            w[k++] = list[i - 1] | ENTRY_GAP;
        w[k++] = list[i];
    }
    w[0] = (uint32_t)span;
    nd->flags |= NODE_GAPS;
    nd->span = (uint32_t)span;
    nd->count = (uint32_t)n;
    u_note_dirty(u, node);
    if (!u_note_entries(u, nd->link, words))
        u_notes_failed(u);
    return true;
}

static insitu_result disagree(uint32_t node, uint32_t slot, bool in_it, insitu__msg *m)
{
    return insitu__fail(m, INSITU_ERR_INTERNAL,
                        "octree update: leaf %lu: the list disagrees with the walks (slot %lu "
                        "is %s)", (unsigned long)node, (unsigned long)slot,
                        in_it ? "already in it" : "not in it");
}

static bool ascending_u32(const uint32_t *a, size_t n)
{
    for (size_t j = 1; j < n; ++j)
        if (a[j] <= a[j - 1])
            return false;
    return true;
}

/* Edits of a dense list above which edit_dense sorts the list rather than compare every word
 * with every edit. */
#define DENSE_SEARCH_MAX 64

/* Word L[q] matched some edit (scan_edits): a removal's place, or a disagreement. */
static inline bool scan_match(const uint32_t *L, size_t q, const uint32_t *E, size_t ne, size_t kr,
                              uint32_t *pos, uint32_t *bad, bool *found)
{
    for (size_t e = 0; e < ne; ++e)
        if (L[q] == E[e]) {
            if (e >= kr || pos[e] != UINT32_MAX) {   /* an addition there, or a slot twice */
                *bad = E[e];
                *found = true;
                return false;
            }
            pos[e] = (uint32_t)q;
        }
    return true;
}

/* The words L[j + b] for the set bits b of hit, each looked at alone (scan_match); false when
 * one disagrees. */
static inline bool scan_hits(uint64_t hit, const uint32_t *L, size_t j, const uint32_t *E,
                             size_t ne, size_t kr, uint32_t *pos, uint32_t *bad, bool *found)
{
    for (; hit; hit &= hit - 1)
        if (!scan_match(L, j + (size_t)__builtin_ctzll(hit), E, ne, kr, pos, bad, found))
            return false;
    return true;
}

#if HAVE_MASK_PASS_AVX512
/* scan_edits' loop, 16 words a step: a compare with every edit, the masks or'd. */
__attribute__((target("avx512f,avx512bw,avx512vl,avx2,popcnt")))
static size_t scan_avx512(const uint32_t *L, size_t cnt, const uint32_t *E, size_t ne, size_t kr,
                          uint32_t *pos, uint32_t *bad, bool *found, bool *ok)
{
    size_t j = 0;
    /* 64 words a step, each edit's key broadcast once for four compares (the compiler had
     * kept the keys in memory, a load and a loop step per compare) */
    for (; j + 64 <= cnt; j += 64) {
        __m512i w0 = _mm512_loadu_si512((const void *)(L + j));
        __m512i w1 = _mm512_loadu_si512((const void *)(L + j + 16));
        __m512i w2 = _mm512_loadu_si512((const void *)(L + j + 32));
        __m512i w3 = _mm512_loadu_si512((const void *)(L + j + 48));
        __mmask16 h0 = 0, h1 = 0, h2 = 0, h3 = 0;
        for (size_t e = 0; e < ne; ++e) {
            __m512i k = _mm512_set1_epi32((int)E[e]);
            h0 |= _mm512_cmpeq_epi32_mask(w0, k);
            h1 |= _mm512_cmpeq_epi32_mask(w1, k);
            h2 |= _mm512_cmpeq_epi32_mask(w2, k);
            h3 |= _mm512_cmpeq_epi32_mask(w3, k);
        }
        uint64_t hit = (uint64_t)h0 | (uint64_t)h1 << 16 | (uint64_t)h2 << 32 | (uint64_t)h3 << 48;
        if (hit && !scan_hits(hit, L, j, E, ne, kr, pos, bad, found)) {
            *ok = false;
            return j;
        }
    }
    for (; j + 16 <= cnt; j += 16) {
        __m512i w = _mm512_loadu_si512((const void *)(L + j));
        __mmask16 hit = 0;
        for (size_t e = 0; e < ne; ++e)
            hit |= _mm512_cmpeq_epi32_mask(w, _mm512_set1_epi32((int)E[e]));
        if (hit && !scan_hits(hit, L, j, E, ne, kr, pos, bad, found)) {
            *ok = false;
            return j;
        }
    }
    return j;
}
#endif

#if HAVE_MASK_PASS_AVX2
/* scan_edits' loop, 8 words a step (AVX2). */
__attribute__((target("avx2,popcnt")))
static size_t scan_avx2(const uint32_t *L, size_t cnt, const uint32_t *E, size_t ne, size_t kr,
                        uint32_t *pos, uint32_t *bad, bool *found, bool *ok)
{
    __m256i key[DENSE_SEARCH_MAX];
    for (size_t e = 0; e < ne; ++e)
        key[e] = _mm256_set1_epi32((int)E[e]);
    size_t j = 0;
    for (; j + 8 <= cnt; j += 8) {
        __m256i w = _mm256_loadu_si256((const __m256i *)(L + j));
        __m256i acc = _mm256_setzero_si256();
        for (size_t e = 0; e < ne; ++e)
            acc = _mm256_or_si256(acc, _mm256_cmpeq_epi32(w, key[e]));
        unsigned hit = (unsigned)_mm256_movemask_ps(_mm256_castsi256_ps(acc));
        if (hit && !scan_hits(hit, L, j, E, ne, kr, pos, bad, found)) {
            *ok = false;
            return j;
        }
    }
    return j;
}
#endif

/* One pass over a dense list L[0 .. cnt) for its edits E[0 .. ne) (ne <= DENSE_SEARCH_MAX):
 * the removals E[0 .. kr) must each be there once (pos[i]: its place), the additions not at
 * all. A step of 64, then 16 words (AVX-512; 8 with AVX2, 4 without) is compared with every
 * edit at once; the few words that match are then looked at alone. False, with *bad and
 * *found (whether it was there), when the list disagrees. */
static bool scan_edits(const uint32_t *L, size_t cnt, const uint32_t *E, size_t ne, size_t kr,
                       uint32_t *pos, uint32_t *bad, bool *found)
{
    for (size_t i = 0; i < kr; ++i)
        pos[i] = UINT32_MAX;
    size_t j = 0;
    bool ok = true;
#if HAVE_MASK_PASS_AVX512
    if (use_simd >= 2 && have_avx512())
        j = scan_avx512(L, cnt, E, ne, kr, pos, bad, found, &ok);
    else
#endif
#if HAVE_MASK_PASS_AVX2
    if (use_simd && __builtin_cpu_supports("avx2"))
        j = scan_avx2(L, cnt, E, ne, kr, pos, bad, found, &ok);
    else
#endif
    {
#ifdef __SSE2__
        __m128i key[DENSE_SEARCH_MAX];
        for (size_t e = 0; e < ne; ++e)
            key[e] = _mm_set1_epi32((int)E[e]);
        for (; j + 4 <= cnt && ok; j += 4) {
            __m128i w = _mm_loadu_si128((const __m128i *)(L + j));
            __m128i acc = _mm_setzero_si128();
            for (size_t e = 0; e < ne; ++e)
                acc = _mm_or_si128(acc, _mm_cmpeq_epi32(w, key[e]));
            if (_mm_movemask_epi8(acc) == 0)
                continue;
            for (size_t q = j; q < j + 4 && ok; ++q)
                ok = scan_match(L, q, E, ne, kr, pos, bad, found);
        }
#endif
    }
    for (; j < cnt && ok; ++j)
        ok = scan_match(L, j, E, ne, kr, pos, bad, found);
    if (!ok)
        return false;
    for (size_t i = 0; i < kr; ++i)
        if (pos[i] == UINT32_MAX) {
            *bad = E[i];
            *found = false;
            return false;
        }
    return true;
}

/* A dense list's edits (lists without holes: DENSE LISTS at the top): the removals R and
 * additions A (ascending, none in both). The list is a set (the shader's ORDER-FREE LISTS):
 * an addition takes a removed particle's word, a removal left over takes the list's last word
 * (one not removed), the additions left over go after the list. So each edit writes one word
 * (an entry range), in place while the list fits its reservation; else the list moves to a new
 * one with room to grow (relocate), written whole. A list with holes (made while holes were
 * on) is rewritten dense. */
static insitu_result edit_dense(updater *u, uint32_t node, const uint32_t *R, size_t kr,
                                const uint32_t *A, size_t ka, insitu__msg *m)
{
    insitu__octree *t = u->t;
    onode *nd = &t->nodes[node];
    size_t cnt = nd->count, newn = cnt - kr + ka, ne = kr + ka;
    /* a worker leaves what is not an edit in place to the calling thread (APPLY THREADS) */
    if (u->par && (leaf_gapped(nd) || newn > nd->cap)) {
        u->deferred = true;
        return INSITU_OK;
    }
    if (!grow((void **)&u->list.v, &u->list.cap, 2 * (cnt + ne) + 1, sizeof *u->list.v)) {
        return u_defer(u, insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                                       "octree update: out of memory"));
    }
    if (leaf_gapped(nd)) {
        uint32_t *now = u->list.v, *out = u->list.v + cnt + ne, bad = 0;
        bool in_it = false;
        size_t have = leaf_live(t, nd, now);
        size_t n = merge_edits(now, have, R, kr, A, ka, out, &bad, &in_it);
        if (n == SIZE_MAX)
            return disagree(node, bad, in_it, m);
        if (!set_leaf_list(t, node, out, n))
            return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "octree update: out of memory");
        return INSITU_OK;
    }
    /* Each removal's place in the list (it must be there); an addition must not be. Up to
     * DENSE_SEARCH_MAX edits: one pass comparing each word with them all (scan_edits); more,
     * through a sorted copy of the list; for an eighth of the list or more it is rewritten. */
    uint32_t *pos = u->list.v;
    const uint32_t *L = t->entries + nd->link;
    uint32_t bad = 0;
    bool found = false, wrong = false;
    if (ne <= DENSE_SEARCH_MAX) {
        uint32_t *E = u->list.v + kr;   /* room: 2 (cnt + ne) + 1 words */
        for (size_t i = 0; i < kr; ++i)   /* (a few words: no memcpy calls) */
            E[i] = R[i];
        for (size_t i = 0; i < ka; ++i)
            E[kr + i] = A[i];
        wrong = !scan_edits(L, cnt, E, ne, kr, pos, &bad, &found);
        if (!wrong && kr > 1)
            insertion_sort_u32(pos, kr);
    } else if (8 * ne < cnt) {
        /* Many edits, few for the list: its places by a sorted copy (slot << 32 | place),
         * merged with the edits, then the edits in place as below (a word each). */
        uint64_t *pr = malloc(2 * cnt * sizeof *pr);
        if (!pr) {
            return u_defer(u, insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                                           "octree update: out of memory"));
        }
        for (size_t j = 0; j < cnt; ++j)
            pr[j] = (uint64_t)L[j] << 32 | j;
        sort_pairs(pr, pr + cnt, cnt);
        for (size_t i = 0, j = 0; i < kr && !wrong; ++i) {   /* R ascending */
            while (j < cnt && (uint32_t)(pr[j] >> 32) < R[i])
                j++;
            if (j == cnt || (uint32_t)(pr[j] >> 32) != R[i]) {
                wrong = true;
                bad = R[i];
                found = false;
            } else {
                pos[i] = (uint32_t)pr[j];
            }
        }
        for (size_t i = 0, j = 0; i < ka && !wrong; ++i) {   /* A ascending */
            while (j < cnt && (uint32_t)(pr[j] >> 32) < A[i])
                j++;
            if (j < cnt && (uint32_t)(pr[j] >> 32) == A[i]) {
                wrong = true;
                bad = A[i];
                found = true;
            }
        }
        free(pr);
        if (!wrong && kr > 1)
            sort_u32(pos, u->list.v + kr, kr);   /* room: 2 (cnt + ne) + 1 words */
    } else {
        /* Edits for an eighth of the list or more (every leaf at 100% moved): the list sorted
         * and merged with them (merge_edits checks them), then written whole, in place (a
         * worker's lists fit, else they were deferred above): fewer steps than the places
         * found and filled one by one, for words that would mostly be written anyway. */
        if (!grow((void **)&u->list.v, &u->list.cap, 3 * cnt + ka + 1, sizeof *u->list.v)) {
            return u_defer(u, insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                                           "octree update: out of memory"));
        }
        uint32_t *now = u->list.v, *tmp = now + cnt, *out = tmp + cnt;
        memcpy(now, L, cnt * sizeof *now);
        if (!ascending_u32(now, cnt))
            sort_u32(now, tmp, cnt);
        size_t n = merge_edits(now, cnt, R, kr, A, ka, out, &bad, &found);
        if (n == SIZE_MAX) {
            return u_defer(u, disagree(node, bad, found, m));
        }
        bool moved = n > nd->cap;
        if (moved) {
            if (!relocate(t, node, n))
                return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "octree update: out of memory");
            nd = &t->nodes[node];
        }
        memcpy(t->entries + nd->link, out, n * sizeof *out);
        nd->count = (uint32_t)n;
        if (moved || cnt != n)
            u_note_dirty(u, node);
        if (n > 0 && !u_note_entries(u, nd->link, n))
            u_notes_failed(u);
        return INSITU_OK;
    }
    if (wrong)   /* (a worker's: the calling thread finds it again and says so) */
        return u_defer(u, disagree(node, bad, found, m));
    if (newn > nd->cap) {   /* moved: the list less its removals, then the additions */
        uint32_t old_off = nd->link;
        if (!relocate(t, node, newn))
            return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "octree update: out of memory");
        nd = &t->nodes[node];
        const uint32_t *old = t->entries + old_off;
        uint32_t *dst = t->entries + nd->link;
        size_t o = 0;
        for (size_t j = 0, x = 0; j < cnt; ++j) {   /* pos ascending */
            if (x < kr && pos[x] == j)
                x++;
            else
                dst[o++] = old[j];
        }
        memcpy(dst + o, A, ka * sizeof *A);
        nd->count = (uint32_t)newn;
        u_note_dirty(u, node);
        if (!u_note_entries(u, nd->link, newn))
            u_notes_failed(u);
        return INSITU_OK;
    }
    uint32_t *W = t->entries + nd->link;
    size_t both = kr < ka ? kr : ka;
    for (size_t i = 0; i < both; ++i) {   /* an addition into a removal's word */
        W[pos[i]] = A[i];
        if (!u_note_entries(u, nd->link + pos[i], 1))
            u_notes_failed(u);
    }
    if (kr > ka) {
        /* The removals' words below newn take the last words not removed, from the end (the
         * words from newn on are then unused); `top` walks down the removals at the end. */
        size_t a = ka, top = kr, b = cnt;
        while (a < kr && pos[a] < newn) {
            b--;
            while (top > a && pos[top - 1] == b) {
                top--;
                b--;
            }
            W[pos[a]] = W[b];
            if (!u_note_entries(u, nd->link + pos[a], 1))
                u_notes_failed(u);
            a++;
        }
    } else if (ka > kr) {
        memcpy(W + cnt, A + kr, (ka - kr) * sizeof *A);
        if (!u_note_entries(u, nd->link + cnt, ka - kr))
            u_notes_failed(u);
    }
    nd->count = (uint32_t)newn;
    if (cnt != newn)
        u_note_dirty(u, node);
    return INSITU_OK;
}

/* Leaf `node` loses the slots rem[] and gains add[] (both ascending, leaf in the high 32 bits;
 * a slot in both stays). With holes off, edit_dense. A list with holes is edited in place: a removal becomes a hole, an
 * addition goes into the hole next to its place or moves the few words up to the nearest one
 * (HOLES at the top); each changed word is an entry range. A list without holes (from a build),
 * one with no hole near enough, or one left with too many is rewritten with holes. */
static insitu_result apply_leaf(updater *u, uint32_t node, const uint64_t *rem, size_t nr,
                                const uint64_t *add, size_t na, insitu__msg *m)
{
    insitu__octree *t = u->t;
    onode *nd = &t->nodes[node];
    size_t cnt = nd->count;
    bool wrong = nd->internal || nr > cnt,
         room = grow((void **)&u->tmp.v, &u->tmp.cap, nr + na + 1, sizeof *u->tmp.v);
    if (u->par && (wrong || !room)) {
        u->deferred = true;   /* (APPLY THREADS) */
        return INSITU_OK;
    }
    if (wrong)
        return insitu__fail(m, INSITU_ERR_INTERNAL, "octree update: leaf %lu inconsistent",
                            (unsigned long)node);
    if (!room)
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "octree update: out of memory");
    /* The slots in both lists stay: R and A are the real edits. */
    uint32_t *R = u->tmp.v, *A;
    size_t kr = 0, ka = 0;
    {
        size_t x = 0, y = 0;
        uint32_t *a_tmp = u->tmp.v + nr;
        while (x < nr || y < na) {
            uint32_t vr = x < nr ? (uint32_t)rem[x] : UINT32_MAX;
            uint32_t va = y < na ? (uint32_t)add[y] : UINT32_MAX;
            if (x < nr && y < na && vr == va) {
                x++;
                y++;
            } else if (x < nr && vr < va) {
                R[kr++] = vr;
                x++;
            } else {
                a_tmp[ka++] = va;
                y++;
            }
        }
        A = a_tmp;
    }
    if (kr == 0 && ka == 0)
        return INSITU_OK;
    if (!t->holes)
        return edit_dense(u, node, R, kr, A, ka, m);
    size_t newn = cnt - kr + ka;
    if (u->par && newn > 0 && !gapped_fits(nd->cap, newn)) {
        u->deferred = true;   /* a rewrite would move it (APPLY THREADS) */
        return INSITU_OK;
    }
    size_t from = 0;           /* additions placed in place */
    bool removed = false;      /* the removals made holes in place */
    /* Edits of more than an eighth of the list: one rewrite (linear in the list) costs less
     * than the searches and shifts (and at 100% moved every leaf would end rewritten anyway). */
    if (leaf_gapped(nd) && 8 * (kr + ka) <= cnt + 8) {
        uint32_t *W = leaf_words(t, nd);
        size_t S = nd->span, room = nd->cap - 1, base = nd->link + 1;
        for (size_t i = 0; i < kr; ++i) {
            size_t p = lower_bound_slot(W, S, R[i]);
            while (p < S && (W[p] & ~ENTRY_GAP) == R[i] && (W[p] & ENTRY_GAP))
                p++;
            if (p >= S || W[p] != R[i])
                return disagree(node, R[i], false, m);
            W[p] |= ENTRY_GAP;
            if (!u_note_entries(u, base + p, 1))
                u_notes_failed(u);
        }
        removed = true;
        for (; from < ka; ++from) {
            uint32_t a = A[from];
            size_t p = lower_bound_slot(W, S, a), hole = SIZE_MAX;
            for (size_t q = p; q < S && (W[q] & ~ENTRY_GAP) == a; ++q) {
                if (W[q] == a)
                    return disagree(node, a, true, m);
                hole = q;   /* a hole keeping this very slot: between smaller and larger */
            }
            if (hole == SIZE_MAX && p > 0 && (W[p - 1] & ENTRY_GAP))
                hole = p - 1;
            if (hole == SIZE_MAX && p < S && (W[p] & ENTRY_GAP))
                hole = p;
            if (hole != SIZE_MAX) {
                W[hole] = a;
                if (!u_note_entries(u, base + hole, 1))
                    u_notes_failed(u);
                continue;
            }
            /* the nearest hole on either side, the room after the list counting as one */
            size_t left = SIZE_MAX, right = SIZE_MAX;
            for (size_t d = 1; d <= SHIFT_MAX && d <= p; ++d)
                if (W[p - d] & ENTRY_GAP) {
                    left = p - d;
                    break;
                }
            for (size_t q = p; q < S + 1 && q <= p + SHIFT_MAX; ++q)
                if (q == S ? S < room : (W[q] & ENTRY_GAP) != 0) {
                    right = q;
                    break;
                }
            if (left == SIZE_MAX && right == SIZE_MAX)
                break;   /* rewritten below */
            if (right == SIZE_MAX || (left != SIZE_MAX && p - left <= right - p)) {
                memmove(W + left, W + left + 1, (p - 1 - left) * sizeof *W);
                W[p - 1] = a;
                if (!u_note_entries(u, base + left, p - left))
                    u_notes_failed(u);
            } else {
                memmove(W + p + 1, W + p, (right - p) * sizeof *W);
                W[p] = a;
                if (right == S)
                    S++;
                if (!u_note_entries(u, base + p, right - p + 1))
                    u_notes_failed(u);
            }
        }
        while (S > 0 && (W[S - 1] & ENTRY_GAP))
            S--;   /* the last word is a particle's */
        if (from == ka && newn > 0 && 4 * (S - newn) <= newn) {
            if (S != nd->span) {
                nd->span = (uint32_t)S;
                W[-1] = (uint32_t)S;
                if (!u_note_entries(u, base - 1, 1))
                    u_notes_failed(u);
            }
            nd->count = (uint32_t)newn;
            if (cnt != newn)
                u_note_dirty(u, node);
            return INSITU_OK;
        }
        nd->span = (uint32_t)S;
    }
    /* Rewritten: the particles it holds now with the additions not yet placed. */
    if (!grow((void **)&u->list.v, &u->list.cap, 2 * (cnt + ka) + 1, sizeof *u->list.v))
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "octree update: out of memory");
    uint32_t *now = u->list.v, *out = u->list.v + cnt + ka;
    size_t have = leaf_live(t, nd, now), n;
    if (!leaf_gapped(nd) && !ascending_u32(now, have))   /* a set in any order (DENSE LISTS) */
        sort_u32(now, out, have);
    uint32_t bad = 0;
    bool in_it = false;
    if (removed)
        n = merge_edits(now, have, NULL, 0, A + from, ka - from, out, &bad, &in_it);
    else
        n = merge_edits(now, have, R, kr, A, ka, out, &bad, &in_it);
    if (n == SIZE_MAX)
        return disagree(node, bad, in_it, m);
    if (n != newn)
        return insitu__fail(m, INSITU_ERR_INTERNAL, "octree update: leaf %lu inconsistent",
                            (unsigned long)node);
    if (n == 0) {   /* emptied: an empty leaf that keeps its reservation */
        nd->count = 0;
        nd->span = 0;
        nd->flags &= (uint8_t)~NODE_GAPS;
        u_note_dirty(u, node);
        return INSITU_OK;
    }
    if (!lay_out_gapped(u, node, out, n))
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "octree update: out of memory");
    return INSITU_OK;
}

/* Internal `node` becomes a leaf holding the union of its subtree's leaves (exactly the
 * particles overlapping its cell: a sphere overlaps a cell iff it overlaps one of its
 * children, by the canonical test, exactly); the subtree's blocks are freed. */
static insitu_result collapse(updater *u, uint32_t node, insitu__msg *m)
{
    insitu__octree *t = u->t;
    u->tmp.n = 0;
    u->stack.n = 0;
    if (!vec_push(&u->stack, node))
        goto oom;
    while (u->stack.n > 0) {
        uint32_t x = u->stack.v[--u->stack.n];
        onode *nd = &t->nodes[x];
        if (nd->internal) {
            uint32_t first = nd->link;
            for (unsigned ch = 0; ch < 8; ++ch)
                if (!vec_push(&u->stack, first + ch))
                    goto oom;
            if (!vec_push(&t->free_blocks, first))
                goto oom;
        } else {
            if (!grow((void **)&u->tmp.v, &u->tmp.cap, u->tmp.n + nd->count + 1, sizeof *u->tmp.v))
                goto oom;
            u->tmp.n += leaf_live(t, nd, u->tmp.v + u->tmp.n);
            t->entry_live -= nd->cap;
            release_entries(t, nd->link, nd->cap);   /* its list copied to tmp */
        }
        if (x != node) {
            uint8_t dirty = nd->flags & NODE_DIRTY;
            *nd = (onode){NONE, 0, 0, 0, 0, 0, 0, 0, (uint8_t)(NODE_FREE | dirty), 0};
        }
    }
    if (u->tmp.n > 1) {   /* (a qsort here was a twentieth of an update at 1% moved) */
        if (!grow((void **)&u->tmp.v, &u->tmp.cap, 2 * u->tmp.n, sizeof *u->tmp.v))
            goto oom;
        sort_u32(u->tmp.v, u->tmp.v + u->tmp.n, u->tmp.n);
    }
    size_t n = 0;
    for (size_t i = 0; i < u->tmp.n; ++i)
        if (n == 0 || u->tmp.v[i] != u->tmp.v[n - 1])
            u->tmp.v[n++] = u->tmp.v[i];
    if (n != t->nodes[node].count)
        return insitu__fail(m, INSITU_ERR_INTERNAL,
                            "octree update: node %lu: its leaves hold %zu particles, its count "
                            "says %lu", (unsigned long)node, n,
                            (unsigned long)t->nodes[node].count);
    t->nodes[node].cap = 0;
    if (!set_leaf_list(t, node, u->tmp.v, n))
        goto oom;
    return INSITU_OK;
oom:
    return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "octree update: out of memory");
}

/* Leaf `node` (cell q) is split as the build would split it, from its own list. */
static insitu_result split_leaf(updater *u, uint32_t node, const uint32_t q[3], insitu__msg *m)
{
    insitu__octree *t = u->t;
    onode *nd = &t->nodes[node];
    size_t n = nd->count;
    prel *P = malloc(n * sizeof *P);
    uint32_t *orig = malloc(n * sizeof *orig);
    if (!P || !orig) {
        free(P);
        free(orig);
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "octree update: out of memory");
    }
    leaf_live(t, nd, orig);
    for (size_t j = 0; j < n; ++j) {
        uint32_t s = orig[j];
        for (int k = 0; k < 3; ++k)
            P[j].p[k] = u->next->pos[3 * (size_t)s + k] - t->root_min[k];
        P[j].r = u->next->radius[s];
    }
    t->entry_live -= nd->cap;
    release_entries(t, nd->link, nd->cap);   /* its list copied to orig */
    nd->cap = 0;
    nd->flags &= (uint8_t)~NODE_GAPS;
    builder b = {0};
    b.t = t;
    b.P = P;
    b.orig = orig;
    b.ascending = true;        /* the children's lists in orig's order (a set: DENSE LISTS) */
    insitu_result res = build_tree(&b, (task){node, {q[0], q[1], q[2]}, 0, n}, n, m);
    free(P);
    free(orig);
    builder_free(&b);
    return res;
}

/* The split rule evaluated on a leaf's own list: its would-be children's counts. */
static size_t leaf_children_sum(const updater *u, uint32_t node, const uint32_t q[3])
{
    const insitu__octree *t = u->t;
    const onode *nd = &t->nodes[node];
    double h = ldexp(t->root_size, -(nd->depth + 1));
    double lo[3], mid[3], hi[3];
    for (int k = 0; k < 3; ++k) {
        lo[k] = (double)(2u * q[k]) * h;
        mid[k] = (double)(2u * q[k] + 1u) * h;
        hi[k] = (double)(2u * q[k] + 2u) * h;
    }
    size_t sum = 0;
    const uint32_t *w = leaf_words(t, nd);
    for (size_t j = 0, span = leaf_span(nd); j < span; ++j) {
        uint32_t s = w[j];
        if (s & ENTRY_GAP)
            continue;
        double p[3];
        for (int k = 0; k < 3; ++k)
            p[k] = u->next->pos[3 * (size_t)s + k] - t->root_min[k];
        unsigned mk = child_mask(p, u->next->radius[s], lo, mid, hi);
        sum += popcount8(mk);
    }
    return sum;
}

/* Top down through the touched nodes: each gets the decision a fresh build would make from
 * its cell's count and its children's counts (both final after the list edits). */
static insitu_result restructure(updater *u, insitu__msg *m)
{
    insitu__octree *t = u->t;
    const size_t T = (size_t)t->leaf_threshold;
    const int D = t->max_depth;
    struct { uint32_t node, coord[3]; } stack[8 * (MAX_DEPTH_LIMIT + 2)];
    int sp = 0;
    stack[sp].node = 0;
    stack[sp].coord[0] = stack[sp].coord[1] = stack[sp].coord[2] = 0;
    sp++;
    while (sp > 0) {
        --sp;
        uint32_t node = stack[sp].node, q[3] = {stack[sp].coord[0], stack[sp].coord[1],
                                                 stack[sp].coord[2]};
        onode *nd = &t->nodes[node];
        nd->flags &= (uint8_t)~NODE_TOUCHED;
        size_t n = nd->count;
        int d = nd->depth;
        insitu_result res;
        if (nd->internal) {
            bool keep = d == 0;
            if (!keep && n > T && d < D) {
                size_t sum = 0;
                for (unsigned ch = 0; ch < 8; ++ch)
                    sum += t->nodes[nd->link + ch].count;
                keep = worth_splitting(n, sum, T);
            }
            if (!keep) {
                size_t sum = 0;
                for (unsigned ch = 0; ch < 8; ++ch)
                    sum += t->nodes[nd->link + ch].count;
                if ((res = collapse(u, node, m)) != INSITU_OK)
                    return res;
                if (d < D) {   /* its children's counts are its would-be children's */
                    t->nodes[node].csum = (uint32_t)sum;
                    t->nodes[node].flags |= NODE_CSUM;
                }
                continue;
            }
            for (unsigned ch = 0; ch < 8; ++ch) {
                uint32_t c = nd->link + ch;
                if (!(t->nodes[c].flags & NODE_TOUCHED))
                    continue;
                stack[sp].node = c;
                stack[sp].coord[0] = 2u * q[0] + (ch & 1u);
                stack[sp].coord[1] = 2u * q[1] + ((ch >> 1) & 1u);
                stack[sp].coord[2] = 2u * q[2] + (ch >> 2);
                sp++;
            }
        } else if (n > T && d < D) {
            if (!(nd->flags & NODE_CSUM)) {
                nd->csum = (uint32_t)leaf_children_sum(u, node, q);
                nd->flags |= NODE_CSUM;
            }
            if (worth_splitting(n, nd->csum, T) && (res = split_leaf(u, node, q, m)) != INSITU_OK)
                return res;
        }
    }
    return INSITU_OK;
}

/* Sorts and merges ranges that touch or lie within `gap` words of each other. */
/* Sorts ranges by first word with radix_sort_u64 on (first << 32 | index) (qsort's calls
 * were most of finish_delta: thousands of ranges a step); false when the keys do not fit or
 * out of memory (then the caller uses qsort). */
static bool radix_sort_ranges(insitu__word_range *r, size_t n, u64vec *keys)
{
    if (n >= ((size_t)1 << 32))
        return false;
    /* keys: 2n keys (and the sort's other half), then a copy of the n ranges */
    size_t words = 2 * n + (n * sizeof *r + sizeof(uint64_t) - 1) / sizeof(uint64_t);
    if (!grow((void **)&keys->v, &keys->cap, words, sizeof *keys->v))
        return false;
    uint64_t *k = keys->v;
    insitu__word_range *c = (insitu__word_range *)(void *)(keys->v + 2 * n);
    bool ok = true;
    for (size_t i = 0; ok && i < n; ++i) {
        if (r[i].first >= ((size_t)1 << 32))
            ok = false;
        else
            k[i] = (uint64_t)r[i].first << 32 | i;
    }
    if (ok) {
        /* by the first word only: the sort is stable, and the index (low half) rides along */
        radix_sort_u64_from(k, k + n, n, 32);
        memcpy(c, r, n * sizeof *c);
        for (size_t i = 0; i < n; ++i)
            r[i] = c[k[i] & 0xffffffffu];
    }
    return ok;
}

/* RANGE RUNS. The threaded list edits note their ranges in runs already in order: each worker
 * takes its leaves in the order of their lists, in pieces taken in order, and a leaf's edits
 * go up its list (edit_dense). So an update's entry ranges are a few long ascending runs (one
 * a worker) and a few hundred short ones (lists split or merged after), which merge in fewer
 * steps than a radix sort of them all takes (at 1M particles, 1% moved: 220,000 ranges, 2 long
 * runs and ~400 short). sort_runs sorts the short runs' ranges (qsort), then merges them with
 * the long ones, pairs at a time, by their first word (the order of ranges with the same first
 * word is of no matter to coalesce). False, for the radix sort, when there are more than
 * RUNS_MERGE long runs, the short ones hold more than an eighth of the ranges, or no memory. */
#define RUNS_MERGE 16
#define RUN_LONG 256

/* The end of the ascending run of r[0 .. n) that starts at i. */
static size_t run_end(const insitu__word_range *r, size_t i, size_t n)
{
    for (++i; i < n && r[i].first >= r[i - 1].first; ++i) {
    }
    return i;
}

static bool sort_runs(insitu__word_range *r, size_t n, u64vec *keys)
{
    size_t start[RUNS_MERGE + 2], runs = 0, shorts = 0;
    for (size_t b = 0, i; b < n; b = i) {   /* the runs: long ones counted, short summed */
        i = run_end(r, b, n);
        if (i - b >= RUN_LONG) {
            if (runs == RUNS_MERGE)
                return false;
            runs++;
        } else {
            shorts += i - b;
        }
    }
    if (runs == 1 && shorts == 0)
        return true;
    if (shorts > n / 8)
        return false;
    size_t words = (2 * n * sizeof *r + sizeof(uint64_t) - 1) / sizeof(uint64_t);
    if (!grow((void **)&keys->v, &keys->cap, words, sizeof *keys->v))
        return false;
    /* the long runs to the front of buf, in order, the short ones' ranges after them */
    insitu__word_range *buf = (insitu__word_range *)(void *)keys->v, *other = buf + n;
    size_t at = 0, sh = n - shorts, k = 0;
    for (size_t b = 0, i; b < n; b = i) {
        i = run_end(r, b, n);
        if (i - b >= RUN_LONG) {
            start[k++] = at;
            memcpy(buf + at, r + b, (i - b) * sizeof *r);
            at += i - b;
        } else {
            memcpy(buf + sh, r + b, (i - b) * sizeof *r);
            sh += i - b;
        }
    }
    if (shorts) {
        qsort(buf + at, shorts, sizeof *buf, cmp_range);
        start[k++] = at;
    }
    start[k] = n;
    runs = k;
    insitu__word_range *src = buf, *dst = other;
    while (runs > 1) {   /* pairs of runs merged, src to dst, until one is left */
        size_t out = 0;
        for (size_t q = 0; q < runs; q += 2) {
            size_t a = start[q], ae = start[q + 1], b = ae, be = q + 1 < runs ? start[q + 2] : ae;
            size_t o = a;
            while (a < ae && b < be)
                dst[o++] = src[b].first < src[a].first ? src[b++] : src[a++];
            while (a < ae)
                dst[o++] = src[a++];
            while (b < be)
                dst[o++] = src[b++];
            start[out++] = start[q];
        }
        start[out] = n;
        runs = out;
        insitu__word_range *x = src;
        src = dst;
        dst = x;
    }
    memcpy(r, src, n * sizeof *r);
    return true;
}

static size_t coalesce(insitu__word_range *r, size_t n, size_t gap, u64vec *keys)
{
    if (n == 0)
        return 0;
    if (n > 64 && (sort_runs(r, n, keys) || radix_sort_ranges(r, n, keys))) {
        /* sorted */
    } else if (n > 1) {
        qsort(r, n, sizeof *r, cmp_range);
    }
    size_t o = 0;
    for (size_t i = 1; i < n; ++i) {
        size_t end = r[o].first + r[o].count;
        if (r[i].first <= end + gap) {
            size_t e2 = r[i].first + r[i].count;
            if (e2 > end)
                r[o].count = e2 - r[o].first;
        } else {
            r[++o] = r[i];
        }
    }
    return o + 1;
}

/* Words: a gap this small between two changed ranges is uploaded rather than split in two
 * (each range is a flush of a mapped span, render_gl.c's upload_ranges). */
#define NODE_RANGE_GAP 4
#define ENTRY_RANGE_GAP 4

static insitu_result finish_delta(insitu__octree *t, insitu__octree_delta *delta, insitu__msg *m)
{
    size_t node_words = 2 * (t->node_count - 1);
    size_t nn = t->dirty_nodes.n, ne = t->erange_count;
    if (!grow((void **)&t->ranges, &t->range_cap, nn + ne + 2, sizeof *t->ranges))
        t->dirty_failed = true;
    for (size_t i = 0; i < nn; ++i)
        t->nodes[t->dirty_nodes.v[i]].flags &= (uint8_t)~NODE_DIRTY;
    size_t rn = 0, re = 0;
    if (t->dirty_failed) {
        if (!t->ranges && !grow((void **)&t->ranges, &t->range_cap, 2, sizeof *t->ranges))
            return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "octree update: out of memory");
        t->ranges[0] = (insitu__word_range){0, node_words};
        t->ranges[1] = (insitu__word_range){0, t->entry_count};
        rn = re = 1;
    } else {
        for (size_t i = 0; i < nn; ++i) {
            uint32_t node = t->dirty_nodes.v[i];
            if (node == 0)
                continue;   /* the root has no slot */
            t->ranges[rn++] = (insitu__word_range){2 * ((size_t)node - 1), 2};
        }
        rn = coalesce(t->ranges, rn, NODE_RANGE_GAP, &t->sc.keys);
        if (ne > 0)   /* eranges may be NULL when empty */
            memcpy(t->ranges + rn, t->eranges, ne * sizeof *t->eranges);
        re = coalesce(t->ranges + rn, ne, ENTRY_RANGE_GAP, &t->sc.keys);
    }
    t->dirty_nodes.n = 0;
    t->erange_count = 0;
    delta->node_words = node_words;
    delta->entry_words = t->entry_count;
    delta->node_ranges = t->ranges;
    delta->node_range_count = rn;
    delta->entry_ranges = t->ranges + rn;
    delta->entry_range_count = re;
    return INSITU_OK;
}

static bool same_particle(const insitu__particle_set *a, const insitu__particle_set *b, size_t i)
{
    const double *p = a->pos + 3 * i, *q = b->pos + 3 * i;
    return p[0] == q[0] && p[1] == q[1] && p[2] == q[2] && a->radius[i] == b->radius[i];
}

static bool same_leaves(const u64vec *a, const u64vec *b)
{
    if (a->n != b->n)
        return false;
    for (size_t i = 0; i < a->n; ++i)
        if ((a->v[i] >> 4) != (b->v[i] >> 4))
            return false;
    return true;
}

/* WALKS. An update walks each changed particle's old and new sphere down the tree (the
 * leaves it overlapped and overlaps, and the inner nodes on the way): most of its time at 1%
 * moved. The walks only read the tree, so the changed slots go in chunks of WALK_CHUNK, each
 * shared out between the build's threads (insitu__octree_build_threads; at least
 * WALK_PER_THREAD slots a thread) in pieces taken from a shared counter (a thread that could
 * not be started leaves its pieces to the others), every thread writing a record of each
 * particle it walked; the records are then applied on the calling thread (the nodes' counts
 * and marks, the leaves' edits). Each record applies the same whatever thread made it and in whatever order
 * (counts and sums add; the edits are sorted after), so the tree is the same for any count.
 * A record: slot | same leaves << 32 | has old << 33 | has new << 34, then the counts of old
 * inner nodes and old leaves, then of new ones (32 bits each, one word per pair), then those
 * nodes and leaves (an old walk's, then a new one's; no inner nodes when the leaves are the
 * same). On the 2-core CI machine (its two CPUs share a core's caches, and starting a thread
 * costs ~0.3 ms there) this took 1M particles at 1% moved from ~136 to ~125 ms an update and
 * did nothing at 150,000 (1,500 walks: 2.1 ms on one thread, 1.8-2.0 on two). */
#define WALK_CHUNK 16384
#define WALK_PER_THREAD 512
#define WALK_PIECE 128         /* slots a thread takes at a time (run_parallel may start fewer) */

typedef struct walk_pass {
    const insitu__octree *t;
    const insitu__particle_set *prev, *next;
    const uint32_t *list;
    const uint32_t *view;      /* WALK VIEW; NULL: walk_particle */
    size_t nold, nnew;
    size_t k0, k1;             /* this chunk of the changed slots */
    _Atomic size_t piece;      /* its next piece of WALK_PIECE slots */
    walker *w;
} walk_pass;

static bool walk_record(walker *w, uint64_t head, bool same)
{
    size_t nio = same ? 0 : w->inner[0].n, nin = same ? 0 : w->inner[1].n;
    size_t need = w->rec.n + 3 + nio + nin + w->leaves[0].n + w->leaves[1].n;
    if (!grow((void **)&w->rec.v, &w->rec.cap, need, sizeof *w->rec.v))
        return false;
    uint64_t *r = w->rec.v + w->rec.n;
    *r++ = head;
    *r++ = (uint64_t)nio | (uint64_t)w->leaves[0].n << 32;
    *r++ = (uint64_t)nin | (uint64_t)w->leaves[1].n << 32;
    for (size_t j = 0; j < nio; ++j)
        *r++ = w->inner[0].v[j];
    for (size_t j = 0; j < w->leaves[0].n; ++j)   /* (v is NULL before a first walk) */
        *r++ = w->leaves[0].v[j];
    for (size_t j = 0; j < nin; ++j)
        *r++ = w->inner[1].v[j];
    for (size_t j = 0; j < w->leaves[1].n; ++j)
        *r++ = w->leaves[1].v[j];
    w->rec.n = need;
    return true;
}

/* Slot s's sphere in ps walked through the view, or the plain way without one. */
static bool walk_one(const walk_pass *wp, const insitu__particle_set *ps, size_t s, u32vec *inner,
                     u64vec *leaves)
{
#if WALK_VIEW
    if (wp->view)
        return walk_view(wp->t, wp->view, ps->pos + 3 * s, ps->radius[s], inner, leaves);
#endif
    return walk_particle(wp->t, ps->pos + 3 * s, ps->radius[s], inner, leaves);
}

/* Walks slots k0 .. k1 of the changed ones into w's records; false when out of memory. */
static bool walk_piece(const walk_pass *wp, walker *w, size_t k0, size_t k1)
{
    size_t nmax = wp->nold > wp->nnew ? wp->nold : wp->nnew;
    for (size_t k = k0; k < k1; ++k) {
        size_t s = wp->list ? wp->list[k] : k;
        if (s >= nmax)
            continue;
        bool has_old = s < wp->nold, has_new = s < wp->nnew;
        if (has_old && has_new && same_particle(wp->prev, wp->next, s))
            continue;
        w->inner[0].n = w->leaves[0].n = w->inner[1].n = w->leaves[1].n = 0;
        if (k + 4 < k1) {   /* a later slot's particle, old and new (scattered: misses) */
            size_t s4 = wp->list ? wp->list[k + 4] : k + 4;
            prefetch_particle(wp->prev, s4);
            prefetch_particle(wp->next, s4);
        }
        if ((has_old && !walk_one(wp, wp->prev, s, &w->inner[0], &w->leaves[0])) ||
            (has_new && !walk_one(wp, wp->next, s, &w->inner[1], &w->leaves[1])))
            return false;
        /* Two walks reach the same leaves in the same order when they reach the same set (the
         * inner nodes they pass are those leaves' ancestors, taken in the tree's order), so
         * the lists compare as they are. */
        bool same = has_old && has_new && same_leaves(&w->leaves[0], &w->leaves[1]);
        uint64_t head = (uint64_t)s | (uint64_t)same << 32 | (uint64_t)has_old << 33 |
                        (uint64_t)has_new << 34;
        if (!walk_record(w, head, same))
            return false;
    }
    return true;
}

/* A thread of run_parallel: pieces of WALK_PIECE slots, taken from a shared counter (so the
 * threads that did start walk them all), into its own walker. */
static void walk_slice(void *ctx, int id)
{
    walk_pass *wp = ctx;
    walker *w = &wp->w[id];
    size_t pieces = (wp->k1 - wp->k0 + WALK_PIECE - 1) / WALK_PIECE;
    for (size_t p; !w->oom && (p = atomic_fetch_add(&wp->piece, 1)) < pieces;) {
        size_t k0 = wp->k0 + p * WALK_PIECE;
        size_t k1 = wp->k1 - k0 > WALK_PIECE ? k0 + WALK_PIECE : wp->k1;
        if (!walk_piece(wp, w, k0, k1))
            w->oom = true;
    }
}

/* Applies one thread's records: the nodes' counts, marks and count sums, the edits into rem
 * and add. False when out of memory. */
static bool replay_walks(insitu__octree *t, const u64vec *rec, u64vec *rem, u64vec *add,
                         insitu__octree_delta *delta)
{
    for (size_t x = 0; x < rec->n;) {
        uint64_t head = rec->v[x];
        uint32_t s = (uint32_t)head;
        bool same = (head >> 32) & 1u;
        size_t nio = (uint32_t)rec->v[x + 1], nlo = (size_t)(rec->v[x + 1] >> 32);
        size_t nin = (uint32_t)rec->v[x + 2], nln = (size_t)(rec->v[x + 2] >> 32);
        const uint64_t *io = rec->v + x + 3, *lo = io + nio, *in = lo + nlo, *ln = in + nin;
        x += 3 + nio + nlo + nin + nln;
        delta->changed++;
        if (same) {
            /* Same leaves: only the split rule of a leaf it is in may see a change (its
             * would-be children's counts). A leaf that keeps that sum gets the difference
             * and is looked at again only when it changed; one that does not is looked at
             * again anyway (the sum is then counted from its list). */
            for (size_t j = 0; j < nln; ++j) {
                uint32_t leaf = (uint32_t)(ln[j] >> 4);
                onode *nd = &t->nodes[leaf];
                if (nd->depth >= t->max_depth)
                    continue;
                if (nd->flags & NODE_CSUM) {
                    unsigned po = (unsigned)(lo[j] & 15u), pn = (unsigned)(ln[j] & 15u);
                    if (po == pn)
                        continue;
                    nd->csum = nd->csum + pn - po;
                }
                touch_path(t, leaf);
            }
            continue;
        }
        delta->moved++;
        for (size_t j = 0; j < nio; ++j) {
            t->nodes[io[j]].count--;
            t->nodes[io[j]].flags |= NODE_TOUCHED;
        }
        for (size_t j = 0; j < nin; ++j) {
            t->nodes[in[j]].count++;
            t->nodes[in[j]].flags |= NODE_TOUCHED;
        }
        for (size_t j = 0; j < nlo; ++j) {
            uint32_t leaf = (uint32_t)(lo[j] >> 4);
            onode *nd = &t->nodes[leaf];
            nd->flags |= NODE_TOUCHED;
            if (nd->flags & NODE_CSUM)
                nd->csum -= (uint32_t)(lo[j] & 15u);
            if (!vec64_push(rem, (uint64_t)leaf << 32 | s))
                return false;
        }
        for (size_t j = 0; j < nln; ++j) {
            uint32_t leaf = (uint32_t)(ln[j] >> 4);
            onode *nd = &t->nodes[leaf];
            nd->flags |= NODE_TOUCHED;
            if (nd->flags & NODE_CSUM)
                nd->csum += (uint32_t)(ln[j] & 15u);
            if (!vec64_push(add, (uint64_t)leaf << 32 | s))
                return false;
        }
    }
    return true;
}

/* validate_particles for the listed slots below ps->count alone. */
static insitu_result validate_listed(const insitu__particle_set *ps, const uint32_t *list, size_t n,
                                     insitu__msg *m)
{
    if (ps->count > UINT32_MAX)
        return validate_particles(ps, m);
    if (ps->count > 0 && (!ps->pos || !ps->radius))
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "octree build: %zu particles but pos or radius is NULL", ps->count);
    for (size_t k = 0; k < n; ++k) {
        size_t i = list[k];
        if (k + LISTED_AHEAD < n)
            prefetch_particle(ps, list[k + LISTED_AHEAD]);
        if (i >= ps->count)
            continue;
        if (!particle_ok(ps, i))
            return particle_error(ps, i, m);
    }
    return INSITU_OK;
}

/* COMPACTION. REUSE takes given-up reservations again, but scraps pile up: at 1% of 1,000,000
 * particles moved, the entries outgrew their GPU buffer's room (a sixteenth) at the 55th
 * update and the buffer was regrown (a copy twice its size: 0.6-0.8 s on llvmpipe, the new
 * pages faulted in), and outgrew their own array's quarter at the 207th (realloc: 0.5 s).
 * The reservations themselves grow too (a list that moves gets a quarter more), so compacting
 * alone left the entries over that room again 150 updates later. insitu__octree_compact slides
 * every leaf's reservation down over the holes before it, in the order they lie (so each moves
 * to a lower offset, in place: no second array), cut back to what a build would reserve for
 * its list now (LEAF SLACK; never under what the list takes, a list with holes its header and
 * span), and forgets the free pieces. The leaves and their lists (word for word, in their
 * order) stay; the links change, so the caller uploads the nodes and entries whole. Returns
 * false, the tree untouched, when out of memory (for the leaves' order). */
bool insitu__octree_compact(insitu__octree *t)
{
    size_t leaves = 0;
    for (size_t i = 0; i < t->node_count; ++i)
        leaves += !t->nodes[i].internal && t->nodes[i].cap > 0;
    uint64_t *key = malloc((2 * leaves + 1) * sizeof *key);
    if (!key)
        return false;
    size_t k = 0;
    for (size_t i = 0; i < t->node_count; ++i) {
        const onode *nd = &t->nodes[i];
        if (!nd->internal && nd->cap > 0)
            key[k++] = (uint64_t)nd->link << 32 | (uint64_t)i;
    }
    radix_sort_u64(key, key + leaves, leaves);
    size_t out = 0;
    for (size_t j = 0; j < leaves; ++j) {
        onode *nd = &t->nodes[(uint32_t)key[j]];
        size_t need = leaf_gapped(nd) ? (size_t)nd->span + 1 : nd->count,
               cap = leaf_reserve(t, nd->count);
        if (cap < need)
            cap = need;
        if (cap > nd->cap)
            cap = nd->cap;   /* (a reservation only shrinks: the words are all there) */
        if (nd->link != out)
            memmove(t->entries + out, t->entries + nd->link, need * sizeof *t->entries);
        if (cap > need)   /* the room after a list as a build leaves it: zeros */
            memset(t->entries + out + need, 0, (cap - need) * sizeof *t->entries);
        nd->link = (uint32_t)out;
        nd->cap = (uint32_t)cap;
        out += cap;
    }
    for (size_t i = 0; i < t->node_count; ++i) {   /* empty reservations: no words */
        onode *nd = &t->nodes[i];
        if (!nd->internal && nd->cap == 0 && !(nd->flags & NODE_FREE))
            nd->link = (uint32_t)out;
    }
    free(key);
    t->entry_count = out;
    t->entry_live = out;
    t->stats.entry_words = t->stats.reserved_words = out;
    for (unsigned b = 0; b < FREE_CLASSES; ++b)
        t->free_ents[b].n = 0;
    return true;
}

void insitu__octree_set_reuse(insitu__octree *t, bool on)
{
    if (t)
        t->no_reuse = !on;
}

void insitu__octree_shuffle_lists(insitu__octree *t, uint64_t seed)
{
    if (!t)
        return;
    uint64_t x = seed | 1;
    for (size_t i = 0; i < t->node_count; ++i) {
        const onode *nd = &t->nodes[i];
        if (nd->internal || (nd->flags & NODE_FREE) || leaf_gapped(nd) || nd->count < 2)
            continue;
        uint32_t *w = t->entries + nd->link;
        for (size_t j = nd->count - 1; j > 0; --j) {   /* Fisher-Yates, xorshift64 */
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            size_t k = (size_t)(x % (j + 1));
            uint32_t v = w[j];
            w[j] = w[k];
            w[k] = v;
        }
    }
}

long insitu__octree_check_walks(insitu__octree *t, const insitu__particle_set *ps)
{
    if (!t || !ps)
        return -1;
    for (int d = 0; d < MAX_DEPTH_LIMIT + 3; ++d)
        t->cell[d] = ldexp(t->root_size, -d);
    u32vec view = {0}, in[2] = {{0}};
    u64vec lv[2] = {{0}};
    long differ = -1;
    if (make_view(t, &view)) {
        differ = 0;
#if WALK_VIEW
        for (size_t i = 0; i < ps->count; ++i) {
            if (!walk_particle(t, ps->pos + 3 * i, ps->radius[i], &in[0], &lv[0]) ||
                !walk_view(t, view.v, ps->pos + 3 * i, ps->radius[i], &in[1], &lv[1])) {
                differ = -2;
                break;
            }
            differ += in[0].n != in[1].n || lv[0].n != lv[1].n ||
                      (in[0].n && memcmp(in[0].v, in[1].v, in[0].n * sizeof *in[0].v)) ||
                      (lv[0].n && memcmp(lv[0].v, lv[1].v, lv[0].n * sizeof *lv[0].v));
        }
#endif
    }
    free(view.v);
    for (int k = 0; k < 2; ++k) {
        free(in[k].v);
        free(lv[k].v);
    }
    return differ;
}

void insitu__octree_set_holes(insitu__octree *t, bool on)
{
    if (t)
        t->holes = on;
}

insitu_result insitu__octree_update(insitu__octree *t, const insitu__particle_set *prev,
                                    const insitu__particle_set *next, insitu__octree_delta *delta,
                                    insitu__msg *m)
{
    return insitu__octree_update_listed(t, prev, next, NULL, 0, delta, m);
}

/* The leaf of the next edits, rem->v[i] or add->v[j] (leaf in the high 32 bits, both sorted);
 * UINT32_MAX when both are done. */
static inline uint32_t edit_leaf(const u64vec *rem, size_t i, const u64vec *add, size_t j)
{
    uint32_t leaf = i < rem->n ? (uint32_t)(rem->v[i] >> 32) : UINT32_MAX;
    if (j < add->n && (uint32_t)(add->v[j] >> 32) < leaf)
        leaf = (uint32_t)(add->v[j] >> 32);
    return leaf;
}

/* *i past the edits of `leaf` in v. */
static inline void after_leaf(const u64vec *v, size_t *i, uint32_t leaf)
{
    while (*i < v->n && (uint32_t)(v->v[*i] >> 32) == leaf)
        ++*i;
}

/* Sorts an update's edits (leaf << 32 | slot, leaf < nodes, all distinct) ascending, into
 * a: one counting pass by leaf (a count per node in *hist), then each leaf's few edits by
 * slot. The radix sort of the whole keys took 6 passes over them (3 bytes of leaf, 3 of slot
 * at 1M particles); it is kept where the edits outnumber the nodes 8 to 1, and when the
 * counts cannot be had (out of memory). tmp holds n keys. */
static void sort_edits(uint64_t *a, uint64_t *tmp, size_t n, size_t nodes, u32vec *hist)
{
    if (n < 2)
        return;
    if (n > 8 * nodes || n > UINT32_MAX ||
        !grow((void **)&hist->v, &hist->cap, nodes + 1, sizeof *hist->v)) {
        radix_sort_u64(a, tmp, n);
        return;
    }
    uint32_t *h = hist->v;
    memset(h, 0, (nodes + 1) * sizeof *h);
    for (size_t i = 0; i < n; ++i)
        h[(a[i] >> 32) + 1]++;
    for (size_t k = 1; k <= nodes; ++k)
        h[k] += h[k - 1];
    for (size_t i = 0; i < n; ++i)
        tmp[h[a[i] >> 32]++] = a[i];
    /* h[k] is now where leaf k's run ends (and leaf k + 1's begins) */
    for (size_t k = 0, b = 0; k < nodes && b < n; ++k) {
        size_t e = h[k];
        if (e - b > 32)
            radix_sort_u64(tmp + b, a + b, e - b);   /* (a's part as its scratch) */
        else
            insertion_sort_u64(tmp + b, e - b);
        b = e;
    }
    memcpy(a, tmp, n * sizeof *a);
}

/* The removals and the additions sorted at once, on two threads (when the update has them):
 * at 1M particles, 1% moved, 200,000 of each, ~1.8 ms a sort. The pieces (run_pieces) are
 * the two sorts, so a thread that could not start leaves its sort to the other. */
#define SORT_PAR_MIN 65536       /* edits; fewer: a thread's start costs what it saves */

typedef struct sort_pass {
    u64vec *v[2];
    uint64_t *tmp[2];
    u32vec *hist[2];
    size_t nodes;
} sort_pass;

static void sort_piece(void *ctx, size_t k)
{
    sort_pass *sp = ctx;
    sort_edits(sp->v[k]->v, sp->tmp[k], sp->v[k]->n, sp->nodes, sp->hist[k]);
}

/* Asks for leaf's list (all of it, up to 4 KiB) ahead of its edits (see apply_serial). */
static inline void prefetch_list(const insitu__octree *t, uint32_t leaf)
{
    const onode *pn = &t->nodes[leaf];
    const char *pe = (const char *)(t->entries + pn->link);
    size_t bytes = (leaf_gapped(pn) ? (size_t)pn->span + 1 : (size_t)pn->count) * sizeof *t->entries;
    for (size_t o = 0; o < bytes && o < 8192; o += 64)
        __builtin_prefetch(pe + o, 0, 2);
}

/* Each leaf's edits, in leaf order (rem, add: sorted, leaf in the high 32 bits). */
static insitu_result apply_serial(updater *u, const u64vec *rem, const u64vec *add, insitu__msg *m)
{
    insitu__octree *t = u->t;
    insitu_result res;
    /* The leaves' lists are scattered over the entries, and each edit's binary search in a
     * list not in the cache was a chain of misses (at 1M particles, 1% moved, half of the
     * edits' time): while a leaf is edited, the next one's list is fetched (all of it, up to
     * 4 KiB) and the one after's node. */
    size_t i = 0, j = 0, i2 = 0, j2 = 0, i3, j3;
    uint32_t leaf = edit_leaf(rem, 0, add, 0), nl;
    after_leaf(rem, &i2, leaf);
    after_leaf(add, &j2, leaf);
    nl = edit_leaf(rem, i2, add, j2);
    i3 = i2;
    j3 = j2;
    after_leaf(rem, &i3, nl);
    after_leaf(add, &j3, nl);
    while (leaf != UINT32_MAX) {
        uint32_t nnl = edit_leaf(rem, i3, add, j3);
        if (nnl != UINT32_MAX)
            __builtin_prefetch(&t->nodes[nnl]);
        if (nl != UINT32_MAX)
            prefetch_list(t, nl);
        if ((res = apply_leaf(u, leaf, rem->v + i, i2 - i, add->v + j, j2 - j, m)) != INSITU_OK)
            return res;
        i = i2;
        j = j2;
        i2 = i3;
        j2 = j3;
        leaf = nl;
        nl = nnl;
        after_leaf(rem, &i3, nl);
        after_leaf(add, &j3, nl);
    }
    return INSITU_OK;
}

/* APPLY THREADS. An edit that keeps a list in its reservation touches nothing but the leaf's
 * node and list, so the leaves' edits run in pieces on the update's threads (t->threads, as
 * the walks), each worker with its own scratch and its own notes of dirty leaves and entry
 * ranges, added to the tree's after. A leaf whose list must move (a dense list that outgrows
 * its reservation; one with holes whose rewrite would not fit: gapped_fits), and a dense one
 * a worker finds wrong (an edit the list disagrees with, out of memory) are left untouched
 * and edited afterwards on the calling thread, in leaf order, as apply_serial would: moves
 * are the only edits that allocate, and their order alone decides where lists go, so the
 * tree is the same for any number of threads. A list with holes is edited as it goes, so an
 * edit of one that fails fails the update (the first such leaf's message), as on one thread.
 * At 1M particles, 1% moved, the edits were a third of an update. */
#define APPLY_PAR_MIN 16384      /* edits (removals and additions) */
#define APPLY_PIECE 256          /* leaves a piece */

typedef struct apply_pass {
    const u64vec *rem, *add;
    const size_t *gi, *gj;     /* leaf k's edits: rem[gi[k] .. gi[k + 1]), add[gj[k] .. gj[k + 1]) */
    const uint32_t *order;     /* the leaves k in the order of their lists in the entries */
    size_t groups;
    uint8_t *deferred;         /* per leaf: left to the calling thread */
    updater *w;                /* per thread */
    struct {
        size_t group;          /* the first leaf (in leaf order) whose edits failed, or SIZE_MAX */
        insitu_result res;
        insitu__msg msg;
    } fail[WALK_THREADS];
    _Atomic size_t next;
} apply_pass;

static void apply_slice(void *ctx, int id)
{
    apply_pass *ap = ctx;
    updater *u = &ap->w[id];
    const insitu__octree *t = u->t;
    insitu__msg m;
    size_t pieces = (ap->groups + APPLY_PIECE - 1) / APPLY_PIECE;
    for (size_t k; (k = atomic_fetch_add(&ap->next, 1)) < pieces;) {
        size_t g0 = k * APPLY_PIECE, g1 = ap->groups - g0 > APPLY_PIECE ? g0 + APPLY_PIECE : ap->groups;
        for (size_t o = g0; o < g1; ++o) {
            size_t g = ap->order[o];
            size_t i = ap->gi[g], j = ap->gj[g], i2 = ap->gi[g + 1], j2 = ap->gj[g + 1];
            /* (as apply_serial, further ahead: a dense leaf's edits are one pass over its list) */
            if (o + 4 < g1) {
                size_t g4 = ap->order[o + 4];
                __builtin_prefetch(&t->nodes[edit_leaf(ap->rem, ap->gi[g4], ap->add, ap->gj[g4])]);
            }
            if (o + 2 < g1) {
                size_t g2 = ap->order[o + 2];
                prefetch_list(t, edit_leaf(ap->rem, ap->gi[g2], ap->add, ap->gj[g2]));
            }
            u->deferred = false;
            insitu_result r = apply_leaf(u, edit_leaf(ap->rem, i, ap->add, j), ap->rem->v + i,
                                         i2 - i, ap->add->v + j, j2 - j, &m);
            ap->deferred[g] = u->deferred;
            /* An edit that failed may have left its list half done (a list with holes is
             * edited as it goes): the update fails, as it would on one thread. */
            if (r != INSITU_OK && g < ap->fail[id].group) {
                ap->fail[id].group = g;
                ap->fail[id].res = r;
                ap->fail[id].msg = m;
            }
        }
    }
}

static insitu_result apply_threads(updater *u, const u64vec *rem, const u64vec *add,
                                   insitu__msg *m)
{
    insitu__octree *t = u->t;
    size_t groups = 0;
    for (size_t i = 0, j = 0; i < rem->n || j < add->n; ++groups) {
        uint32_t leaf = edit_leaf(rem, i, add, j);
        after_leaf(rem, &i, leaf);
        after_leaf(add, &j, leaf);
    }
    int threads = t->threads < 1 ? 1 : t->threads < WALK_THREADS ? t->threads : WALK_THREADS;
    size_t *gi = malloc((groups + 1) * sizeof *gi), *gj = malloc((groups + 1) * sizeof *gj);
    uint8_t *deferred = malloc(groups ? groups : 1);
    uint64_t *keys = malloc(2 * (groups ? groups : 1) * sizeof *keys);
    uint32_t *order = malloc((groups ? groups : 1) * sizeof *order);
    updater w[WALK_THREADS];
    if (!gi || !gj || !deferred || !keys || !order || groups > UINT32_MAX) {
        free(gi);
        free(gj);
        free(deferred);
        free(keys);
        free(order);
        return apply_serial(u, rem, add, m);
    }
    size_t g = 0, i = 0, j = 0;
    for (; i < rem->n || j < add->n; ++g) {
        gi[g] = i;
        gj[g] = j;
        uint32_t leaf = edit_leaf(rem, i, add, j);
        after_leaf(rem, &i, leaf);
        after_leaf(add, &j, leaf);
    }
    gi[groups] = rem->n;
    gj[groups] = add->n;
    /* The lists in the order they lie in the entries: read in leaf order they were a jump each
     * (at 1M particles, 62,000 lists: 19.5 ms to read them all that way, 6 ms in place order;
     * a build lays lists out depth first, and numbers nodes 8 siblings at a time). */
    for (size_t k = 0; k < groups; ++k)
        keys[k] = (uint64_t)t->nodes[edit_leaf(rem, gi[k], add, gj[k])].link << 32 | k;
    radix_sort_u64(keys, keys + groups, groups);
    for (size_t k = 0; k < groups; ++k)
        order[k] = (uint32_t)keys[k];
    free(keys);
    for (int k = 0; k < threads; ++k)
        w[k] = (updater){.t = t, .next = u->next, .par = true};
    apply_pass ap = {rem, add, gi, gj, order, groups, deferred, w, {{0}}, 0};
    for (int k = 0; k < WALK_THREADS; ++k)
        ap.fail[k].group = SIZE_MAX;
    (void)run_parallel(threads, apply_slice, &ap);   /* any threads started do every piece */
    for (int k = 0; k < threads; ++k) {
        for (size_t x = 0; x < w[k].dirty.n; ++x)
            if (!vec_push(&t->dirty_nodes, w[k].dirty.v[x]))
                t->dirty_failed = true;
        for (size_t x = 0; x < w[k].range_n; ++x)
            if (!note_entries(t, w[k].ranges[x].first, w[k].ranges[x].count))
                t->dirty_failed = true;
        if (w[k].sink_failed)
            t->dirty_failed = true;
        free(w[k].tmp.v);
        free(w[k].stack.v);
        free(w[k].list.v);
        free(w[k].dirty.v);
        free(w[k].ranges);
    }
    insitu_result res = INSITU_OK;
    size_t failed = SIZE_MAX;
    for (int k = 0; k < threads; ++k)
        if (ap.fail[k].group < failed) {
            failed = ap.fail[k].group;
            res = ap.fail[k].res;
            *m = ap.fail[k].msg;
        }
    for (g = 0; g < groups && res == INSITU_OK; ++g)
        if (deferred[g])
            res = apply_leaf(u, edit_leaf(rem, gi[g], add, gj[g]), rem->v + gi[g],
                             gi[g + 1] - gi[g], add->v + gj[g], gj[g + 1] - gj[g], m);
    free(gi);
    free(gj);
    free(deferred);
    free(order);
    return res;
}

insitu_result insitu__octree_update_listed(insitu__octree *t, const insitu__particle_set *prev,
                                           const insitu__particle_set *next, const uint32_t *list,
                                           size_t listed, insitu__octree_delta *delta,
                                           insitu__msg *m)
{
    if (!delta)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "octree update: delta is NULL");
    memset(delta, 0, sizeof *delta);
    if (!t || !prev || !next)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "octree update: tree, prev or next is NULL");
    if (prev->count != t->particle_count || (prev->count > 0 && (!prev->pos || !prev->radius)))
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "octree update: prev holds %zu particles, the tree was made from %zu",
                            prev->count, t->particle_count);
    insitu_result res = list ? validate_listed(next, list, listed, m) : validate_particles(next, m);
    if (res != INSITU_OK)
        return res;
    if (!list || !listed_root_same(t, prev, next, list, listed)) {
        insitu__octree probe;
        memset(&probe, 0, sizeof probe);
        if ((res = fit_root(next, &probe, m)) != INSITU_OK)
            return res;
        if (memcmp(probe.root_min, t->root_min, sizeof probe.root_min) != 0 ||
            probe.root_size != t->root_size) {
            delta->reason = "the root box changed";
            return INSITU_OK;
        }
        memcpy(t->sbox, probe.sbox, sizeof t->sbox);
        t->sbox_first = probe.sbox_first;
    }
    if (t->entry_count - t->entry_live > t->entry_live + 4096) {
        delta->reason = "the entry buffer is more holes than entries";
        return INSITU_OK;
    }
    if (prev->count >= ENTRY_GAP || next->count >= ENTRY_GAP) {
        delta->reason = "2^31 particles or more: a list's holes are flagged in a slot's top bit";
        return INSITU_OK;
    }

    for (int d = 0; d < MAX_DEPTH_LIMIT + 3; ++d)
        t->cell[d] = ldexp(t->root_size, -d);
    updater u = {0};
    u.t = t;
    u.next = next;
    /* the working buffers of the last update, emptied (given back at the end) */
    scratch *sc = &t->sc;
    u64vec rem = sc->rem, add = sc->add, sortv = sc->sort;
    u.tmp = sc->tmp;
    u.stack = sc->stack;
    u.list = sc->list;
    memset(sc, 0, offsetof(scratch, keys));
    rem.n = add.n = 0;
    uint64_t *sort_tmp = NULL;
    t->tracking = true;
    t->dirty_failed = false;
    t->dirty_nodes.n = 0;
    t->erange_count = 0;
    size_t nold = prev->count, nnew = next->count, nmax = nold > nnew ? nold : nnew;
    size_t steps = list ? listed : nmax;
    walk_pass wp = {t, prev, next, list, make_view(t, &sc->view) ? sc->view.v : NULL, nold, nnew,
                    0, 0, 0, sc->w};
    for (size_t k0 = 0; k0 < steps; k0 += WALK_CHUNK) {
        wp.k0 = k0;
        wp.k1 = steps - k0 > WALK_CHUNK ? k0 + WALK_CHUNK : steps;
        atomic_store(&wp.piece, 0);
        int want = (int)((wp.k1 - k0) / WALK_PER_THREAD);
        int most = t->threads > 1 ? t->threads : 1;
        int threads = want < 1 ? 1 : want < most ? want : most;
        for (int id = 0; id < threads; ++id) {
            sc->w[id].rec.n = 0;
            sc->w[id].oom = false;
        }
        /* the threads that started take every piece between them */
        (void)run_parallel(threads, walk_slice, &wp);
        for (int id = 0; id < threads; ++id)
            if (sc->w[id].oom)
                goto oom;
        for (int id = 0; id < threads; ++id)
            if (!replay_walks(t, &sc->w[id].rec, &rem, &add, delta))
                goto oom;
    }
    bool two = t->threads > 1 && rem.n + add.n >= SORT_PAR_MIN;
    size_t big = two ? rem.n + add.n : rem.n > add.n ? rem.n : add.n;
    if (big > 0 && !grow((void **)&sortv.v, &sortv.cap, big, sizeof *sortv.v))
        goto oom;
    sort_tmp = sortv.v;
    if (two) {
        sort_pass sp = {{&rem, &add}, {sort_tmp, sort_tmp + rem.n}, {&sc->hist, &sc->hist2},
                        t->node_count};
        run_pieces(2, 2, sort_piece, &sp);
    } else {
        sort_edits(rem.v, sort_tmp, rem.n, t->node_count, &sc->hist);
        sort_edits(add.v, sort_tmp, add.n, t->node_count, &sc->hist);
    }
    res = rem.n + add.n >= APPLY_PAR_MIN
              ? apply_threads(&u, &rem, &add, m)
              : apply_serial(&u, &rem, &add, m);
    if (res != INSITU_OK)
        goto fail;
    t->particle_count = nnew;
    if ((res = restructure(&u, m)) != INSITU_OK)
        goto fail;
    if ((res = finish_delta(t, delta, m)) != INSITU_OK)
        goto fail;
    compute_stats(t);
    delta->updated = true;
    goto done;
oom:
    res = insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "octree update: out of memory (%zu particles)",
                       nmax);
fail:
    memset(delta, 0, sizeof *delta);
done:
    t->tracking = false;
    sc->rem = rem;
    sc->add = add;
    sc->sort = sortv;
    sc->tmp = u.tmp;
    sc->stack = u.stack;
    sc->list = u.list;
    scratch_release(sc, SCRATCH_KEEP);   /* a step that moved most particles: not kept */
    return res;
}

static void encode_node(const onode *nd, uint32_t s[2])
{
    if (nd->internal) {
        s[0] = 2u;
        s[1] = (nd->link - 1u) / 8u;
    } else if (nd->count > 0) {
        s[0] = (leaf_gapped(nd) ? 3u : 1u) | (nd->count << 2);
        s[1] = nd->link;
    } else {
        s[0] = 0u;
        s[1] = 0u;
    }
}

void insitu__octree_encode_nodes(const insitu__octree *t, size_t first, size_t count, uint32_t *out)
{
    for (size_t w = first; w < first + count; ++w) {
        uint32_t s[2];
        encode_node(&t->nodes[w / 2 + 1], s);
        out[w - first] = s[w % 2];
    }
}

const uint32_t *insitu__octree_entries(const insitu__octree *t, size_t *count)
{
    if (count)
        *count = t ? t->entry_count : 0;
    return t ? t->entries : NULL;
}

void insitu__octree_gpu_sizes(const insitu__octree *t, size_t *node_words, size_t *entry_words)
{
    if (node_words)
        *node_words = t ? 2 * (t->node_count - 1) : 0;
    if (entry_words)
        *entry_words = t ? t->entry_count : 0;
}

/* ------------------------------------------------------------------ GPU encoding */

insitu_result insitu__octree_check_encodable(const insitu__octree *t, insitu__msg *m)
{
    if (!t)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "octree encode: tree is NULL");
    size_t slots = t->node_count - 1;   /* every node but the root has a slot */
    if (slots / 8 > (size_t)1 << 29)
        return insitu__fail(m, INSITU_ERR_OVERFLOW,
                            "octree encode: %zu internal nodes: slot indices exceed 32 bits",
                            slots / 8);
    if (t->entry_count > UINT32_MAX)
        return insitu__fail(m, INSITU_ERR_OVERFLOW,
                            "octree encode: %zu point entries: offsets exceed 32 bits",
                            t->entry_count);
    for (size_t i = 1; i < t->node_count; ++i)
        if (!t->nodes[i].internal && leaf_span(&t->nodes[i]) >= GPU_COUNT_LIMIT)
            return insitu__fail(m, INSITU_ERR_OVERFLOW,
                                "octree encode: a leaf's list is %lu words (limit 2^30 - 1)",
                                (unsigned long)leaf_span(&t->nodes[i]));
    return INSITU_OK;
}

insitu_result insitu__octree_encode(const insitu__octree *t, insitu__octree_gpu *gpu, insitu__msg *m)
{
    if (!gpu)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "octree encode: gpu is NULL");
    memset(gpu, 0, sizeof *gpu);
    insitu_result res = insitu__octree_check_encodable(t, m);
    if (res != INSITU_OK)
        return res;
    size_t words = 2 * (t->node_count - 1);
    gpu->nodes = malloc(words * sizeof *gpu->nodes);
    gpu->entries = malloc((t->entry_count ? t->entry_count : 1) * sizeof *gpu->entries);
    if (!gpu->nodes || !gpu->entries) {
        insitu__octree_gpu_free(gpu);
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                            "octree encode: out of memory (%zu node words, %zu entries)", words,
                            t->entry_count);
    }
    for (size_t i = 1; i < t->node_count; ++i)
        encode_node(&t->nodes[i], gpu->nodes + 2 * (i - 1));
    if (t->entry_count)
        memcpy(gpu->entries, t->entries, t->entry_count * sizeof *gpu->entries);
    gpu->node_words = words;
    gpu->entry_count = t->entry_count;
    memcpy(gpu->root_min, t->root_min, sizeof gpu->root_min);
    gpu->root_size = t->root_size;
    return INSITU_OK;
}

void insitu__octree_gpu_free(insitu__octree_gpu *gpu)
{
    if (!gpu)
        return;
    free(gpu->nodes);
    free(gpu->entries);
    memset(gpu, 0, sizeof *gpu);
}

typedef struct gtask {
    uint32_t node;
    int depth;                 /* of the node's children */
    uint32_t coord[3];         /* of the node */
} gtask;

insitu_result insitu__octree_gpu_for_each_leaf(const uint32_t *nodes, size_t node_words,
                                               const uint32_t *entries, size_t entry_count,
                                               insitu__leaf_fn fn, void *user, insitu__msg *m)
{
    if (!nodes || !fn || (entry_count > 0 && !entries))
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "octree decode: nodes, entries or fn is NULL");
    if (node_words < 16 || node_words % 16 != 0)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "octree decode: node_words %zu is not a positive multiple of 16 "
                            "(8 slots of 2 words per internal node)", node_words);
    size_t internal = node_words / 16;
    unsigned char *seen = calloc(internal / 8 + 1, 1);
    uint32_t *live = NULL;     /* a list with holes, without them */
    size_t live_cap = 0;
    if (!seen)
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "octree decode: out of memory");
    gtask stack[8 * (MAX_DEPTH_LIMIT + 2)];
    int sp = 0;
    insitu_result res = INSITU_OK;
    seen[0] = 1;
    stack[sp++] = (gtask){0, 1, {0, 0, 0}};
    while (sp > 0 && res == INSITU_OK) {
        gtask g = stack[--sp];
        for (unsigned c = 0; c < 8 && res == INSITU_OK; ++c) {
            size_t slot = (size_t)g.node * 8 + c;
            uint32_t x = nodes[2 * slot], y = nodes[2 * slot + 1];
            uint32_t type = x & 3u, val = x >> 2;
            uint32_t q[3] = {2u * g.coord[0] + (c & 1u), 2u * g.coord[1] + ((c >> 1) & 1u),
                             2u * g.coord[2] + (c >> 2)};
            if (type == 0) {
                if (val != 0 || y != 0)
                    res = insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                                       "octree decode: slot %zu (depth %d): empty leaf with "
                                       "nonzero payload (x = %lu, y = %lu)", slot, g.depth,
                                       (unsigned long)x, (unsigned long)y);
            } else if (type == 1) {
                if (val == 0 || (uint64_t)y + val > entry_count) {
                    res = insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                                       "octree decode: slot %zu (depth %d): leaf entries "
                                       "[%lu, %lu + %lu) outside the %zu entries", slot,
                                       g.depth, (unsigned long)y, (unsigned long)y,
                                       (unsigned long)val, entry_count);
                    break;
                }
                /* a set in any order (DENSE LISTS): no particle twice */
                const uint32_t *list = entries + y;
                if (!grow((void **)&live, &live_cap, 2 * (size_t)val, sizeof *live)) {
                    res = insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "octree decode: out of memory");
                    break;
                }
                memcpy(live, list, val * sizeof *live);
                sort_u32(live, live + val, val);
                for (uint32_t j = 0; j < val; ++j)
                    if (j > 0 && live[j] == live[j - 1]) {
                        res = insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                                           "octree decode: slot %zu (depth %d): leaf list at %lu "
                                           "holds particle %lu twice", slot, g.depth,
                                           (unsigned long)y, (unsigned long)live[j]);
                        break;
                    }
                if (res != INSITU_OK)
                    break;
                insitu__octree_leaf leaf = {g.depth, {q[0], q[1], q[2]}, val, list};
                fn(user, &leaf);
            } else if (type == 3) {
                /* a list with holes: its word count, then its words */
                uint32_t span = y < entry_count ? entries[y] : 0;
                if (val == 0 || y >= entry_count || span < val ||
                    (uint64_t)y + 1 + span > entry_count) {
                    res = insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                                       "octree decode: slot %zu (depth %d): leaf of %lu particles "
                                       "with holes: its %lu words at %lu + 1 do not fit the %zu "
                                       "entries or its count", slot, g.depth, (unsigned long)val,
                                       (unsigned long)span, (unsigned long)y, entry_count);
                    break;
                }
                const uint32_t *w = entries + y + 1;
                if (!grow((void **)&live, &live_cap, val, sizeof *live)) {
                    res = insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "octree decode: out of memory");
                    break;
                }
                size_t n = 0;
                for (uint32_t j = 0; j < span && res == INSITU_OK; ++j) {
                    bool hole = (w[j] & ENTRY_GAP) != 0;
                    uint32_t v = w[j] & ~ENTRY_GAP;
                    const char *why = NULL;
                    if (j > 0 && v < (w[j - 1] & ~ENTRY_GAP))
                        why = "slots not in order";
                    else if (!hole && n > 0 && v <= live[n - 1])
                        why = "particles not strictly ascending";
                    else if (hole && j + 1 == span)
                        why = "a hole as its last word";
                    else if (!hole && n == val)
                        why = "more particles than its count";
                    if (why)
                        res = insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                                           "octree decode: slot %zu (depth %d): leaf list with "
                                           "holes: %s at entry %lu", slot, g.depth, why,
                                           (unsigned long)(y + 1 + j));
                    else if (!hole)
                        live[n++] = v;
                }
                if (res == INSITU_OK && n != val)
                    res = insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                                       "octree decode: slot %zu (depth %d): leaf list with holes "
                                       "holds %zu particles, its count says %lu", slot, g.depth,
                                       n, (unsigned long)val);
                if (res != INSITU_OK)
                    break;
                insitu__octree_leaf leaf = {g.depth, {q[0], q[1], q[2]}, val, live};
                fn(user, &leaf);
            } else if (type == 2) {
                if (val != 0)
                    res = insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                                       "octree decode: slot %zu (depth %d): internal node with "
                                       "nonzero bits above the type (x = %lu)", slot, g.depth,
                                       (unsigned long)x);
                else if (y >= internal)
                    res = insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                                       "octree decode: slot %zu (depth %d): child node %lu out "
                                       "of range (%zu internal nodes)", slot, g.depth,
                                       (unsigned long)y, internal);
                else if (seen[y / 8] & (1u << (y % 8)))
                    res = insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                                       "octree decode: slot %zu (depth %d): child node %lu is "
                                       "referenced twice (a cycle or a shared subtree)", slot,
                                       g.depth, (unsigned long)y);
                else if (g.depth >= MAX_DEPTH_LIMIT)
                    res = insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                                       "octree decode: slot %zu: internal node at depth %d "
                                       "(leaves are at most %d deep)", slot, g.depth,
                                       MAX_DEPTH_LIMIT);
                else {
                    seen[y / 8] |= (unsigned char)(1u << (y % 8));
                    stack[sp++] = (gtask){y, g.depth + 1, {q[0], q[1], q[2]}};
                }
            }
        }
    }
    free(live);
    free(seen);
    return res;
}

/* ------------------------------------------------------------------ leaf_threshold = auto */

/* The GPU words (nodes, entries) a fresh build at threshold T2 would have, from `t`, a fresh
 * build at a threshold T <= T2. That tree is this one cut wherever T2 makes a node a leaf:
 * a node split at T2 is split at T as well (n > T2 >= T, and sum + 4 T <= sum + 4 T2 < 4 n),
 * and a node's count and its children's are functions of their cells alone. A node at depth
 * >= 1 stays a leaf at T2 when count <= T2, depth == max_depth, or the split would not pay
 * (worth_splitting), exactly build_tree's tests. */
static void sizes_at(const insitu__octree *t, size_t T2, bool slack, size_t *node_words,
                     size_t *entries)
{
    uint32_t stack[8 * (MAX_DEPTH_LIMIT + 2)];
    int sp = 0;
    size_t internal = 0, ent = 0;
    stack[sp++] = 0;
    while (sp > 0) {
        const onode *nd = &t->nodes[stack[--sp]];
        bool leaf = !nd->internal;
        if (!leaf && nd->depth > 0) {
            size_t sum = 0;
            for (unsigned ch = 0; ch < 8; ++ch)
                sum += t->nodes[nd->link + ch].count;
            leaf = nd->count <= T2 || nd->depth >= t->max_depth ||
                   !worth_splitting(nd->count, sum, T2);
        }
        if (leaf) {
            ent += slack ? leaf_slack_words(nd->count) : nd->count;
            continue;
        }
        internal++;
        for (unsigned ch = 0; ch < 8; ++ch)
            stack[sp++] = nd->link + ch;
    }
    *node_words = 16 * internal;
    *entries = ent;
}

static const int auto_thresholds[] = {8, 16, 32, 64};

insitu_result insitu__octree_build_auto(const insitu__particle_set *ps, int max_depth,
                                        size_t tree_budget, int threads, unsigned flags,
                                        insitu__octree **out, size_t *tree_bytes, insitu__msg *m)
{
    const int nt = (int)(sizeof auto_thresholds / sizeof auto_thresholds[0]);
    insitu__octree *fine = NULL;
    insitu_result res = insitu__octree_build_flags(ps, auto_thresholds[0], max_depth, threads,
                                                   flags, &fine, m);
    if (res != INSITU_OK)
        return res;
    int pick = nt - 1;
    size_t bytes[sizeof auto_thresholds / sizeof auto_thresholds[0]];
    for (int i = 0; i < nt; ++i) {
        size_t nw, ew;
        sizes_at(fine, (size_t)auto_thresholds[i], false, &nw, &ew);
        bytes[i] = 4 * (nw + ew);
        if (bytes[i] <= tree_budget) {
            pick = i;
            break;
        }
    }
    /* The pick is made on the packed tree's size (the slack is the same tree with room). */
    if (tree_bytes)
        *tree_bytes = bytes[pick];
    if (pick == 0) {
        *out = fine;
        return INSITU_OK;
    }
    insitu__octree_free(&fine);
    return insitu__octree_build_flags(ps, auto_thresholds[pick], max_depth, threads, flags, out,
                                      m);
}

void insitu__octree_sizes_at(const insitu__octree *t, int leaf_threshold, size_t *node_words,
                             size_t *entry_words)
{
    size_t nw = 0, ew = 0;
    if (t && leaf_threshold >= t->leaf_threshold)
        sizes_at(t, (size_t)leaf_threshold, t->slack, &nw, &ew);
    if (node_words)
        *node_words = nw;
    if (entry_words)
        *entry_words = ew;
}

int insitu__octree_threshold(const insitu__octree *t)
{
    return t ? t->leaf_threshold : 0;
}

bool insitu__octree_slack(const insitu__octree *t)
{
    return t && t->slack;
}
