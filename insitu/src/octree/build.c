/* octree/build.c -- the build: a tree from a particle set, on one thread or, its top, before
 * build_threads.c shares out the rest; the tree's getters and its free.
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
 *     count <= T,  or  depth == max_depth,
 *     or  sum(its would-be children's counts) >= 4 (count - T).
 * Coincident particles whose sphere is small against the box still go down to max_depth
 * (they fall into one child per level) and stop there.
 *
 * LEAF SLACK. A fresh build packs its lists end to end, so the first update after it found
 * no room in any list it edited: each moved to the end of the entries (a copy of most of them,
 * the entries and their GPU buffer grown, their new pages faulted in), and that first update
 * cost several rebuilds (docs/octree_notes.md). The automatic choice (points/policy.c) measured
 * that cost, rebuilt from then on and re-measured the same cost at every probe. A build for a
 * renderer that updates (INSITU__BUILD_SLACK) reserves each leaf of n particles
 * n + 2 + n / GAP_EVERY words, zeros after the list: the list rewritten with holes (a header
 * word and a hole every GAP_EVERY, update_lists.c's HOLES) with one more particle, or dense
 * with 2 + n / 8 more, fits in place; a list that grew past that keeps fewer holes
 * (lay_out_gapped, update_lists.c). An eighth more entry words, beyond what the auto
 * threshold's budget counts (the packed tree: insitu__octree_build_auto, auto.c).
 */
#include "octree/octree_int.h"

#define MAX_BUILD_THREADS INSITU__MAX_THREADS
#define MIN_PER_THREAD 20000   /* particles per extra thread, below which it costs more */

void insitu__octree_builder_free(builder *b)
{
    free(b->lists);
    free(b->mask);
    free(b->tmp);
    free(b->lp);
    free(b->lid);
    free(b->pairs);
    if (b->local) {
        insitu__octree_builder_free(b->local);
        free(b->local);
    }
}

/* Writes the particle indices orig[list[j]] of a leaf's n entries to e, ascending (they are
 * distinct): insertion sort for short lists, else a least significant digit radix sort
 * (8-bit digits, as many as the largest index needs; a digit all n share is skipped), whose
 * first pass reads orig[list[j]] itself and which alternates between e and tmp[0 .. n) so
 * that the last pass lands in e. The lists come out of the build in spatial order,
 * unrelated to the index order (a quicksort here was slow: docs/octree_notes.md). */
static void sort_entries(uint32_t *e, uint32_t *tmp, const uint32_t *orig, const uint32_t *list,
                         size_t n)
{
    if (n <= 48) {
        for (size_t j = 0; j < n; ++j)
            e[j] = orig[list[j]];
        insitu__insertion_sort_u32(e, n);
        return;
    }
    /* (the bytes that are the same everywhere left out, as in insitu__sort_pairs) */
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

static insitu_result make_leaf(builder *b, uint32_t node, const uint32_t *list, size_t n,
                               insitu__msg *m)
{
    insitu__octree *t = b->t;
    size_t cap = leaf_reserve(t, n);
    uint32_t off;
    if (t->tracking && n > 0) {
        /* an update's split: a reservation another list gave up first (update_reuse.c) */
        if (!insitu__octree_alloc_entries_least(t, n + 2 + n / 32, &cap, &off))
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

/* Builds the subtree of task tk (b->P[list[j]], not ascending) from a local copy of its
 * particles in index order (see builder, octree_int.h). */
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
    insitu__sort_pairs(a, a + LOCAL_MAX, n);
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
    return insitu__octree_build_tree(lb, lt, n, m);
oom:
    return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                        "octree build: out of memory for a node of %zu particles", n);
}

/* Builds the subtree of task `start` from b->P[0 .. n) (the particles in the task's cell). */
insitu_result insitu__octree_build_tree(builder *b, task start, size_t n, insitu__msg *m)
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
            insitu__octree_mask_pass_threads(b->defer->threads, b->P, list, tk.count, lo, mid, hi,
                                             mask, cnt);
        else
            insitu__octree_mask_pass(b->P, list, tk.count, lo, mid, hi, mask, cnt);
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
         * past its end (insitu__octree_scatter, simd_x86.c), and the list one as much room to
         * be read past its end. */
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
        insitu__octree_scatter(list, mask, tk.count, b->lists, pos, cnt);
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

void insitu__octree_compute_stats(insitu__octree *t)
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
    insitu_result res = insitu__octree_validate(ps, leaf_threshold, max_depth, false, out, m);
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
        res = insitu__octree_scan_particles(ps, threads, box, m);
    else
        res = insitu__octree_validate_particles(ps, m);
    if (res != INSITU_OK)
        return res;
    recycled rc = {0};
    if (old && *old) {         /* BUILD REUSE (build_threads.c): its arrays, the rest freed */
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
    t->holes = false;          /* dense lists (update_lists.c); holes: insitu__octree_set_holes */
    t->slack = (flags & INSITU__BUILD_SLACK) != 0;
    t->threads = walk_threads;
    t->max_depth = max_depth;
    t->particle_count = n;
    res = insitu__octree_fit_root_box(ps, t, threads > 1 ? box : NULL, threads, m);
    if (res != INSITU_OK)
        goto fail;

    /* The entries: clustered scenes put 5 to 20 entries per particle, and growing by realloc
     * copied them. So reserve ENTRY_RESERVE per particle (address
     * space: only the pages written are backed), falling back to 2 per particle when that is
     * refused, and give back what is left over at the end. A threaded build's top makes few
     * entries (its workers reserve theirs). */
    if (threads == 1)          /* a threaded build's final arrays are insitu__octree_build_jobs' */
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
    if (n > 0 && !(P = insitu__big_malloc(n * sizeof *P)))
        goto oom;
    if (n > LOCAL_MAX) {
        if (!(orig = insitu__octree_spatial_order(ps, t, P, threads))) {
            free(P);
            goto oom;
        }
    } else if (n > 0) {
        /* Small enough to be built in index order from the start (builder, octree_int.h). */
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
    res = insitu__octree_build_tree(&b, (task){0, {0, 0, 0}, 0, n}, n, m);
    b.defer = NULL;
    if (res == INSITU_OK && threads > 1)
        res = insitu__octree_build_jobs(t, &b, &d, threads, &rc, m);
    free(P);
    free(orig);
    insitu__octree_builder_free(&b);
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
    insitu__octree_compute_stats(t);
    t->reused = rc.taken;
    recycled_free(&rc);
    *out = t;
    return INSITU_OK;
oom:
    insitu__octree_builder_free(&b);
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
    insitu__octree_scratch_release(&(*t)->sc, 0);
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

int insitu__octree_threads(const insitu__octree *t)
{
    return t->threads;
}

int insitu__octree_threshold(const insitu__octree *t)
{
    return t ? t->leaf_threshold : 0;
}

bool insitu__octree_slack(const insitu__octree *t)
{
    return t && t->slack;
}
