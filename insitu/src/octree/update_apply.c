/* octree/update_apply.c -- every leaf's edits of an update, in leaf order or on threads.
 *
 * APPLY THREADS. An edit that keeps a list in its reservation touches nothing but the leaf's
 * node and list, so the leaves' edits run in pieces on the update's threads (t->threads, as
 * the walks), each worker with its own scratch and its own notes of dirty leaves and entry
 * ranges, added to the tree's after. A leaf whose list must move (a dense list that outgrows
 * its reservation; one with holes whose rewrite would not fit: gapped_fits), and a dense one
 * a worker finds wrong (an edit the list disagrees with, out of memory) are left untouched
 * and edited afterwards on the calling thread, in leaf order, as apply_serial would: moves
 * are the only edits that allocate, and their order alone decides where lists go, so the
 * tree is the same for any number of threads. A list with holes is edited as it goes, so an
 * edit of one that fails fails the update (the first such leaf's message), as on one thread.
 * (The edits are a large part of an update: docs/octree_notes.md.) */
#include "octree/octree_int.h"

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
    /* The leaves' lists are scattered over the entries, and each edit's binary search in a list
     * not in the cache was a chain of misses: while a leaf is edited, the next one's list is
     * fetched (all of it, up to 4 KiB) and the one after's node. */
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
        res = insitu__octree_apply_leaf(u, leaf, rem->v + i, i2 - i, add->v + j, j2 - j, m);
        if (res != INSITU_OK)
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
            insitu_result r = insitu__octree_apply_leaf(u, edit_leaf(ap->rem, i, ap->add, j),
                                                        ap->rem->v + i, i2 - i, ap->add->v + j,
                                                        j2 - j, &m);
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
     * (a build lays lists out depth first, and numbers nodes 8 siblings at a time). */
    for (size_t k = 0; k < groups; ++k)
        keys[k] = (uint64_t)t->nodes[edit_leaf(rem, gi[k], add, gj[k])].link << 32 | k;
    insitu__radix_sort_u64(keys, keys + groups, groups);
    for (size_t k = 0; k < groups; ++k)
        order[k] = (uint32_t)keys[k];
    free(keys);
    for (int k = 0; k < threads; ++k)
        w[k] = (updater){.t = t, .next = u->next, .par = true};
    apply_pass ap = {rem, add, gi, gj, order, groups, deferred, w, {{0}}, 0};
    for (int k = 0; k < WALK_THREADS; ++k)
        ap.fail[k].group = SIZE_MAX;
    (void)insitu__run_parallel(threads, apply_slice, &ap);   /* those started do every piece */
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
            res = insitu__octree_apply_leaf(u, edit_leaf(rem, gi[g], add, gj[g]), rem->v + gi[g],
                                            gi[g + 1] - gi[g], add->v + gj[g], gj[g + 1] - gj[g],
                                            m);
    free(gi);
    free(gj);
    free(deferred);
    free(order);
    return res;
}

insitu_result insitu__octree_apply_edits(updater *u, const u64vec *rem, const u64vec *add,
                                         insitu__msg *m)
{
    return rem->n + add->n >= APPLY_PAR_MIN ? apply_threads(u, rem, add, m)
                                            : apply_serial(u, rem, add, m);
}
