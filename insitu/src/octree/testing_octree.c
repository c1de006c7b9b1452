/* octree/testing_octree.c -- the octree's test hooks (testing.h, octree hooks): the
 * process-wide switches the tests set (their state lives with the code that reads it:
 * simd_x86.c, build_threads.c, parallel.c) and the functions only tests call. The library
 * never calls anything here.
 */
#include "octree/octree_int.h"
#include "testing.h"

void insitu__octree_set_simd(int level)
{
    insitu__octree_simd = level;
}

void insitu__octree_set_thread_limit(int k)
{
    insitu__set_thread_start_limit(k < 0 ? 0 : k);
}

void insitu__octree_set_worker_oom(int on)
{
    insitu__octree_worker_oom = on;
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
    if (insitu__octree_make_view(t, &view)) {
        differ = 0;
        for (size_t i = 0; i < ps->count; ++i) {
            if (!insitu__octree_walk(t, NULL, ps->pos + 3 * i, ps->radius[i], &in[0], &lv[0]) ||
                !insitu__octree_walk(t, view.v, ps->pos + 3 * i, ps->radius[i], &in[1], &lv[1])) {
                differ = -2;
                break;
            }
            differ += in[0].n != in[1].n || lv[0].n != lv[1].n ||
                      (in[0].n && memcmp(in[0].v, in[1].v, in[0].n * sizeof *in[0].v)) ||
                      (lv[0].n && memcmp(lv[0].v, lv[1].v, lv[0].n * sizeof *lv[0].v));
        }
    }
    free(view.v);
    for (int k = 0; k < 2; ++k) {
        free(in[k].v);
        free(lv[k].v);
    }
    return differ;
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
                /* a set in any order (update_lists.c): no particle twice */
                const uint32_t *list = entries + y;
                if (!grow((void **)&live, &live_cap, 2 * (size_t)val, sizeof *live)) {
                    res = insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "octree decode: out of memory");
                    break;
                }
                memcpy(live, list, val * sizeof *live);
                insitu__sort_u32(live, live + val, val);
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
