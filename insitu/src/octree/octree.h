/* octree/octree.h -- the point octree: build, incremental update, GPU encoding. Never installed.
 * The files behind it, in octree/: root_box.c (particle checks, the root box), build.c and
 * build_threads.c (the build), update.c with update_walks.c, update_lists.c, update_apply.c,
 * update_reuse.c and update_ranges.c (the incremental update), simd_x86.c (the vector passes),
 * encode.c (the GPU encoding), auto.c (leaf_threshold = auto); octree_int.h is private to
 * them, and testing_octree.c holds the hooks testing.h declares (the leaf iterators and the
 * GPU decoder the tests check trees with among them). */
#ifndef INSITU_OCTREE_OCTREE_H
#define INSITU_OCTREE_OCTREE_H

#include "scene.h"
#include "parallel.h"
#include "memory.h"

/* CPU point octree (DESIGN.md "The octree"). The root box is a cube fitted to the particles'
 * spheres, kept in double; a particle is inserted into every node its sphere overlaps;
 * nodes split until they hold at most leaf_threshold particles or reach max_depth. */
typedef struct insitu__octree insitu__octree;

typedef struct insitu__octree_stats {
    size_t nodes, internal_nodes, leaves, empty_leaves;
    size_t point_entries;      /* sum over leaves of their particle counts */
    int depth;                 /* deepest leaf */
    size_t max_leaf_count;
    /* The entry words (GPU entry buffer) and those the leaves hold reserved: the rest are
     * reservations given up and not yet taken again (update_reuse.c). */
    size_t entry_words, reserved_words;
} insitu__octree_stats;

/* GPU encoding (filled by insitu__octree_encode); the layout is documented in encode.c. */
typedef struct insitu__octree_gpu {
    uint32_t *nodes;  size_t node_words;   /* uvec2 per child slot, 8 slots per internal node */
    uint32_t *entries; size_t entry_count; /* particle indices, per-leaf lists */
    double root_min[3];                    /* root cube, double */
    double root_size;
} insitu__octree_gpu;

insitu_result insitu__octree_build(const insitu__particle_set *ps, int leaf_threshold, int max_depth,
                                   insitu__octree **out, insitu__msg *m);
/* The same build on up to `threads` threads (0: insitu__octree_auto_threads()), started and
 * joined inside the call; the tree is identical for every thread count. Fewer threads run
 * where the particles are few (about 20,000 a thread) or a thread cannot be started; out of
 * memory in a thread leaves its work to the calling thread. */
insitu_result insitu__octree_build_threads(const insitu__particle_set *ps, int leaf_threshold,
                                           int max_depth, int threads, insitu__octree **out,
                                           insitu__msg *m);
/* The same with flags: INSITU__BUILD_SLACK reserves each leaf the room of its list rewritten
 * with holes (build.c, LEAF SLACK; an eighth more entry words), so that the first update
 * after the build edits its lists in place. For a tree that will be updated. */
enum { INSITU__BUILD_SLACK = 1u };
insitu_result insitu__octree_build_flags(const insitu__particle_set *ps, int leaf_threshold,
                                         int max_depth, int threads, unsigned flags,
                                         insitu__octree **out, insitu__msg *m);
/* The same build in the memory of *old, a tree no longer wanted (build_threads.c, BUILD REUSE):
 * once the particles passed validation, *old is consumed whatever the result (its node and
 * entry arrays become the new tree's, the rest is freed; *old = NULL); particles that fail
 * validation leave it untouched. The tree is the same as insitu__octree_build_flags'. */
insitu_result insitu__octree_build_reuse(const insitu__particle_set *ps, int leaf_threshold,
                                         int max_depth, int threads, unsigned flags,
                                         insitu__octree **old, insitu__octree **out, insitu__msg *m);
/* Whether t was built in an old tree's arrays (insitu__octree_build_reuse). */
bool insitu__octree_reused(const insitu__octree *t);
void insitu__octree_free(insitu__octree **t);
/* Whether t was built with INSITU__BUILD_SLACK. */
bool insitu__octree_slack(const insitu__octree *t);
/* The threads its updates run on (its build's, at most 8). */
int insitu__octree_threads(const insitu__octree *t);
/* The room a renderer gives its node or entry buffer of `bytes` beyond them when the tree has
 * the slack (gl/particle_upload.c: growing a buffer copies it into one twice its size). Neither is
 * counted in insitu__octree_build_auto's budget. */
static inline size_t insitu__update_room(size_t bytes)
{
    return bytes / 16 + 65536;
}
/* leaf_threshold = auto: the smallest of 8, 16, 32, 64 whose tree (node and entry words,
 * 4 bytes each, the packed tree's: without the slack of INSITU__BUILD_SLACK) fits tree_budget
 * bytes, else 64. Built once at 8, the sizes at the others computed from that tree
 * (insitu__octree_sizes_at), then built again at the pick unless it is 8, on `threads`
 * (insitu__octree_build_flags, with `flags`). *tree_bytes: the picked tree's bytes. The pick
 * is insitu__octree_threshold(*out). */
