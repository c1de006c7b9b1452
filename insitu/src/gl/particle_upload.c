/* gl/particle_upload.c -- the particle buffers (octree nodes, entries, point words) and the
 * uploads of a points/ plan into them: ranged, through one mapping, or whole.
 *
 * insitu__renderer_set_particles asks points/ for this step's plan (points/points.h: slots,
 * coincidence, the change scan, the tree's update or rebuild, the cost model), uploads what
 * the plan names, and tells points/ how long that took. Data goes one way: points/ never
 * sees a GL name, and nothing here decides between an update and a rebuild.
 *
 * GROWN BUFFERS. Rebuilt trees differ in size from step to step (by ~0.1% at 1,000,000
 * particles), and each new largest one made its buffer anew, exactly its size: on llvmpipe
 * 100 MB of fresh pages each time (docs/renderer_notes.md). So a buffer made anew for data
 * that outgrew it, with no room asked for, gets an eighth more than the data. The first one
 * is the data's size: the memory the tree was budgeted (particle_memory), until the data
 * shows that it changes. (A tree that may be updated asks for room, a sixteenth: that absorbs
 * such changes already.) */
#define _POSIX_C_SOURCE 200809L
#include "gl/renderer_int.h"
#include "gl/gl_util.h"
#include "testing.h"
#include "util.h"

#include <stdlib.h>
#include <string.h>

#define NAMES_NEW(r, n) INSITU__GL_NEW(&(r)->gl_names, n)
#define NAMES_GONE(r, n) INSITU__GL_GONE(&(r)->gl_names, n)

void insitu__renderer_free_particles(insitu__renderer *r)
{
    for (int i = 0; i < 4; ++i)
        if (r->ssbo[i]) {
            glDeleteBuffers(1, &r->ssbo[i]);
            NAMES_GONE(r, 1);
        }
    memset(r->ssbo, 0, sizeof r->ssbo);
    memset(r->ssbo_bytes, 0, sizeof r->ssbo_bytes);
    for (int i = 0; i < 4; ++i)
        if (r->tbo[i]) {
            glDeleteTextures(1, &r->tbo[i]);
            NAMES_GONE(r, 1);
        }
    memset(r->tbo, 0, sizeof r->tbo);
    insitu__octree_free(&r->pts.tree);
    r->has_particles = false;
    r->pts.slots_valid = false;
    r->uploaded = NULL;
}

/* Buffer i holds data[0 .. bytes); a buffer made here gets `room` bytes more (GROWN BUFFERS). */
static size_t grown_room(size_t bytes, size_t room, bool regrown)
{
    return regrown && room == 0 ? bytes / 8 : room;
}

static insitu_result upload_ssbo(insitu__renderer *r, int i, const void *data, size_t bytes,
                                 size_t room, insitu__msg *m)
{
    /* An empty SSBO cannot be bound: keep at least 16 bytes. */
    static const uint32_t zero[4] = {0, 0, 0, 0};
    if (bytes == 0) {
        data = zero;
        bytes = sizeof zero;
    }
    if (!r->ssbo[i] || r->ssbo_bytes[i] < bytes) {
        bool regrown = r->ssbo[i] != 0;
        if (regrown) {
            glDeleteBuffers(1, &r->ssbo[i]);
            NAMES_GONE(r, 1);
        }
        room = grown_room(bytes, room, regrown);
        glCreateBuffers(1, &r->ssbo[i]);
        NAMES_NEW(r, 1);
        if (room > PTRDIFF_MAX - bytes)
            room = 0;
        glNamedBufferData(r->ssbo[i], (GLsizeiptr)(bytes + room), room ? NULL : data,
                          GL_DYNAMIC_DRAW);
        if (room)
            glNamedBufferSubData(r->ssbo[i], 0, (GLsizeiptr)bytes, data);
        r->ssbo_bytes[i] = bytes + room;
    } else {
        glNamedBufferSubData(r->ssbo[i], 0, (GLsizeiptr)bytes, data);
    }
    insitu_result res = insitu__gl_check("uploading particle buffers", m);
    if (res != INSITU_OK) {
        /* A buffer whose storage could not be made is not the size we think: drop it so the
         * next step allocates again instead of writing past it. */
        glDeleteBuffers(1, &r->ssbo[i]);
        NAMES_GONE(r, 1);
        r->ssbo[i] = 0;
        r->ssbo_bytes[i] = 0;
    }
    return res;
}

