/* octree/octree_int.h -- the octree's private parts, shared by the files in octree/: the tree
 * struct and its node layout, the helpers the build and the update both inline, and the
 * functions one octree file calls in another. Never installed; nothing outside octree/
 * includes it.
 *
 * MEMBERSHIP (the one overlap test, used everywhere, relative to root_min in double):
 *   p    = c - root_min                       (per axis)
 *   cell = ldexp(root_size, -depth)
 *   lo   = (double)coord * cell,  hi = (double)(coord + 1) * cell
 *   d    = p < lo ? lo - p : (p > hi ? p - hi : 0)
 *   particle in node  <=>  dx*dx + dy*dy + dz*dz <= r*r   (summed x, y, z, left to right)
 * A particle is in every leaf its sphere overlaps by this test, and in no other leaf.
 * (child_mask below decides it for a node's 8 children at once.)
 *
 * CPU TREE. nodes[0] is the root; every split appends a block of 8 contiguous children, so
 * block b is nodes[1 + 8b .. 8 + 8b] (child slot = (index - 1) % 8) and a node's GPU slot is
 * its index - 1. Each node keeps its parent and depth; integer coordinates follow from the path
 * (the build and the leaf walks carry them). A leaf's particles are entries[link .. link +
 * count), a set: ascending after a build, in any order after updates (update_lists.c's DENSE
 * LISTS; a list with holes: its HOLES). An incremental update can edit this in place: re-point
 * a leaf's (link, count) at a new range appended to entries (leaving a hole), turn a leaf into
 * an internal node by appending a block, or free a block (a free list); each edit touches the
 * GPU slots of one block, 8 * 2 words at 16 * b, and one entries range. Every node keeps
 * `count`, the number of particles overlapping its cell (for a leaf, its list), which is all
 * the split rule needs; free blocks are marked and skipped.
 */
#ifndef INSITU_OCTREE_OCTREE_INT_H
#define INSITU_OCTREE_OCTREE_INT_H

#include "octree/octree.h"
#include "sort.h"

#include <math.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>

/* The helpers below marked OUT_OF_LINE stay calls (a copy in each file that uses them), as
 * GCC compiled them when the octree was one file: as static inline it inlined them at their
 * many call sites, the build's loops a third larger. */
#if defined(__GNUC__)
#define OUT_OF_LINE static __attribute__((noinline, unused))
#else
#define OUT_OF_LINE static
#endif

#define NONE UINT32_MAX
#define SPLIT_GAIN 4         /* 1 / (chance a ray through a cube crosses one octant) */
#define MAX_DEPTH_LIMIT 21
#define ENTRY_RESERVE 24      /* entries reserved per particle by a build (build.c) */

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

/* A hole in a list with holes (update_lists.c, HOLES): the slot it keeps for order, flagged. */
#define ENTRY_GAP UINT32_C(0x80000000)

typedef struct u32vec {
    uint32_t *v;
    size_t n, cap;
} u32vec;

typedef struct u64vec {
    uint64_t *v;
    size_t n, cap;
} u64vec;

/* One thread's walks of an update (update_walks.c): its spheres' inner nodes and leaves, and the
 * records of the particles it walked. */
#define WALK_THREADS 8
typedef struct walker {
    u32vec inner[2];
    u64vec leaves[2];
    u64vec rec;
    bool oom;
} walker;

/* An update's working buffers, kept from one update to the next: allocated afresh each step,
 * their pages were faulted in again each step (update.c frees the big ones). */
typedef struct scratch {
    u32vec tmp, stack, list;
    u64vec rem, add, sort;
    u64vec keys;               /* radix_sort_ranges: keys, then the ranges' copy */
    u32vec hist, hist2;        /* sort_edits: a count per node (of the removals, the additions) */
    u32vec view;               /* the walks' view of the nodes (update_walks.c, WALK VIEW) */
    walker w[WALK_THREADS];    /* after keys: insitu__octree_update_listed keeps them here */
} scratch;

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
     * nor reach past that box keeps the root without a pass over all particles (root_box.c). */
    double sbox[7];
    bool sbox_first;
    bool holes;                /* updates edit lists with holes, else dense (update_lists.c) */
    bool slack;                /* leaves made with room for an update (build.c, LEAF SLACK) */
    int threads;               /* the build's thread count: the update's walks and edits */
    /* The reservations lists left (moved, split, merged), by size class (floor(log2 words)):
     * off << 32 | words, taken again by insitu__octree_alloc_entries_least (update_reuse.c). */
    u64vec free_ents[FREE_CLASSES];
    bool no_reuse;             /* tests: every new reservation at the end (no reuse) */
    bool reused;               /* built in an old tree's arrays (build_threads.c, BUILD REUSE) */
    scratch sc;
};

