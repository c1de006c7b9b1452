/* octree/build_threads.c -- the threaded build: the top of the tree on the calling thread
 * (build.c), the subtrees below it as jobs on the build's threads, their output put where the
 * sequential build would have put it, so the tree is the same for any number of threads; and
 * the passes over all the particles in pieces.
 *
 * BUILD REUSE. A rebuild's tree replaces the renderer's old one at once, and each build backed
 * fresh pages for its final nodes and entries while the old tree's, as large, were freed a
 * moment after: the kernel zeroing them (2 MiB a fault, insitu__big_malloc) was a large part
 * of a rebuild (docs/octree_notes.md). insitu__octree_build_reuse (build.c) builds into the
 * old tree's two arrays instead, their pages already backed. It holds no more memory than a
 * build beside the old tree did (less at the peak: the old tree's other arrays go first), and
 * it takes them only once the particles passed validation.
 */
#include "octree/octree_int.h"

/* A threaded build's top (the nodes above its jobs, built on the calling thread) passes over a
 * big node's list in pieces on the build's threads: that top is serial, and the mask passes are
 * most of it (the scatters and the first touch of the lists' pages stay serial). The masks are
 * the same whoever computes them, and the counts are summed piece by piece, so the tree is too.
 * Out of memory: the serial pass. */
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
    insitu__octree_mask_pass(j->P, j->list + j0, j1 - j0, j->lo, j->mid, j->hi, j->mask + j0,
                             j->cnt[k]);
}

void insitu__octree_mask_pass_threads(int threads, const prel *P, const uint32_t *list, size_t n,
                                      const double lo[3], const double mid[3], const double hi[3],
                                      uint8_t *mask, size_t cnt[8])
{
    size_t pieces = (n + PAR_MASK_PIECE - 1) / PAR_MASK_PIECE;
    size_t (*pc)[8] = threads > 1 && n >= PAR_MASK_MIN ? calloc(pieces, sizeof *pc) : NULL;
    if (!pc) {
        insitu__octree_mask_pass(P, list, n, lo, mid, hi, mask, cnt);
        return;
    }
    mask_job j = {P, list, n, lo, mid, hi, mask, pc};
    insitu__run_pieces(threads, pieces, mask_piece, &j);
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
 * the particles in that order (which was slow: docs/octree_notes.md). With threads, the
 * particle range is cut in pieces, counted and scattered on every thread, a cell's run
 * holding its particles piece by piece: in index order, as one pass would. Fills P in that
 * order and returns order -> particle index (malloc'd), or NULL when out of memory. */
uint32_t *insitu__octree_spatial_order(const insitu__particle_set *ps, const insitu__octree *t,
                                       prel *P, int threads)
{
    enum { CELLS = 1 << (3 * ORDER_BITS) };
    size_t n = ps->count;
    order_pass o = {0};
    o.ps = ps;
    o.t = t;
    o.P = P;
    o.pieces = threads > 1 ? ORDER_CHUNKS : 1;
    o.key = insitu__big_malloc(n * sizeof *o.key);
    o.idx = insitu__big_malloc(n * sizeof *o.idx);
    o.hist = calloc(o.pieces * CELLS, sizeof *o.hist);
    if (!o.key || !o.idx || !o.hist) {
        free(o.key); free(o.idx); free(o.hist);
        return NULL;
    }
    insitu__run_pieces(threads, o.pieces, order_fn, &o);
    size_t sum = 0;
    for (size_t c = 0; c < CELLS; ++c)
        for (size_t k = 0; k < o.pieces; ++k) {
            size_t h = o.hist[k * CELLS + c];
            o.hist[k * CELLS + c] = sum;
            sum += h;
        }
    o.stage = 1;
    insitu__run_pieces(threads, o.pieces, order_fn, &o);
    free(o.key);
    free(o.hist);
    return o.idx;
}

/* Tests (insitu__octree_set_worker_oom): every job a started thread takes fails as out of
 * memory (after building half). */
_Atomic int insitu__octree_worker_oom = 0;

/* One worker of a threaded build: the subtrees it built, one after another, in its arena (a
 * tree of its own: a job's root, then its blocks; its entries). */
typedef struct worker {
    insitu__octree arena;
    builder b;
    bool failed;               /* a job failed here (out of memory): it takes no more */
    insitu__msg m;
} worker;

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
    insitu__octree_builder_free(&w->b);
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
    insitu_result res = insitu__octree_build_tree(&w->b, s, s.count, &w->m);
    w->b.init = NULL;
    /* (tests: its output left in the arena, unused) */
    if (res == INSITU_OK && id != 0 && insitu__octree_worker_oom)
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
 * insitu__octree_build_jobs). It stops at the first job another thread took, or that failed. */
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
        insitu_result res = insitu__octree_build_tree(&w->b, s, s.count, &pb->dm);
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
insitu_result insitu__octree_build_jobs(insitu__octree *t, builder *top, deferral *d, int threads,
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
    insitu__run_parallel(threads, jobs_fn, &pb);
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
    insitu__run_pieces(threads, J, place_fn, &pb);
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