/* Makes buffer i hold at least `bytes`, keeping its first `keep` bytes (copied on the GPU). */
static insitu_result reserve_ssbo(insitu__renderer *r, int i, size_t bytes, size_t keep, insitu__msg *m)
{
    if (bytes < 16)
        bytes = 16;
    if (r->ssbo[i] && r->ssbo_bytes[i] >= bytes)
        return INSITU_OK;
    /* Doubling: a tree that keeps growing (lists moved to the end of the entries) copies its
     * buffer O(log) times, not at every step. */
    size_t cap = r->ssbo[i] && 2 * r->ssbo_bytes[i] > bytes ? 2 * r->ssbo_bytes[i] : bytes + bytes / 4;
    GLuint nb;
    glCreateBuffers(1, &nb);
    glNamedBufferData(nb, (GLsizeiptr)cap, NULL, GL_DYNAMIC_DRAW);
    if (r->ssbo[i]) {
        if (keep > r->ssbo_bytes[i])
            keep = r->ssbo_bytes[i];
        if (keep > 0)
            glCopyNamedBufferSubData(r->ssbo[i], nb, 0, 0, (GLsizeiptr)keep);
        glDeleteBuffers(1, &r->ssbo[i]);
    }
    r->ssbo[i] = nb;
    r->ssbo_bytes[i] = cap;
    return insitu__gl_check("growing a particle buffer", m);
}



/* Uploads the word ranges (ascending, disjoint) of the node buffer (encoded from the tree) or
 * the entry buffer (the tree's own words) into buf; returns the bytes. One mapping of the span
 * they cover, each range written and flushed on its own (so only they are transferred): a
 * glNamedBufferSubData per range cost more in its call than in its copy (on llvmpipe each maps
 * and unmaps the buffer), thousands of them a step. The buffer is bound to
 * GL_COPY_WRITE_BUFFER (unbound after) and mapped and flushed through that target: the named
 * calls look the buffer up by name in each call, a tenth of an update at 1M particles with
 * holes (350,000 flushes). On a software rasteriser (flush false) the mapping is the buffer's
 * own memory, so the ranges are written with no flush each (then the whole span counts as
 * written, which costs nothing there: no copy follows); that flush was a sixth of an update at
 * 1M particles, 1% moved (~500,000 ranges). The bytes counted are the ranges' either way. */
static size_t upload_ranges(const insitu__octree *tree, GLuint buf, const insitu__word_range *rg, size_t n,
                            bool nodes, bool flush)
{
    if (n == 0)
        return 0;
    size_t lo = rg[0].first, hi = rg[n - 1].first + rg[n - 1].count, bytes = 0;
    const uint32_t *entries = insitu__octree_entries(tree, NULL);
    glBindBuffer(GL_COPY_WRITE_BUFFER, buf);
    uint32_t *p = glMapBufferRange(GL_COPY_WRITE_BUFFER, (GLintptr)(lo * 4), (GLsizeiptr)((hi - lo) * 4),
                                   GL_MAP_WRITE_BIT | (flush ? GL_MAP_FLUSH_EXPLICIT_BIT : 0));
    for (size_t i = 0; i < n; ++i) {
        size_t first = rg[i].first, count = rg[i].count;
        if (p) {
            if (nodes)
                insitu__octree_encode_nodes(tree, first, count, p + (first - lo));
            else if (count <= 4)   /* most ranges are a word or two: no call for them */
                for (size_t w = 0; w < count; ++w)
                    p[first - lo + w] = entries[first + w];
            else
                memcpy(p + (first - lo), entries + first, count * 4);
            if (flush)
                glFlushMappedBufferRange(GL_COPY_WRITE_BUFFER, (GLintptr)((first - lo) * 4),
                                         (GLsizeiptr)(count * 4));
        } else if (nodes) {   /* no mapping: a range at a time, through a small buffer */
            uint32_t tmp[256];
            for (size_t w = 0; w < count; w += 256) {
                size_t k = count - w < 256 ? count - w : 256;
                insitu__octree_encode_nodes(tree, first + w, k, tmp);
                glNamedBufferSubData(buf, (GLintptr)((first + w) * 4), (GLsizeiptr)(k * 4), tmp);
            }
        } else {
            glNamedBufferSubData(buf, (GLintptr)(first * 4), (GLsizeiptr)(count * 4), entries + first);
        }
        bytes += count * 4;
    }
    if (p)
        glUnmapBuffer(GL_COPY_WRITE_BUFFER);
    glBindBuffer(GL_COPY_WRITE_BUFFER, 0);
    return bytes;
}