/* A leaf's list (update_lists.c, HOLES): its words and their count, holes included. */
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
 * with holes; a dense list's are in its own order (update_lists.c, DENSE LISTS). */
OUT_OF_LINE size_t leaf_live(const insitu__octree *t, const onode *nd, uint32_t *out)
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

OUT_OF_LINE bool grow(void **buf, size_t *cap, size_t need, size_t elem)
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
    void *nb = *buf ? realloc(*buf, bytes) : insitu__big_malloc(bytes);
    if (!nb)
        return false;
    *buf = nb;
    *cap = c;
    return true;
}

static inline bool vec_push(u32vec *v, uint32_t x)
{
    if (v->n == v->cap && !grow((void **)&v->v, &v->cap, v->n + 1, sizeof *v->v))
        return false;
    v->v[v->n++] = x;
    return true;
}

static inline bool vec64_push(u64vec *v, uint64_t x)
{
    if (v->n == v->cap && !grow((void **)&v->v, &v->cap, v->n + 1, sizeof *v->v))
        return false;
    v->v[v->n++] = x;
    return true;
}

OUT_OF_LINE void note_dirty(insitu__octree *t, uint32_t node)
{
    if (!t->tracking || (t->nodes[node].flags & NODE_DIRTY))
        return;
    /* Out of memory here only loses the mark: the caller checks dirty_failed. */
    if (vec_push(&t->dirty_nodes, node))
        t->nodes[node].flags |= NODE_DIRTY;
    else
        t->dirty_failed = true;
}

static inline bool note_entries(insitu__octree *t, size_t first, size_t count)
{
    if (t->erange_count == t->erange_cap &&
        !grow((void **)&t->eranges, &t->erange_cap, t->erange_count + 1, sizeof *t->eranges))
        return false;
    t->eranges[t->erange_count++] = (insitu__word_range){first, count};
    return true;
}

static inline double dmax(double a, double b)
{
    return a > b ? a : b;
}

/* The canonical per-axis distance from p to [lo, hi] (MEMBERSHIP above), computed as
 * max(a, 0) with a = max(lo - p, p - hi): the same value. (a + |a|) / 2 is exact (the scene's
 * extent is below DBL_MAX / 4, checked when fitting the root) and keeps compilers from
 * branching on the sign, a misprediction per axis at the levels where spheres straddle. */
static inline double axis_dist(double p, double lo, double hi)
{
    double a = dmax(lo - p, p - hi);
    return (a + fabs(a)) * 0.5;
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

/* Split rule (build.c, SPLITTING): a node holding n > T particles, below max_depth, is
 * split unless its children's counts sum to at least SPLIT_GAIN * (n - T). */
static inline bool worth_splitting(size_t n, size_t sum, size_t T)
{
    return (uint64_t)sum + (uint64_t)SPLIT_GAIN * T < (uint64_t)SPLIT_GAIN * n;
}

/* The slack a build gives each leaf for the updates (build.c, LEAF SLACK). */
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

/* The listed slots' particles are scattered (a cache miss each in a big set): each is asked
 * for this many slots ahead (insitu__octree_listed_root_same, insitu__octree_validate_listed). */
#define LISTED_AHEAD 16

/* Asks for particle i's centre and radius (when ps has it). */
static inline void prefetch_particle(const insitu__particle_set *ps, size_t i)
{
    if (i < ps->count) {
        __builtin_prefetch(ps->pos + 3 * i);
        __builtin_prefetch(ps->radius + i);
    }
}

/* ------------------------------------------------------------------ the build (build.c) */

/* A build works on a copy of the particles (P, relative to root_min) in its own order, orig
 * mapping that order to particle indices. With `ascending` set, orig is ascending: the lists,
 * which start as 0 .. n-1 and are split by a stable scatter, are then ascending too, and a
 * leaf's entries are orig[list[j]] as they stand. The top of a build runs on the particles in
 * Morton order (the gathers of a node's particles stay close in memory) and sorts a leaf's
 * entries; a node of at most LOCAL_MAX particles is built from a local copy of them in index
 * order (`local`, reused): one sort of its n pairs instead of one per leaf below it, whose
 * lists hold the duplicates of every sphere that straddles their cells (the leaves hold many
 * more entries than the nodes where the build goes local: docs/octree_notes.md), and every
 * later gather in the cache. */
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
    const uint32_t *init;      /* insitu__octree_build_tree's first list; NULL: 0 .. n - 1 */
    struct deferral *defer;    /* the top of a threaded build (see there), or NULL */
    size_t lists_top;          /* with defer: end of the lists used so far (none is reused) */
} builder;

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
    bool direct;               /* built in place in the final arrays (build_threads.c) */
    onode root_state;          /* direct: its root as built (links final) */
} job;

