/* gl/testing_gl.c -- the renderer's test and bench hooks (declared in testing.h, renderer
 * section): counters and sizes, settings the tests pin, and readbacks of the GPU buffers. */
#include "gl/renderer_int.h"
#include "gl/gl_util.h"
#include "testing.h"

#include <stdlib.h>
#include <string.h>

size_t insitu__renderer_last_splats(const insitu__renderer *r)
{
    return r->last_splats;
}

double insitu__renderer_last_far_field_ms(const insitu__renderer *r)
{
    return r->last_splats ? insitu__splat_build_ms(r->splat) : 0.0;
}

int insitu__renderer_last_passes(const insitu__renderer *r)
{
    return r->last_passes;
}

void insitu__renderer_set_budget(insitu__renderer *r, int budget)
{
    if (r && budget >= 1024) {
        r->budget = budget;
        r->budget_pinned = true;
    }
}

void insitu__renderer_set_explicit_flush(int on)
{
    insitu__gl_explicit_flush = on < 0 ? -1 : on > 0;
}

long insitu__renderer_gl_objects(const insitu__renderer *r)
{
    return r ? r->gl_names + insitu__splat_gl_objects(r->splat) : 0;
}

double insitu__renderer_last_samples(const insitu__renderer *r)
{
    return r->last_samples;
}

size_t insitu__renderer_gpu_bytes(const insitu__renderer *r)
{
    size_t b = r->has_grid ? r->grid_bytes + INSITU__TF_SIZE * 16 : 0;
    if (r->has_particles)
        for (int i = 0; i < 4; ++i)
            b += r->ssbo_bytes[i];
    return b;
}

size_t insitu__renderer_particle_bytes(const insitu__renderer *r)
{
    size_t b = 0;
    if (r->has_particles)
        for (int i = 0; i < 4; ++i)
            b += r->ssbo_bytes[i];
    return b;
}

const insitu__octree *insitu__renderer_octree(const insitu__renderer *r)
{
    return r->has_particles ? r->pts.tree : NULL;
}

const uint32_t *insitu__renderer_slots(const insitu__renderer *r, size_t *count)
{
    if (count)
        *count = r->has_particles && r->pts.slots_valid ? r->pts.slots.count : 0;
    return r->has_particles && r->pts.slots_valid ? r->pts.slot_src : NULL;
}

void insitu__renderer_set_update_policy(insitu__renderer *r, insitu__update_policy p)
{
    r->pts.policy = p;
}

insitu_result insitu__renderer_shuffle_lists(insitu__renderer *r, uint64_t seed, insitu__msg *m)
{
    if (!r->has_particles)
        return insitu__fail(m, INSITU_ERR_CALL_ORDER, "no particles uploaded");
    insitu__octree_shuffle_lists(r->pts.tree, seed);
    size_t ne = 0;
    const uint32_t *e = insitu__octree_entries(r->pts.tree, &ne);
    if (ne > 0)
        glNamedBufferSubData(r->ssbo[INSITU_BUF_ENTRIES], 0, (GLsizeiptr)(ne * sizeof *e), e);
    return insitu__gl_check("uploading the shuffled lists", m);
}

void insitu__renderer_set_copy_points(insitu__renderer *r, bool on)
{
    r->copy_points = on;
}

void insitu__renderer_set_fresh_builds(insitu__renderer *r, bool on)
{
    r->pts.fresh_builds = on;
}

insitu_result insitu__renderer_read_points(insitu__renderer *r, float **pts, uint32_t **cols,
                                           size_t *count, insitu__msg *m)
{
    *pts = NULL;
    *cols = NULL;
    *count = 0;
    if (!r->has_particles)
        return insitu__fail(m, INSITU_ERR_CALL_ORDER, "no particles uploaded");
    size_t n = r->particle_count;
    float *p = malloc(n * 4 * sizeof *p);
    uint32_t *c = malloc(n * 2 * sizeof *c);
    if (!p || !c) {
        free(p);
        free(c);
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory");
    }
    glGetNamedBufferSubData(r->ssbo[INSITU_BUF_POINTS], 0, (GLsizeiptr)(n * 4 * sizeof *p), p);
    glGetNamedBufferSubData(r->ssbo[INSITU_BUF_COLORS], 0, (GLsizeiptr)(n * 2 * sizeof *c), c);
    insitu_result res = insitu__gl_check("reading point buffers back", m);
    if (res != INSITU_OK) {
        free(p);
        free(c);
        return res;
    }
    *pts = p;
    *cols = c;
    *count = n;
    return INSITU_OK;
}

insitu_result insitu__renderer_read_octree(insitu__renderer *r, uint32_t **nodes, size_t *node_words,
                                           uint32_t **entries, size_t *entry_count, insitu__msg *m)
{
    *nodes = NULL;
    *entries = NULL;
    if (!r->has_particles)
        return insitu__fail(m, INSITU_ERR_CALL_ORDER, "no particles uploaded");
    insitu__octree_gpu gpu = {0};
    insitu_result res = insitu__octree_encode(r->pts.tree, &gpu, m);
    if (res != INSITU_OK)
        return res;
    size_t nw = gpu.node_words, ne = gpu.entry_count;
    insitu__octree_gpu_free(&gpu);
    uint32_t *n = malloc((nw ? nw : 1) * sizeof *n), *e = malloc((ne ? ne : 1) * sizeof *e);
    if (!n || !e) {
        free(n);
        free(e);
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory");
    }
    glGetNamedBufferSubData(r->ssbo[INSITU_BUF_NODES], 0, (GLsizeiptr)(nw * sizeof *n), n);
    glGetNamedBufferSubData(r->ssbo[INSITU_BUF_ENTRIES], 0, (GLsizeiptr)(ne * sizeof *e), e);
    res = insitu__gl_check("reading octree buffers back", m);
    if (res != INSITU_OK) {
        free(n);
        free(e);
        return res;
    }
    *nodes = n;
    *node_words = nw;
    *entries = e;
    *entry_count = ne;
    return INSITU_OK;
}

void insitu__renderer_set_find_min(size_t slots)
{
    insitu__points_set_find_min(slots);
}
