/* octree/update.c -- the incremental update: a tree brought to the next step's particles in
 * place, equal to a fresh build of them.
 *
 * INCREMENTAL UPDATE (insitu__octree_update). A node's particle set is a function of its cell
 * alone, and the split rule a function of the counts of its cell and its 8 children's cells;
 * so the fresh build's tree is fixed by those counts, and an update that gets them right and
 * applies the rule top down wherever they changed gives exactly that tree. Steps:
 *  1. For every slot whose centre or radius changed (or that was born or died), walk the
 *     current tree with the old sphere and with the new one, by the build's own child_mask (so
 *     membership is decided bit for bit as in the build; the walk view decides the same, a
 *     node's grandchildren at once: update_walks.c). Every such slot is walked, so a step that
 *     moves every particle a little walks them all (then a rebuild is cheaper). Same leaves:
 *     only those leaves' would-be children counts can change. A leaf that the split rule looked
 *     at (count > T below max_depth) keeps that sum (csum, NODE_CSUM), and each walk adds or
 *     takes off the sphere's share of it (the popcount of its child_mask in the leaf's cell),
 *     so looking at the leaf again costs nothing, not a pass over its list; leaves whose sum
 *     changed are marked for re-evaluation. Otherwise the particle "moved": every internal node
 *     walked gets count -1 (old) / +1 (new), and each leaf gets a removal / an addition.
 *  2. Each leaf's list gets its removals and additions once, as update_lists.c's DENSE LISTS
 *     says (or, with holes on, its HOLES: the list stays sorted).
 *     A removal that is not in the list or an addition that already is (and is not also
 *     removed) fails with INSITU_ERR_INTERNAL: the caller rebuilds.
 *  3. Top down through the marked nodes: an internal node that the rule now makes a leaf
 *     becomes one holding the union of its subtree's lists (a sphere overlaps a cell iff it
 *     overlaps one of its children, exactly, since the children's bounds are the parent's
 *     halves in exact arithmetic; the union's size must equal the node's count), its blocks
 *     freed; a leaf that the rule now splits is split by insitu__octree_build_tree (build.c)
 *     from its own list.
 * The edited node slots and entry ranges are collected, sorted and merged (gaps of up to
 * NODE_RANGE_GAP / ENTRY_RANGE_GAP words uploaded rather than split) into the delta's word
 * ranges. The root box must be the one the new set fits (else no update: root_box.c); when
 * holes outnumber live entries the update declines too (a rebuild compacts).
 *
 * The steps' files: the walks update_walks.c, the list edits update_lists.c (on threads:
 * update_apply.c; their reservations: update_reuse.c), the delta's ranges update_ranges.c.
 */
#include "octree/octree_int.h"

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
void insitu__octree_scratch_release(scratch *sc, size_t keep)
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
            insitu__octree_release_entries(t, nd->link, nd->cap);   /* its list copied to tmp */
        }
        if (x != node) {
            uint8_t dirty = nd->flags & NODE_DIRTY;
            *nd = (onode){NONE, 0, 0, 0, 0, 0, 0, 0, (uint8_t)(NODE_FREE | dirty), 0};
        }
    }
    if (u->tmp.n > 1) {   /* (not qsort: docs/octree_notes.md) */
        if (!grow((void **)&u->tmp.v, &u->tmp.cap, 2 * u->tmp.n, sizeof *u->tmp.v))
            goto oom;
        insitu__sort_u32(u->tmp.v, u->tmp.v + u->tmp.n, u->tmp.n);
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
    if (!insitu__octree_set_leaf_list(t, node, u->tmp.v, n))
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
    insitu__octree_release_entries(t, nd->link, nd->cap);   /* its list copied to orig */
    nd->cap = 0;
    nd->flags &= (uint8_t)~NODE_GAPS;
    builder b = {0};
    b.t = t;
    b.P = P;
    b.orig = orig;
    b.ascending = true;        /* the children's lists in orig's order (a set: update_lists.c) */
    insitu_result res = insitu__octree_build_tree(&b, (task){node, {q[0], q[1], q[2]}, 0, n}, n, m);
    free(P);
    free(orig);
    insitu__octree_builder_free(&b);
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

/* Sorts an update's edits (leaf << 32 | slot, leaf < nodes, all distinct) ascending, into
 * a: one counting pass by leaf (a count per node in *hist), then each leaf's few edits by
 * slot. A radix sort of the whole keys takes a pass per byte that differs (3 of leaf, 3 of
 * slot at a million particles); it is kept where the edits outnumber the nodes 8 to 1, and when the
 * counts cannot be had (out of memory). tmp holds n keys. */
static void sort_edits(uint64_t *a, uint64_t *tmp, size_t n, size_t nodes, u32vec *hist)
{
    if (n < 2)
        return;
    if (n > 8 * nodes || n > UINT32_MAX ||
        !grow((void **)&hist->v, &hist->cap, nodes + 1, sizeof *hist->v)) {
        insitu__radix_sort_u64(a, tmp, n);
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
            insitu__radix_sort_u64(tmp + b, a + b, e - b);   /* (a's part as its scratch) */
        else
            insitu__insertion_sort_u64(tmp + b, e - b);
        b = e;
    }
    memcpy(a, tmp, n * sizeof *a);
}

/* The removals and the additions sorted at once, on two threads (when the update has them
 * and there are many). The pieces (insitu__run_pieces) are the two sorts, so a thread that
 * could not start leaves its sort to the other. */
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
    insitu_result res = list ? insitu__octree_validate_listed(next, list, listed, m)
                             : insitu__octree_validate_particles(next, m);
    if (res != INSITU_OK)
        return res;
    if (!list || !insitu__octree_listed_root_same(t, prev, next, list, listed)) {
        insitu__octree probe;
        memset(&probe, 0, sizeof probe);
        if ((res = insitu__octree_fit_root_box(next, &probe, NULL, 1, m)) != INSITU_OK)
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
    if (!insitu__octree_walk_changed(t, prev, next, list, steps, &rem, &add, delta))
        goto oom;
    bool two = t->threads > 1 && rem.n + add.n >= SORT_PAR_MIN;
    size_t big = two ? rem.n + add.n : rem.n > add.n ? rem.n : add.n;
    if (big > 0 && !grow((void **)&sortv.v, &sortv.cap, big, sizeof *sortv.v))
        goto oom;
    sort_tmp = sortv.v;
    if (two) {
        sort_pass sp = {{&rem, &add}, {sort_tmp, sort_tmp + rem.n}, {&sc->hist, &sc->hist2},
                        t->node_count};
        insitu__run_pieces(2, 2, sort_piece, &sp);
    } else {
        sort_edits(rem.v, sort_tmp, rem.n, t->node_count, &sc->hist);
        sort_edits(add.v, sort_tmp, add.n, t->node_count, &sc->hist);
    }
    res = insitu__octree_apply_edits(&u, &rem, &add, m);
    if (res != INSITU_OK)
        goto fail;
    t->particle_count = nnew;
    if ((res = restructure(&u, m)) != INSITU_OK)
        goto fail;
    if ((res = insitu__octree_finish_delta(t, delta, m)) != INSITU_OK)
        goto fail;
    insitu__octree_compute_stats(t);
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
    /* a step that moved most particles: its buffers not kept */
    insitu__octree_scratch_release(sc, SCRATCH_KEEP);
    return res;
}