/* Uploads the point words `what` (INSITU__PT_CENTRE: INSITU_BUF_POINTS, 16 bytes a slot;
 * INSITU__PT_COLOUR: INSITU_BUF_COLORS, 8 bytes) of the plan's changed slots that have them,
 * in runs of consecutive slots; returns the bytes. Scattered slots are thousands of runs a step: written into one mapping of the span
 * they cover, each run flushed on its own (as upload_ranges, through the same target, for the
 * same reasons); unmappable: a glNamedBufferSubData per run. */
static size_t upload_slot_runs(insitu__renderer *r, const insitu__points_plan *plan,
                               const insitu__particle_set *next, unsigned what)
{
    const uint32_t *sl = plan->slots;
    const uint8_t *wh = plan->what;
    size_t n = plan->slot_count, i0 = 0, i1 = n;
    while (i0 < n && !(wh[i0] & what))
        i0++;
    while (i1 > i0 && !(wh[i1 - 1] & what))
        i1--;
    if (i0 == i1)
        return 0;
    const size_t words = what == INSITU__PT_CENTRE ? INSITU_POINT_WORDS : INSITU_COLOR_WORDS, elem = 4 * words;
    GLuint buf = r->ssbo[what == INSITU__PT_CENTRE ? INSITU_BUF_POINTS : INSITU_BUF_COLORS];
    size_t lo = sl[i0], hi = sl[i1 - 1] + 1, bytes = 0;
    glBindBuffer(GL_COPY_WRITE_BUFFER, buf);
    uint32_t *map = glMapBufferRange(GL_COPY_WRITE_BUFFER, (GLintptr)(lo * elem),
                                     (GLsizeiptr)((hi - lo) * elem),
                                     GL_MAP_WRITE_BIT | (r->flush_explicit ? GL_MAP_FLUSH_EXPLICIT_BIT : 0));
    enum { RUN = 1024 };
    uint32_t tmp[4 * RUN];
    for (size_t i = i0; i < i1;) {
        if (!(wh[i] & what)) {
            ++i;
            continue;
        }
        size_t first = sl[i], k = 0;
        uint32_t *d = map ? map + words * (first - lo) : tmp;
        while (i < i1 && (wh[i] & what) && (map || k < RUN) && sl[i] == first + k) {
            float pt[INSITU_POINT_WORDS];
            uint32_t col[INSITU_COLOR_WORDS];
            insitu__point_words(&r->pts, next, first + k, pt, col);
            if (what == INSITU__PT_CENTRE)
                memcpy(d + 4 * k, pt, sizeof pt);
            else
                memcpy(d + 2 * k, col, sizeof col);
            ++i;
            ++k;
        }
        if (map) {
            if (r->flush_explicit)   /* (else: as upload_ranges) */
                glFlushMappedBufferRange(GL_COPY_WRITE_BUFFER, (GLintptr)((first - lo) * elem),
                                         (GLsizeiptr)(k * elem));
        } else {
            glNamedBufferSubData(buf, (GLintptr)(first * elem), (GLsizeiptr)(k * elem), tmp);
        }
        bytes += elem * k;
    }
    if (map)
        glUnmapBuffer(GL_COPY_WRITE_BUFFER);
    glBindBuffer(GL_COPY_WRITE_BUFFER, 0);
    return bytes;
}


/* REBUILT POINTS (points/point_words.c): the point buffers sized for ps (made anew only when too small, as upload_ssbo) and filled
 * through their mappings; false (buffers as they were, or made and empty) where that could not
 * be done without a GL error. */
