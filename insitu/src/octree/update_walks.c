/* octree/update_walks.c -- step 1 of an update: each changed particle's old and new sphere
 * walked down the tree, on the tree's threads.
 *
 * WALKS. An update walks each changed particle's old and new sphere down the tree (the
 * leaves it overlapped and overlaps, and the inner nodes on the way): most of its time when
 * few particles moved. The walks only read the tree, so the changed slots go in chunks of
 * WALK_CHUNK, each shared out between the build's threads (insitu__octree_build_threads; at least
 * WALK_PER_THREAD slots a thread) in pieces taken from a shared counter (a thread that could
 * not be started leaves its pieces to the others), every thread writing a record of each
 * particle it walked; the records are then applied on the calling thread (the nodes' counts
 * and marks, the leaves' edits). Each record applies the same whatever thread made it and in
 * whatever order (counts and sums add; the edits are sorted after), so the tree is the same
 * for any count.
 * A record: slot | same leaves << 32 | has old << 33 | has new << 34, then the counts of old
 * inner nodes and old leaves, then of new ones (32 bits each, one word per pair), then those
 * nodes and leaves (an old walk's, then a new one's; no inner nodes when the leaves are the
 * same). (What the threads gain: docs/octree_notes.md.)
 *
 * WALK VIEW. walk_particle's time is not its arithmetic alone: a child_mask for each inner
 * node and another for each leaf that keeps a count sum (nearly all of them), and a branch on
 * each of a node's 8 children. Where the CPU has AVX-512, walk_view computes, at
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
 * (link << 2 | CSUM << 1 | internal: a seventh of the nodes' bytes), and its children go to
 * the stack or the leaves without a branch on which. Its leaves and inner nodes, and their
 * order, are walk_particle's (test: octree_update.walk_view_same). (What it gains:
 * docs/octree_notes.md.) */
#include "octree/octree_int.h"

#if OCTREE_AVX512
#include <immintrin.h>
#endif
#include <float.h>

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

#if OCTREE_AVX512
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
bool insitu__octree_make_view(const insitu__octree *t, u32vec *view)
{
#if WALK_VIEW
    if (!insitu__octree_use_avx512() || t->node_count >= (UINT32_C(1) << 30) ||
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

#define WALK_CHUNK 16384
#define WALK_PER_THREAD 512
#define WALK_PIECE 128         /* slots a thread takes at a time (fewer threads may start) */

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

/* A thread of insitu__run_parallel: pieces of WALK_PIECE slots, taken from a shared counter (so the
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

/* Step 1 of an update over the changed slots, in chunks of WALK_CHUNK shared out between the
 * tree's threads (WALKS above). False when out of memory. */
bool insitu__octree_walk_changed(insitu__octree *t, const insitu__particle_set *prev,
                                 const insitu__particle_set *next, const uint32_t *list,
                                 size_t steps, u64vec *rem, u64vec *add,
                                 insitu__octree_delta *delta)
{
    scratch *sc = &t->sc;
    walk_pass wp = {t, prev, next, list, insitu__octree_make_view(t, &sc->view) ? sc->view.v : NULL,
                    prev->count, next->count, 0, 0, 0, sc->w};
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
        (void)insitu__run_parallel(threads, walk_slice, &wp);
        for (int id = 0; id < threads; ++id)
            if (sc->w[id].oom)
                return false;
        for (int id = 0; id < threads; ++id)
            if (!replay_walks(t, &sc->w[id].rec, rem, add, delta))
                return false;
    }
    return true;
}

bool insitu__octree_walk(const insitu__octree *t, const uint32_t *view, const double c[3],
                         double r, u32vec *inner, u64vec *leaves)
{
#if WALK_VIEW
    if (view)
        return walk_view(t, view, c, r, inner, leaves);
#endif
    (void)view;
    return walk_particle(t, c, r, inner, leaves);
}
