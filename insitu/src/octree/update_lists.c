/* octree/update_lists.c -- step 2 of an update: a leaf's list gets its removals and additions.
 *
 * DENSE LISTS (insitu__octree_set_holes off, a build's default). The shader renders a leaf's
 * list the same in any order, bit for bit (raycast_frag.glsl, ORDER-FREE LISTS), so a list is a
 * set and an edit writes one word: an addition takes a removed particle's word, a removal left
 * over takes the list's last word (one not removed), the additions left over go after the list
 * (edit_dense). Places are found by one pass over the list comparing each word with all the
 * leaf's edits at once (insitu__octree_scan_edits, simd_x86.c), which also checks that a
 * removal is there and an addition is not; a leaf with more than DENSE_SEARCH_MAX edits finds
 * them through a sorted copy of its list, and one with edits for an eighth of its list or more
 * has the list sorted, merged with them and written whole instead. A list that outgrows its
 * reservation moves with 25% room to grow (insitu__octree_relocate, update_reuse.c), leaving a
 * hole, and is written whole. So an update uploads a few words a moved particle, where sorted
 * lists would upload the words from the first edit on (docs/octree_notes.md). The pass costs
 * the list's length, not the edits' count: where most leaves get an edit or two, it reads every
 * list once a step.
 *
 * HOLES (insitu__octree_set_holes on). A list the update edits gets holes: a hole is a word
 * holding the slot it keeps the order for (a removed particle's, or its left neighbour's) with
 * ENTRY_GAP (the top bit) set, so slot values, flag cleared, never decrease along the list and
 * a binary search finds places. A removal sets the flag (one word); an addition takes the hole
 * at its place, or moves the words between its place and the nearest hole (at most SHIFT_MAX,
 * the room after the list counting as one) by one. A list without holes (a build's), one with
 * no hole near enough, one with edits for more than an eighth of its particles (then the edits
 * cost more than the rewrite), or one left with more holes than a quarter of its particles is
 * rewritten with a hole after every GAP_EVERY particles (in place if it fits its reservation,
 * else at the end of the entries with 25% room to grow, leaving a hole; a dense list, in any
 * order, sorted first). Its last word is always a particle. A list with holes has one more word
 * first, its word count ("span"); it is a type-3 slot (encode.c). Slots must be below 2^31
 * (else the update declines). The shader goes through holes without counting them against its
 * loop budget, so a ray's passes end where they would on the fresh build's tree and frames stay
 * equal bit for bit; the holes' quarter is the room that budget leaves (gl/raycast.c).
 */
#include "octree/octree_int.h"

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

/* What a worker of the threaded edits cannot do (update_apply.c) it leaves to the calling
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
 * iteration budget (gl/raycast.c) leaves that quarter spare. */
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

/* Leaf `node`'s list rewritten with holes (GAP_EVERY) from list[0 .. n), n >= 1: in place when
 * it fits its reservation, else in a new one with room to grow (the old one becomes a hole). A
 * reservation too small for a hole every GAP_EVERY but with room for the list and one hole or
 * more (a fresh build's, build.c's LEAF SLACK, after its list grew) takes the list with as many
 * holes as it holds, evenly apart. The whole list is one entry range. */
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
            if (!insitu__octree_relocate(t, node, words))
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

/* A dense list's edits (lists without holes: DENSE LISTS above): the removals R and
 * additions A (ascending, none in both). The list is a set (the shader's ORDER-FREE LISTS):
 * an addition takes a removed particle's word, a removal left over takes the list's last word
 * (one not removed), the additions left over go after the list. So each edit writes one word
 * (an entry range), in place while the list fits its reservation; else the list moves to a new
 * one with room to grow (insitu__octree_relocate), written whole. A list with holes (made
 * while holes were on) is rewritten dense. */
static insitu_result edit_dense(updater *u, uint32_t node, const uint32_t *R, size_t kr,
                                const uint32_t *A, size_t ka, insitu__msg *m)
{
    insitu__octree *t = u->t;
    onode *nd = &t->nodes[node];
    size_t cnt = nd->count, newn = cnt - kr + ka, ne = kr + ka;
    /* a worker leaves what is not an edit in place to the calling thread (update_apply.c) */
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
        if (!insitu__octree_set_leaf_list(t, node, out, n))
            return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "octree update: out of memory");
        return INSITU_OK;
    }
    /* Each removal's place in the list (it must be there); an addition must not be. Up to
     * DENSE_SEARCH_MAX edits: one pass comparing each word with them all
     * (insitu__octree_scan_edits); more, through a sorted copy of the list; for an eighth of
     * the list or more it is rewritten. */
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
        wrong = !insitu__octree_scan_edits(L, cnt, E, ne, kr, pos, &bad, &found);
        if (!wrong && kr > 1)
            insitu__insertion_sort_u32(pos, kr);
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
        insitu__sort_pairs(pr, pr + cnt, cnt);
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
            insitu__sort_u32(pos, u->list.v + kr, kr);   /* room: 2 (cnt + ne) + 1 words */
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
            insitu__sort_u32(now, tmp, cnt);
        size_t n = merge_edits(now, cnt, R, kr, A, ka, out, &bad, &found);
        if (n == SIZE_MAX) {
            return u_defer(u, disagree(node, bad, found, m));
        }
        bool moved = n > nd->cap;
        if (moved) {
            if (!insitu__octree_relocate(t, node, n))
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
        if (!insitu__octree_relocate(t, node, newn))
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
 * a slot in both stays). With holes off, edit_dense. A list with holes is edited in place: a
 * removal becomes a hole, an addition goes into the hole next to its place or moves the few
 * words up to the nearest one (HOLES above); each changed word is an entry range. A list
 * without holes (from a build), one with no hole near enough, or one left with too many is
 * rewritten with holes. */
insitu_result insitu__octree_apply_leaf(updater *u, uint32_t node, const uint64_t *rem, size_t nr,
                                        const uint64_t *add, size_t na, insitu__msg *m)
{
    insitu__octree *t = u->t;
    onode *nd = &t->nodes[node];
    size_t cnt = nd->count;
    bool wrong = nd->internal || nr > cnt,
         room = grow((void **)&u->tmp.v, &u->tmp.cap, nr + na + 1, sizeof *u->tmp.v);
    if (u->par && (wrong || !room)) {
        u->deferred = true;   /* (update_apply.c) */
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
        u->deferred = true;   /* a rewrite would move it (update_apply.c) */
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
        insitu__sort_u32(now, out, have);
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