static bool map_points(insitu__renderer *r, const insitu__particle_set *ps, int threads)
{
    const size_t bytes[2] = {ps->count * 4 * sizeof(float), ps->count * 2 * sizeof(uint32_t)};
    void *p[2] = {NULL, NULL};
    for (int k = 0; k < 2; ++k) {
        int i = INSITU_BUF_POINTS + k;   /* then INSITU_BUF_COLORS */
        if (!r->ssbo[i] || r->ssbo_bytes[i] < bytes[k]) {
            bool regrown = r->ssbo[i] != 0;
            if (regrown) {
                glDeleteBuffers(1, &r->ssbo[i]);
                NAMES_GONE(r, 1);
            }
            size_t cap = bytes[k] + grown_room(bytes[k], 0, regrown);   /* (GROWN BUFFERS) */
            glCreateBuffers(1, &r->ssbo[i]);
            NAMES_NEW(r, 1);
            glNamedBufferData(r->ssbo[i], (GLsizeiptr)cap, NULL, GL_DYNAMIC_DRAW);
            r->ssbo_bytes[i] = cap;
        }
        if (glGetError() == GL_NO_ERROR)
            p[k] = glMapNamedBufferRange(r->ssbo[i], 0, (GLsizeiptr)bytes[k],
                                         GL_MAP_WRITE_BIT | GL_MAP_INVALIDATE_RANGE_BIT);
    }
    bool ok = p[0] && p[1];
    if (ok)
        insitu__points_fill_words(&r->pts, ps, p[0], p[1], threads);
    for (int k = 0; k < 2; ++k)
        if (p[k] && glUnmapNamedBuffer(r->ssbo[INSITU_BUF_POINTS + k]) != GL_TRUE)
            ok = false;   /* the contents were lost (GL_FALSE): written again by the copy */
    bool clean = glGetError() == GL_NO_ERROR;
    if (!clean) {
        /* a buffer whose storage could not be made is not the size we think (upload_ssbo) */
        for (int k = 0; k < 2; ++k)
            if (r->ssbo[INSITU_BUF_POINTS + k]) {
                glDeleteBuffers(1, &r->ssbo[INSITU_BUF_POINTS + k]);
                NAMES_GONE(r, 1);
                r->ssbo[INSITU_BUF_POINTS + k] = 0;
                r->ssbo_bytes[INSITU_BUF_POINTS + k] = 0;
            }
    }
    return ok && clean;
}

/* The incremental path's upload: the tree updated in place (points/tree.c), only the changed
 * ranges sent. *done false: the tree wants a rebuild (the reason in r->pts.last.why). */
