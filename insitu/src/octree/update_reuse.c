/* octree/update_reuse.c -- where an update's lists go in the entries: reservations given up
 * and taken again, and the compaction that closes up what is left between them.
 *
 * REUSE. A list that outgrows its reservation moves (insitu__octree_relocate), and a leaf that
 * splits or merges away leaves its own; those words were holes for good, new reservations were
 * appended at the end of the entries, so the entries and their GPU buffer kept growing (the GPU
 * buffer regrown, a copy twice its size, every few steps: docs/octree_notes.md) until the
 * update refused ("more holes than entries") and a rebuild compacted them. Now a reservation
 * given up goes to a free list by size class (floor(log2 words)), and a new one (a moved list,
 * a split's children) is cut from the smallest class whose every piece fits, or taken from a
 * piece that holds at least what the list needs now (`least`), else appended. A piece less than
 * half again as big as asked is taken whole (the list gets the room) rather than cut into a
 * scrap; pieces under FREE_MIN words stay holes. Neighbouring pieces are not joined, so scraps
 * too small for what is asked still pile up, slowly (test octree_update.reuse_bounds_growth
 * bounds them).
 *
 * COMPACTION. REUSE takes given-up reservations again, but scraps pile up: after enough updates
 * the entries outgrow their GPU buffer's room (a sixteenth) and the buffer is regrown (a copy
 * twice its size, the new pages faulted in), and later their own array's quarter (realloc):
 * docs/octree_notes.md. The reservations themselves grow too (a list that moves gets a quarter
 * more), so compacting alone left the entries over that room again some updates later.
 * insitu__octree_compact slides every leaf's reservation down over the holes before it, in the
 * order they lie (so each moves to a lower offset, in place: no second array), cut back to what
 * a build would reserve for its list now (build.c's LEAF SLACK; never under what the list
 * takes, a list with holes its header and span), and forgets the free pieces. The leaves and
 * their lists (word for word, in their order) stay; the links change, so the caller uploads the
 * nodes and entries whole. Returns false, the tree untouched, when out of memory (for the
 * leaves' order). */
#include "octree/octree_int.h"

#define FREE_MIN 4

static inline unsigned size_class(size_t words)
{
    return 63u - (unsigned)__builtin_clzll((unsigned long long)words);
}

void insitu__octree_release_entries(insitu__octree *t, size_t off, size_t words)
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
        insitu__octree_release_entries(t, o + want, w - want);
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
bool insitu__octree_alloc_entries_least(insitu__octree *t, size_t least, size_t *cap, uint32_t *off)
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
bool insitu__octree_relocate(insitu__octree *t, uint32_t node, size_t words)
{
    size_t cap = words + words / 4 + 4;
    uint32_t off;
    /* never the node's own (given up after) */
    if (!insitu__octree_alloc_entries_least(t, words + words / 16 + 2, &cap, &off))
        return false;
    onode *nd = &t->nodes[node];
    if (!nd->internal) {
        t->entry_live -= nd->cap;
        insitu__octree_release_entries(t, nd->link, nd->cap);
    }
    nd->link = off;
    nd->cap = (uint32_t)cap;
    return true;
}

/* Gives leaf `node` (an internal node being collapsed, or a leaf) the list tmp[0 .. n) without
 * holes: in place when it fits its reservation, else in a new one with room to grow (the old
 * one becomes a hole). */
bool insitu__octree_set_leaf_list(insitu__octree *t, uint32_t node, const uint32_t *tmp, size_t n)
{
    onode *nd = &t->nodes[node];
    bool moved = false;
    if (n > nd->cap || nd->internal) {
        moved = true;
        if (!insitu__octree_relocate(t, node, n))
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
    insitu__radix_sort_u64(key, key + leaves, leaves);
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
