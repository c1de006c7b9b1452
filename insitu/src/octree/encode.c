/* octree/encode.c -- the tree as the fragment shader reads it.
 *
 * GPU ENCODING (insitu__octree_encode; the fragment shader reads exactly this):
 *   nodes:   uint32 pairs, one "slot" (a GLSL uvec2) each; node_words = 2 * slots.
 *            Internal node n owns slots [8n, 8n + 8); the root is internal node 0. Child
 *            slot c = xbit | (ybit << 1) | (zbit << 2), a bit being 1 for the upper half of
 *            its parent on that axis.
 *            slot.x & 3  = type: 0 empty leaf (no particles, not refined),
 *                                1 leaf with particles, 2 internal node,
 *                                3 leaf with particles whose list has holes
 *                                  (update_lists.c, HOLES).
 *            slot.x >> 2 = types 1, 3: the leaf's particle count (>= 1, < 2^30); else 0.
 *            slot.y      = type 2: the child node index n' (its slots are 8n' .. 8n' + 7);
 *                          type 1: offset into entries of the leaf's first particle index;
 *                          type 3: offset of its word count w (count <= w < 2^30), the w
 *                          words of its list after it (holes: the top bit set);
 *                          type 0: 0.
 *   entries: uint32 particle indices into the particle arrays, each leaf's list contiguous, no
 *            particle twice, in any order (a fresh build's ascending; a list with holes
 *            ascending, holes aside). A fresh build has no holes. entry_count = the
 *            point entries of a fresh build; after updates it also counts the holes (words no
 *            slot refers to, and the holes in lists).
 *   A slot's box: depth l and integer coordinates q (0 .. 2^l - 1 per axis) found on the way
 *   down; box = root_min + [q, q + 1] * root_size * 2^-l. Byte sizes: node_words * 4 and
 *   entry_count * 4.
 */
#include "octree/octree_int.h"

#define GPU_COUNT_LIMIT (UINT32_C(1) << 30)

static void encode_node(const onode *nd, uint32_t s[2])
{
    if (nd->internal) {
        s[0] = 2u;
        s[1] = (nd->link - 1u) / 8u;
    } else if (nd->count > 0) {
        s[0] = (leaf_gapped(nd) ? 3u : 1u) | (nd->count << 2);
        s[1] = nd->link;
    } else {
        s[0] = 0u;
        s[1] = 0u;
    }
}

void insitu__octree_encode_nodes(const insitu__octree *t, size_t first, size_t count, uint32_t *out)
{
    for (size_t w = first; w < first + count; ++w) {
        uint32_t s[2];
        encode_node(&t->nodes[w / 2 + 1], s);
        out[w - first] = s[w % 2];
    }
}

const uint32_t *insitu__octree_entries(const insitu__octree *t, size_t *count)
{
    if (count)
        *count = t ? t->entry_count : 0;
    return t ? t->entries : NULL;
}

void insitu__octree_gpu_sizes(const insitu__octree *t, size_t *node_words, size_t *entry_words)
{
    if (node_words)
        *node_words = t ? 2 * (t->node_count - 1) : 0;
    if (entry_words)
        *entry_words = t ? t->entry_count : 0;
}

insitu_result insitu__octree_check_encodable(const insitu__octree *t, insitu__msg *m)
{
    if (!t)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "octree encode: tree is NULL");
    size_t slots = t->node_count - 1;   /* every node but the root has a slot */
    if (slots / 8 > (size_t)1 << 29)
        return insitu__fail(m, INSITU_ERR_OVERFLOW,
                            "octree encode: %zu internal nodes: slot indices exceed 32 bits",
                            slots / 8);
    if (t->entry_count > UINT32_MAX)
        return insitu__fail(m, INSITU_ERR_OVERFLOW,
                            "octree encode: %zu point entries: offsets exceed 32 bits",
                            t->entry_count);
    for (size_t i = 1; i < t->node_count; ++i)
        if (!t->nodes[i].internal && leaf_span(&t->nodes[i]) >= GPU_COUNT_LIMIT)
            return insitu__fail(m, INSITU_ERR_OVERFLOW,
                                "octree encode: a leaf's list is %lu words (limit 2^30 - 1)",
                                (unsigned long)leaf_span(&t->nodes[i]));
    return INSITU_OK;
}

insitu_result insitu__octree_encode(const insitu__octree *t, insitu__octree_gpu *gpu, insitu__msg *m)
{
    if (!gpu)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "octree encode: gpu is NULL");
    memset(gpu, 0, sizeof *gpu);
    insitu_result res = insitu__octree_check_encodable(t, m);
    if (res != INSITU_OK)
        return res;
    size_t words = 2 * (t->node_count - 1);
    gpu->nodes = malloc(words * sizeof *gpu->nodes);
    gpu->entries = malloc((t->entry_count ? t->entry_count : 1) * sizeof *gpu->entries);
    if (!gpu->nodes || !gpu->entries) {
        insitu__octree_gpu_free(gpu);
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                            "octree encode: out of memory (%zu node words, %zu entries)", words,
                            t->entry_count);
    }
    for (size_t i = 1; i < t->node_count; ++i)
        encode_node(&t->nodes[i], gpu->nodes + 2 * (i - 1));
    if (t->entry_count)
        memcpy(gpu->entries, t->entries, t->entry_count * sizeof *gpu->entries);
    gpu->node_words = words;
    gpu->entry_count = t->entry_count;
    memcpy(gpu->root_min, t->root_min, sizeof gpu->root_min);
    gpu->root_size = t->root_size;
    return INSITU_OK;
}

void insitu__octree_gpu_free(insitu__octree_gpu *gpu)
{
    if (!gpu)
        return;
    free(gpu->nodes);
    free(gpu->entries);
    memset(gpu, 0, sizeof *gpu);
}