static insitu_result update_particles(insitu__renderer *r, const insitu__particle_set *next, bool *done,
                                      insitu__msg *m)
{
    *done = false;
    insitu__points_plan up;
    bool failed = false;
    size_t entry_capacity = r->ssbo[INSITU_BUF_ENTRIES] ? r->ssbo_bytes[INSITU_BUF_ENTRIES] : 0;
    insitu__points_update_tree(&r->pts, next, r->holes, entry_capacity, &up, &failed, m);
    if (failed)
        r->has_particles = false;   /* no tree: rebuilt */
    if (up.kind != INSITU__UPDATE_INCREMENTAL)
        return INSITU_OK;
    *done = true;
    size_t bytes = 0;
    insitu__gl_clear_errors();
    size_t nw, ew;
    insitu__octree_gpu_sizes(r->pts.tree, &nw, &ew);
    /* what the buffers hold today is at least their used part */
    size_t old_nw = r->ssbo_bytes[INSITU_BUF_NODES], old_ew = r->ssbo_bytes[INSITU_BUF_ENTRIES];
    insitu_result res;
    if ((res = reserve_ssbo(r, INSITU_BUF_NODES, nw * 4, old_nw, m)) != INSITU_OK ||
        (res = reserve_ssbo(r, INSITU_BUF_ENTRIES, ew * 4, old_ew, m)) != INSITU_OK ||
        (res = reserve_ssbo(r, INSITU_BUF_POINTS, next->count * 16, r->ssbo_bytes[INSITU_BUF_POINTS], m)) != INSITU_OK ||
        (res = reserve_ssbo(r, INSITU_BUF_COLORS, next->count * 8, r->ssbo_bytes[INSITU_BUF_COLORS], m)) != INSITU_OK)
        return res;
    const insitu__octree *tree = r->pts.tree;
    bool flush = r->flush_explicit;
    if (up.whole) {
        const insitu__word_range all[2] = {{0, nw}, {0, ew}};
        bytes += upload_ranges(tree, r->ssbo[INSITU_BUF_NODES], &all[0], nw > 0, true, flush);
        bytes += upload_ranges(tree, r->ssbo[INSITU_BUF_ENTRIES], &all[1], ew > 0, false, flush);
    } else {
        bytes += upload_ranges(tree, r->ssbo[INSITU_BUF_NODES], up.node_ranges, up.node_range_count, true, flush);
        bytes += upload_ranges(tree, r->ssbo[INSITU_BUF_ENTRIES], up.entry_ranges, up.entry_range_count, false,
                               flush);
    }
    r->pts.last.compacted = up.whole;
    /* Point data: the slots whose centre or radius changed and those whose colour or sigma
     * changed, each in runs of consecutive slots: a particle that only moved sends its 16
     * bytes, not 24. */
    bytes += upload_slot_runs(r, &up, next, INSITU__PT_CENTRE);
    bytes += upload_slot_runs(r, &up, next, INSITU__PT_COLOUR);
    r->pts.last.bytes = bytes;
    r->pts.last.holes = r->holes;
    return insitu__gl_check("uploading the changed particle ranges", m);
}

/* The rebuild's upload: the tree built by points/ (points/tree.c), every word sent. The tree
 * holds particles [0, tree_count) of ps (the rest: far out, points/outliers.c). */
static insitu_result rebuild_particles_of(insitu__renderer *r, const insitu__particle_set *ps, size_t tree_count,
                                          const insitu__render_settings *rs, insitu__msg *m)
{
    insitu__points_plan plan;
    memset(&plan, 0, sizeof plan);
    insitu__particle_set bulk = *ps;
    bulk.count = tree_count;
    insitu_result res = insitu__points_build_tree(&r->pts, &bulk, rs, &plan, m);
    if (res != INSITU_OK)
        return res;
    /* The node words encoded here, the entries uploaded from the tree itself (an encode
     * would copy them: 20 entries a particle in a dense scene). */
    size_t node_words, entry_count;
    insitu__octree_gpu_sizes(plan.tree, &node_words, &entry_count);
    const uint32_t *entries = insitu__octree_entries(plan.tree, NULL);
    size_t pbytes = ps->count * INSITU__POINT_BYTES;   /* (insitu__points_build_tree checked it) */
    uint32_t *nodes = malloc((node_words ? node_words : 1) * sizeof *nodes);
    if (!nodes) {
        insitu__points_discard(&plan);
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory for %zu particles", ps->count);
    }
    insitu__octree_encode_nodes(plan.tree, 0, node_words, nodes);
    insitu__points_set_root(&r->pts, &plan);
    insitu__gl_clear_errors();
    /* The point words straight into the buffers' mappings; else through memory of our own. */
    float *pts = NULL;
    uint32_t *cols = NULL;
    int threads = insitu__octree_threads(plan.tree);
    bool mapped = !r->copy_points && map_points(r, ps, threads);
    if (!mapped) {
        if (!(pts = malloc(pbytes))) {
            free(nodes);
            insitu__points_discard(&plan);
            return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory for %zu particles", ps->count);
        }
        cols = (uint32_t *)(pts + INSITU_POINT_WORDS * ps->count);
        insitu__points_fill_words(&r->pts, ps, pts, cols, threads);
    }
    /* A tree that may be updated: room in the node and entry buffers for the updates to grow
     * into (splits, lists that outgrow their reservation), where growing one copied it into a
     * buffer twice its size (reserve_ssbo). */
    size_t nb = node_words * sizeof(uint32_t), eb = entry_count * sizeof(uint32_t);
    bool room = insitu__octree_slack(plan.tree);
    res = upload_ssbo(r, INSITU_BUF_NODES, nodes, nb, room ? insitu__update_room(nb) : 0, m);
    if (res == INSITU_OK)
        res = upload_ssbo(r, INSITU_BUF_ENTRIES, entries, eb, room ? insitu__update_room(eb) : 0, m);
    if (res == INSITU_OK && !mapped)
        res = upload_ssbo(r, INSITU_BUF_POINTS, pts, ps->count * INSITU_POINT_WORDS * sizeof(float), 0, m);
    if (res == INSITU_OK && !mapped)
        res = upload_ssbo(r, INSITU_BUF_COLORS, cols, ps->count * INSITU_COLOR_WORDS * sizeof(uint32_t), 0, m);
    r->pts.last.bytes = (node_words + entry_count + 6 * ps->count) * sizeof(uint32_t);
    free(pts);
    free(nodes);
    insitu__points_take_tree(&r->pts, &plan, rs);
    r->kappa = ps->kappa;
    r->has_particles = res == INSITU_OK;
    r->particle_count = r->has_particles ? ps->count : 0;
    return res;
}

