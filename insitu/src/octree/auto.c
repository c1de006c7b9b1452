/* octree/auto.c -- leaf_threshold = auto: the finest threshold whose tree fits a budget, the
 * sizes at the coarser ones read off one fine build. */
#include "octree/octree_int.h"

/* The GPU words (nodes, entries) a fresh build at threshold T2 would have, from `t`, a fresh
 * build at a threshold T <= T2. That tree is this one cut wherever T2 makes a node a leaf:
 * a node split at T2 is split at T as well (n > T2 >= T, and sum + 4 T <= sum + 4 T2 < 4 n),
 * and a node's count and its children's are functions of their cells alone. A node at depth
 * >= 1 stays a leaf at T2 when count <= T2, depth == max_depth, or the split would not pay
 * (worth_splitting), exactly insitu__octree_build_tree's tests. */
static void sizes_at(const insitu__octree *t, size_t T2, bool slack, size_t *node_words,
                     size_t *entries)
{
    uint32_t stack[8 * (MAX_DEPTH_LIMIT + 2)];
    int sp = 0;
    size_t internal = 0, ent = 0;
    stack[sp++] = 0;
    while (sp > 0) {
        const onode *nd = &t->nodes[stack[--sp]];
        bool leaf = !nd->internal;
        if (!leaf && nd->depth > 0) {
            size_t sum = 0;
            for (unsigned ch = 0; ch < 8; ++ch)
                sum += t->nodes[nd->link + ch].count;
            leaf = nd->count <= T2 || nd->depth >= t->max_depth ||
                   !worth_splitting(nd->count, sum, T2);
        }
        if (leaf) {
            ent += slack ? leaf_slack_words(nd->count) : nd->count;
            continue;
        }
        internal++;
        for (unsigned ch = 0; ch < 8; ++ch)
            stack[sp++] = nd->link + ch;
    }
    *node_words = 16 * internal;
    *entries = ent;
}

static const int auto_thresholds[] = {8, 16, 32, 64};

insitu_result insitu__octree_build_auto(const insitu__particle_set *ps, int max_depth,
                                        size_t tree_budget, int threads, unsigned flags,
                                        insitu__octree **out, size_t *tree_bytes, insitu__msg *m)
{
    const int nt = (int)(sizeof auto_thresholds / sizeof auto_thresholds[0]);
    insitu__octree *fine = NULL;
    insitu_result res = insitu__octree_build_flags(ps, auto_thresholds[0], max_depth, threads,
                                                   flags, &fine, m);
    if (res != INSITU_OK)
        return res;
    int pick = nt - 1;
    size_t bytes[sizeof auto_thresholds / sizeof auto_thresholds[0]];
    for (int i = 0; i < nt; ++i) {
        size_t nw, ew;
        sizes_at(fine, (size_t)auto_thresholds[i], false, &nw, &ew);
        bytes[i] = 4 * (nw + ew);
        if (bytes[i] <= tree_budget) {
            pick = i;
            break;
        }
    }
    /* The pick is made on the packed tree's size (the slack is the same tree with room). */
    if (tree_bytes)
        *tree_bytes = bytes[pick];
    if (pick == 0) {
        *out = fine;
        return INSITU_OK;
    }
    insitu__octree_free(&fine);
    return insitu__octree_build_flags(ps, auto_thresholds[pick], max_depth, threads, flags, out,
                                      m);
}

void insitu__octree_sizes_at(const insitu__octree *t, int leaf_threshold, size_t *node_words,
                             size_t *entry_words)
{
    size_t nw = 0, ew = 0;
    if (t && leaf_threshold >= t->leaf_threshold)
        sizes_at(t, (size_t)leaf_threshold, t->slack, &nw, &ew);
    if (node_words)
        *node_words = nw;
    if (entry_words)
        *entry_words = ew;
}