insitu_result insitu__octree_build_auto(const insitu__particle_set *ps, int max_depth,
                                        size_t tree_budget, int threads, unsigned flags,
                                        insitu__octree **out, size_t *tree_bytes, insitu__msg *m);
/* What a fresh build at leaf_threshold (>= t's own; t a fresh build) would have: node words
 * and entry words (insitu__octree_gpu_sizes of that build); zeros if the threshold is below
 * t's. */
void insitu__octree_sizes_at(const insitu__octree *t, int leaf_threshold, size_t *node_words,
                             size_t *entry_words);
int insitu__octree_threshold(const insitu__octree *t);
void insitu__octree_get_stats(const insitu__octree *t, insitu__octree_stats *s);
void insitu__octree_root(const insitu__octree *t, double min[3], double *size);
insitu_result insitu__octree_encode(const insitu__octree *t, insitu__octree_gpu *gpu, insitu__msg *m);
/* The checks of insitu__octree_encode alone (32-bit slot indices and offsets, leaf counts
 * below 2^30): a tree that passes can be uploaded from insitu__octree_encode_nodes and
 * insitu__octree_entries without a copy of its entries. */
insitu_result insitu__octree_check_encodable(const insitu__octree *t, insitu__msg *m);
void insitu__octree_gpu_free(insitu__octree_gpu *gpu);

/* ------------------------------------------------------------------ incremental update */

/* A range of 32-bit words in one of the GPU buffers. */
typedef struct insitu__word_range {
    size_t first, count;
} insitu__word_range;

/* What one insitu__octree_update did. The ranges are owned by the tree and valid until its
 * next update, rebuild or free. */
typedef struct insitu__octree_delta {
    bool updated;              /* false: the tree was left as it was and must be rebuilt */
    const char *reason;        /* why not updated (static text), or NULL */
    size_t changed;            /* particles whose centre or radius changed, born or died */
    size_t moved;              /* of those, the ones whose set of overlapped leaves changed */
    size_t node_words, entry_words;  /* sizes of the GPU encoding after the update */
    const insitu__word_range *node_ranges;   /* words of the node buffer that changed */
    size_t node_range_count;
    const insitu__word_range *entry_ranges;  /* words of the entry buffer that changed */
    size_t entry_range_count;
} insitu__octree_delta;

/* Brings t, built from (or last updated to) `prev`, to `next`, in place. Particle i of next
 * is particle i of prev for i < min(prev->count, next->count); particles of prev beyond
 * next->count died, particles of next beyond prev->count are born (callers that match by id
 * put the particles in that order first). Afterwards t has exactly the leaves, holding exactly
 * the particle sets, of insitu__octree_build(next, ...) with the tree's own leaf_threshold and
 * max_depth; only the node slots and entry lists that differ are rewritten, and *delta lists
 * them as word ranges of the GPU encoding (insitu__octree_encode_nodes, insitu__octree_entries).
 * The root box is a function of the particle set (root_box.c); when the box of next differs
 * from the tree's, or the entry buffer holds more holes than entries, t is left untouched and
 * delta->updated is false: rebuild. On an error (bad input, out of memory, or a failed
 * consistency check: INSITU_ERR_INTERNAL) t is unusable: free it and rebuild. */
insitu_result insitu__octree_update(insitu__octree *t, const insitu__particle_set *prev,
                                    const insitu__particle_set *next, insitu__octree_delta *delta,
                                    insitu__msg *m);
/* insitu__octree_update given the slots whose centre or radius may differ between prev and
 * next (ascending, births and deaths included); every other slot below both counts must be
 * the same in both (then it is not looked at, nor validated again). list NULL: all. */
insitu_result insitu__octree_update_listed(insitu__octree *t, const insitu__particle_set *prev,
                                           const insitu__particle_set *next, const uint32_t *list,
                                           size_t listed, insitu__octree_delta *delta,
                                           insitu__msg *m);
/* on: later updates edit leaf lists with holes (update_lists.c, HOLES: lists stay sorted, an
 * addition moves a few words, the shader reads the holes); off (a build's default): they keep
 * lists dense, as sets in any order (a word an edit; DENSE LISTS). Either gives the same
 * leaves and particle sets. */
void insitu__octree_set_holes(insitu__octree *t, bool on);
/* Closes up the holes between the leaves' reservations (update_reuse.c, COMPACTION): the same
 * leaves, lists and reservations at new offsets, so the GPU node and entry words all change.
 * False, the tree untouched, when out of memory. */
bool insitu__octree_compact(insitu__octree *t);
/* Writes `count` words of the GPU node encoding starting at word `first` (as
 * insitu__octree_encode would) into out. The range must lie inside the node words. */
void insitu__octree_encode_nodes(const insitu__octree *t, size_t first, size_t count, uint32_t *out);
/* The entry words of the GPU encoding (the tree's own array, holes included) and their count. */
const uint32_t *insitu__octree_entries(const insitu__octree *t, size_t *count);
/* Node words and entry words of the GPU encoding. */
void insitu__octree_gpu_sizes(const insitu__octree *t, size_t *node_words, size_t *entry_words);

#endif /* INSITU_OCTREE_OCTREE_H */