static insitu_result rebuild_particles(insitu__renderer *r, const insitu__particle_set *ps,
                                       const insitu__render_settings *rs, insitu__msg *m)
{
    return rebuild_particles_of(r, ps, ps->count, rs, m);
}

/* No particle far out: the buffers hold what the usual ways put there. */
static void no_far(insitu__points *p)
{
    insitu__particle_set_free(&p->far_set);
    p->far_bulk = p->far_n = 0;
}

/* The point buffers hold the slots (not merged kernels). */
static void uploaded_slots(insitu__renderer *r)
{
    r->uploaded = &r->pts.slots;
    insitu__particle_set_free(&r->pts.merged);
    no_far(&r->pts);
}

/* The index path (points/policy.c): true when it updated; false when the caller must go the
 * usual way (*skip_merge: the coincidence table is already current for `in` and found none). */
static bool update_by_index(insitu__renderer *r, const insitu__particle_set *in, bool *skip_merge,
                            insitu__msg *m)
{
    insitu__points *p = &r->pts;
    insitu__points_plan plan;
    insitu__points_plan_by_index(p, in, skip_merge, &plan);
    if (plan.kind != INSITU__UPDATE_INCREMENTAL)
        return false;
    r->particle_generation++;      /* far-field splats make their centres again */
    double t1 = insitu__now_ms();
    bool done = false;
    insitu_result res = update_particles(r, in, &done, m);
    if (res != INSITU_OK) {
        insitu__renderer_free_particles(r);
        p->last.why = "upload failed";
        return false;
    }
    if (!done)
        return false;
    insitu__points_index_done(p, in, insitu__now_ms() - t1);
    r->kappa = in->kappa;
    r->particle_count = in->count;
    uploaded_slots(r);
    return true;
}