#define JOB_ROOT UINT32_MAX    /* leaf_jobs of a job's root */

typedef struct deferral {
    size_t cut;
    int threads;               /* the build's (for insitu__octree_mask_pass_threads) */
    job *jobs;
    size_t njobs, jobs_cap;
    u32vec blk_jobs;           /* per top block */
    u32vec leaf_jobs;          /* per top node; JOB_ROOT for a job's root */
} deferral;

/* SCATTER_PAD: see insitu__octree_scatter (simd_x86.c). */
#define SCATTER_PAD 16
#define ORDER_CHUNKS 16        /* pieces of the particle range a threaded pass runs in */

/* What a rebuild takes over from the tree it replaces (build_threads.c, BUILD REUSE). */
typedef struct recycled {
    onode *nodes;
    size_t node_cap;
    uint32_t *entries;
    size_t entry_cap;
    bool taken;                /* some of it became the new tree's */
} recycled;

/* Gives what rc holds to the empty arrays *nodes and *entries (grown after as usual: a
 * large block grows by mremap, nothing copied). */
static inline void recycled_take(recycled *rc, onode **nodes, size_t *node_cap, uint32_t **entries,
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

static inline void recycled_free(recycled *rc)
{
    free(rc->nodes);
    free(rc->entries);
    rc->nodes = NULL;
    rc->entries = NULL;
}

insitu_result insitu__octree_build_tree(builder *b, task start, size_t n, insitu__msg *m);
void insitu__octree_builder_free(builder *b);
void insitu__octree_compute_stats(insitu__octree *t);

/* build_threads.c */
void insitu__octree_mask_pass_threads(int threads, const prel *P, const uint32_t *list, size_t n,
                                      const double lo[3], const double mid[3], const double hi[3],
                                      uint8_t *mask, size_t cnt[8]);
uint32_t *insitu__octree_spatial_order(const insitu__particle_set *ps, const insitu__octree *t,
                                       prel *P, int threads);
insitu_result insitu__octree_build_jobs(insitu__octree *t, builder *top, deferral *d, int threads,
                                        recycled *rc, insitu__msg *m);
/* Tests (insitu__octree_set_worker_oom): every job of a build's own threads fails. */
extern _Atomic int insitu__octree_worker_oom;

/* root_box.c */
insitu_result insitu__octree_validate(const insitu__particle_set *ps, int leaf_threshold,
                                      int max_depth, bool each, insitu__octree **out,
                                      insitu__msg *m);
insitu_result insitu__octree_validate_particles(const insitu__particle_set *ps, insitu__msg *m);
insitu_result insitu__octree_validate_listed(const insitu__particle_set *ps, const uint32_t *list,
                                             size_t n, insitu__msg *m);
insitu_result insitu__octree_scan_particles(const insitu__particle_set *ps, int threads,
                                            double box[7], insitu__msg *m);
insitu_result insitu__octree_fit_root_box(const insitu__particle_set *ps, insitu__octree *t,
                                          const double *box, int threads, insitu__msg *m);
bool insitu__octree_listed_root_same(const insitu__octree *t, const insitu__particle_set *prev,
                                     const insitu__particle_set *next, const uint32_t *list,
                                     size_t n);

/* ------------------------------------------------------------------ SIMD passes (simd_x86.c) */

/* OCTREE_AVX2, OCTREE_AVX512: the compiler can build the AVX2 / AVX-512 code (GCC-style target
 * attributes, x86); whether it runs is decided at run time, in simd_x86.c. */
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
#define OCTREE_AVX2 1
#endif
#if OCTREE_AVX2 && defined(__GNUC__) && __GNUC__ >= 9 && defined(__x86_64__)
#define OCTREE_AVX512 1
#endif

/* Tests (insitu__octree_set_simd): 2, the default, the widest the CPU has; 1 AVX2 at most;
 * 0 scalar only. */
extern _Atomic int insitu__octree_simd;
/* Whether the AVX-512 code runs now (the CPU has it and insitu__octree_simd allows it). */
bool insitu__octree_use_avx512(void);
void insitu__octree_mask_pass(const prel *P, const uint32_t *list, size_t n, const double lo[3],
                              const double mid[3], const double hi[3], uint8_t *mask,
                              size_t cnt[8]);
void insitu__octree_scatter(const uint32_t *list, const uint8_t *mask, size_t n, uint32_t *dst,
                            size_t pos[8], const size_t cnt[8]);
/* Edits of a dense list above which edit_dense sorts the list rather than compare every word
 * with every edit. */
#define DENSE_SEARCH_MAX 64
bool insitu__octree_scan_edits(const uint32_t *L, size_t cnt, const uint32_t *E, size_t ne,
                               size_t kr, uint32_t *pos, uint32_t *bad, bool *found);

/* ------------------------------------------------------------------ the update (update*.c) */

typedef struct updater {
    insitu__octree *t;
    const insitu__particle_set *next;
    u32vec tmp, stack, list;
    /* A worker of the threaded dense edits (update_apply.c): it edits only lists that stay in
     * their reservation, notes its dirty leaves and entry ranges here, and sets `deferred`
     * (touching nothing) for a leaf the calling thread must edit. */
    bool par, deferred, sink_failed;
    u32vec dirty;
    insitu__word_range *ranges;
    size_t range_n, range_cap;
} updater;

/* update.c */
void insitu__octree_scratch_release(scratch *sc, size_t keep);
/* update_walks.c: step 1 of an update over the changed slots list[0 .. steps) (list
 * NULL: every slot below steps): the nodes' counts, marks and count sums, the leaves' edits
 * into rem and add. False when out of memory. */
bool insitu__octree_walk_changed(insitu__octree *t, const insitu__particle_set *prev,
                                 const insitu__particle_set *next, const uint32_t *list,
                                 size_t steps, u64vec *rem, u64vec *add,
                                 insitu__octree_delta *delta);
bool insitu__octree_make_view(const insitu__octree *t, u32vec *view);
/* One sphere's walk: through the view (WALK VIEW) when view is not NULL, else the plain one. */
bool insitu__octree_walk(const insitu__octree *t, const uint32_t *view, const double c[3],
                         double r, u32vec *inner, u64vec *leaves);
/* update_lists.c */
insitu_result insitu__octree_apply_leaf(updater *u, uint32_t node, const uint64_t *rem, size_t nr,
                                        const uint64_t *add, size_t na, insitu__msg *m);
/* update_apply.c: every leaf's edits (rem, add: sorted, leaf in the high 32 bits), on the
 * update's threads when there are many. */
insitu_result insitu__octree_apply_edits(updater *u, const u64vec *rem, const u64vec *add,
                                         insitu__msg *m);
/* update_reuse.c */
void insitu__octree_release_entries(insitu__octree *t, size_t off, size_t words);
bool insitu__octree_alloc_entries_least(insitu__octree *t, size_t least, size_t *cap,
                                        uint32_t *off);
bool insitu__octree_relocate(insitu__octree *t, uint32_t node, size_t words);
bool insitu__octree_set_leaf_list(insitu__octree *t, uint32_t node, const uint32_t *tmp, size_t n);
/* update_ranges.c */
insitu_result insitu__octree_finish_delta(insitu__octree *t, insitu__octree_delta *delta,
                                          insitu__msg *m);

#endif /* INSITU_OCTREE_OCTREE_INT_H */