insitu_result insitu__renderer_set_particles(insitu__renderer *r, const insitu__particle_set *in,
                                             const insitu__render_settings *rs, insitu__msg *m)
{
    double t0 = insitu__now_ms();
    insitu__points *p = &r->pts;
    insitu__points_begin(p, in);
    if (!in || in->count == 0) {
        r->has_particles = false;
        p->slots_valid = false;
        p->last.why = "no particles";
        return INSITU_OK;
    }
    insitu_result res;
    /* [render] update_lists (0 auto: by the device; a change applies from this step on, the
     * lists then edited are made of the new kind) */
    if (rs->update_lists != r->lists_asked) {
        r->lists_asked = rs->update_lists;
        insitu__renderer_set_list_holes(r, rs->update_lists == 0 ? -1 : rs->update_lists == 2);
    }
    /* Matched by index against slots whose coincidence table is current: the O(changed) path
     * (no merge_coincident over all particles, no copy of them into slot order). */
    bool skip_merge = false;
    if (insitu__points_index_path(p, in, rs, r->has_particles) && update_by_index(r, in, &skip_merge, m)) {
        p->last.ms = insitu__now_ms() - t0;
        return INSITU_OK;
    }
    insitu__particle_set merged_set;
    bool merged = false;
    if (!skip_merge) {
        /* The table is written over (with ids it is only the merge's memory, kept for the
         * next): not valid until the merge has made it. */
        p->coin_valid = false;
        res = insitu__points_merge_coincident(in, &merged_set, &merged, &p->coin_table, &p->coin_cap, m);
        if (res != INSITU_OK)
            return res;
        p->coin_valid = !merged && !in->ids;
    }
    r->particle_generation++;      /* far-field splats make their centres again */
    /* Particles far outside the rest (points/outliers.c): out of the tree, drawn as splats; a
     * plain rebuild of the others, as for merged kernels. */
    insitu__particle_set far_set;
    size_t far_bulk = 0, far_n = 0;
    res = insitu__points_split_far(merged ? &merged_set : in, &far_set, &far_bulk, &far_n, m);
    if (res != INSITU_OK) {
        if (merged)
            insitu__particle_set_free(&merged_set);
        return res;
    }
    if (far_n > 0) {
        if (merged)
            insitu__particle_set_free(&merged_set);
        p->slots_valid = false;
        p->coin_valid = false;
        res = rebuild_particles_of(r, &far_set, far_bulk, rs, m);
        insitu__particle_set_free(&p->merged);
        no_far(p);
        if (res == INSITU_OK) {
            p->far_set = far_set;     /* what the point buffers now hold */
            p->far_bulk = far_bulk;
            p->far_n = far_n;
            r->uploaded = &p->far_set;
        } else {
            insitu__particle_set_free(&far_set);
        }
        p->last.kind = INSITU__UPDATE_REBUILD;
        p->last.why = "particles far out";
        p->last.changed = p->last.moved = in->count;
        p->last.far_out = far_n;
        p->last.ms = insitu__now_ms() - t0;
        return res;
    }
    if (merged) {
        /* Merged kernels have no ids to follow: a plain rebuild, and no slots to match next time. */
        p->slots_valid = false;
        res = rebuild_particles(r, &merged_set, rs, m);
        if (res == INSITU_OK) {
            insitu__particle_set_free(&p->merged);
            p->merged = merged_set;   /* what the point buffers now hold */
            r->uploaded = &p->merged;
            no_far(p);
        } else {
            insitu__particle_set_free(&merged_set);
        }
        p->last.kind = INSITU__UPDATE_REBUILD;
        p->last.why = "coincident particles merged";
        p->last.changed = p->last.moved = in->count;
        p->last.ms = insitu__now_ms() - t0;
        return res;
    }
    bool matched = false;
    if ((res = insitu__points_assign_slots(p, in, &matched, m)) != INSITU_OK)
        return res;
    const insitu__particle_set *next = &p->scratch_set;
    bool by_id = in->ids != NULL;
    insitu__points_plan plan;
    insitu__points_choose(p, rs, matched, r->has_particles, &plan);
    const char *why = plan.why;
    if (plan.kind == INSITU__UPDATE_INCREMENTAL) {
        double t1 = insitu__now_ms();
        bool done;
        if ((res = update_particles(r, next, &done, m)) != INSITU_OK) {
            /* The buffers may be half written: drop them, rebuild below. */
            insitu__renderer_free_particles(r);
            p->last.why = "upload failed";
            done = false;
        }
        if (done) {
            double ums = insitu__now_ms() - t1;
            r->kappa = next->kappa;
            r->particle_count = next->count;
            insitu__points_update_done(p, &plan, ums, by_id);   /* (next becomes the slots) */
            uploaded_slots(r);
            p->last.ms = insitu__now_ms() - t0;
            return INSITU_OK;
        }
        why = p->last.why;
    }
    double t1 = insitu__now_ms();
    res = rebuild_particles(r, next, rs, m);
    double ms = insitu__now_ms() - t1;
    insitu__points_rebuild_done(p, &plan, why, res == INSITU_OK, ms, matched, by_id);
    if (res == INSITU_OK)
        uploaded_slots(r);
    p->last.ms = insitu__now_ms() - t0;
    return res;
}

void insitu__renderer_last_update(const insitu__renderer *r, insitu__particle_update *out)
{
    if (out) {
        *out = r->pts.last;
        out->leaf_threshold = r->pts.tree ? r->pts.tree_threshold : 0;
    }
}
