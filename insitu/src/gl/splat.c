/* gl/splat.c -- far-field splats, the paper's hybrid two-pass mode (Sec. 3.2, end; Fig. 6).
 *
 * Per view, particles whose centre is farther from the eye than [render] far_field_distance
 * (world units) are "far". They are drawn first, sorted far to near on the CPU, as one quad
 * each into an offscreen float framebuffer: RGBA32F premultiplied colour blended "over", and
 * an R32F layer blended with MIN that ends up holding the distance along each pixel's ray to
 * the nearest far particle (its centre's projection on the ray). Each fragment evaluates the
 * particle's exact projected opacity 1 - exp(-tau(d)) for its own ray (splat_frag.glsl), so a
 * lone splat equals the exact integral of its particle; where far splats overlap, they are
 * composited in distance order instead of along the ray (the paper's approximation).
 * The raycast then integrates grid and near particles up to that depth, adds the splat
 * colour there (Eqs. 3-4) and integrates the grid only beyond it (raycast_frag.glsl,
 * HAS_SPLATS).
 *
 * One classification serves both passes, made here from one test in double: the sorted list
 * of far particles (SSBO binding INSITU_BUF_ORDER) that the splat pass draws, and an octree of the near ones
 * alone that the raycast walks instead of the full tree (its node and entry buffers bound in
 * place of the full tree's, its entries remapped to indices into the shared point buffers, its root box passed
 * as u_oct_min / u_oct_size). So the raycast never sees a far particle, and it walks no leaf
 * outside the near particles' box: the far part of every ray is a plain grid march, which is
 * where the hybrid mode saves time (a flag per particle tested in the raycast would still walk
 * the far leaves; measured slower than no splats at all on llvmpipe). A particle whose sphere
 * holds the eye is always near (no quad can cover it; the raycast handles it exactly).
 * The near tree is rebuilt when the view, the distance, the tree knobs or the particles change
 * (in situ every step: particles move), and kept otherwise.
 *
 * The classification needs the particles' positions on the CPU. They are the point words the
 * renderer uploaded (insitu__point_words of the set it hands over, in the frame of points/),
 * made here once per particle upload: exactly the floats of the raycast's own point buffer
 * (INSITU_BUF_POINTS, scene space), with no readback from the GPU, and nothing is kept when
 * far-field splats are off. */
#define _POSIX_C_SOURCE 200809L
#include "gl/splat.h"
#include "gl/gl_util.h"
#include "gl/gpu_layout.h"
#include "gl/shaders.h"
#include "points/points.h"
#include "octree/octree.h"

#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>

#include <math.h>
#include <stdlib.h>
#include <string.h>

struct insitu__splat {
    GLuint program;
    GLuint fbo, color_tex, depth_tex;
    int w, h;
    GLuint order_ssbo, near_nodes, near_entries;
    size_t order_cap, nodes_cap, entries_cap;  /* bytes */
    double near_min[3], near_size;     /* near tree's root box, scene space */
    bool near_main;            /* the near particles are the renderer's tree's: no near tree */
    /* what the lists and the near tree were made for */
    bool made;
    uint64_t made_generation;
    double made_eye[3], made_distance;
    size_t made_far_from;
    int made_leaf, made_depth;
    double build_ms;
    /* the point buffer's words (centre, radius in scene space), made on the CPU */
    float *pts;
    size_t count;
    uint64_t generation;
    bool have_pts;
    /* per-view scratch */
    uint32_t *near_idx;
    uint32_t *order, *order_tmp;
    uint32_t *keys, *keys_tmp;
    size_t scratch_cap;
    size_t far_count, near_count;
    long gl_names;             /* live GL objects (gl_util.h, INSITU__GL_NEW) */
};

insitu_result insitu__splat_create(insitu__splat **out, insitu__msg *m)
{
    *out = calloc(1, sizeof **out);
    if (!*out)
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory");
    return INSITU_OK;
}

long insitu__splat_gl_objects(const insitu__splat *s)
{
    return s ? s->gl_names : 0;
}

static void free_fbo(insitu__splat *s)
{
    if (s->fbo) {
        glDeleteFramebuffers(1, &s->fbo);
        INSITU__GL_GONE(&s->gl_names, 1);
    }
    insitu__gl_delete_texture(&s->gl_names, &s->color_tex);
    insitu__gl_delete_texture(&s->gl_names, &s->depth_tex);
    s->fbo = 0;
    s->w = s->h = 0;
}

void insitu__splat_destroy(insitu__splat **sp)
{
    if (!sp || !*sp)
        return;
    insitu__splat *s = *sp;
    free_fbo(s);
    insitu__gl_delete_program(&s->gl_names, &s->program);
    insitu__gl_delete_buffer(&s->gl_names, &s->order_ssbo);
    insitu__gl_delete_buffer(&s->gl_names, &s->near_nodes);
    insitu__gl_delete_buffer(&s->gl_names, &s->near_entries);
    free(s->pts);
    free(s->near_idx);
    free(s->order);
    free(s->order_tmp);
    free(s->keys);
    free(s->keys_tmp);
    free(s);
    *sp = NULL;
}

static insitu_result ensure_program(insitu__splat *s, insitu__msg *m)
{
    if (s->program)
        return INSITU_OK;
    GLuint sh[2];
    insitu_result res = insitu__gl_compile(&s->gl_names, "splat ", GL_VERTEX_SHADER, insitu__shader_splat_vert,
                                           "#line 2\n", &sh[0], m);
    if (res != INSITU_OK)
        return res;
    res = insitu__gl_compile(&s->gl_names, "splat ", GL_FRAGMENT_SHADER, insitu__shader_splat_frag, "#line 2\n",
                             &sh[1], m);
    if (res != INSITU_OK) {
        glDeleteShader(sh[0]);
        INSITU__GL_GONE(&s->gl_names, 1);
        return res;
    }
    return insitu__gl_link(&s->gl_names, "splat", sh, 2, &s->program, m);
}

static insitu_result ensure_fbo(insitu__splat *s, int w, int h, insitu__msg *m)
{
    if (s->fbo && s->w == w && s->h == h)
        return INSITU_OK;
    free_fbo(s);
    glCreateFramebuffers(1, &s->fbo);
    glCreateTextures(GL_TEXTURE_2D, 1, &s->color_tex);
    glTextureStorage2D(s->color_tex, 1, GL_RGBA32F, w, h);
    glCreateTextures(GL_TEXTURE_2D, 1, &s->depth_tex);
    INSITU__GL_NEW(&s->gl_names, 3);
    glTextureStorage2D(s->depth_tex, 1, GL_R32F, w, h);
    glNamedFramebufferTexture(s->fbo, GL_COLOR_ATTACHMENT0, s->color_tex, 0);
    glNamedFramebufferTexture(s->fbo, GL_COLOR_ATTACHMENT1, s->depth_tex, 0);
    static const GLenum bufs[2] = {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1};
    glNamedFramebufferDrawBuffers(s->fbo, 2, bufs);
    insitu_result res = insitu__gl_check_framebuffer(s->fbo, "creating the splat framebuffer", "splat ", w, h, m);
    if (res != INSITU_OK) {
        free_fbo(s);
        return res;
    }
    s->w = w;
    s->h = h;
    return INSITU_OK;
}

static insitu_result upload(insitu__splat *s, GLuint *buf, size_t *cap, const void *data, size_t bytes,
                            insitu__msg *m)
{
    return insitu__gl_upload(&s->gl_names, buf, cap, data, bytes, "uploading the far-field lists", m);
}

static bool grow_scratch(insitu__splat *s, size_t n)
{
    if (n <= s->scratch_cap)
        return true;
    uint32_t *b = realloc(s->near_idx, n * sizeof *b);
    if (b) s->near_idx = b;
    uint32_t *o = realloc(s->order, n * sizeof *o);
    if (o) s->order = o;
    uint32_t *ot = realloc(s->order_tmp, n * sizeof *ot);
    if (ot) s->order_tmp = ot;
    uint32_t *k = realloc(s->keys, n * sizeof *k);
    if (k) s->keys = k;
    uint32_t *kt = realloc(s->keys_tmp, n * sizeof *kt);
    if (kt) s->keys_tmp = kt;
    if (!b || !o || !ot || !k || !kt)
        return false;
    s->scratch_cap = n;
    return true;
}

/* Sorts order[0..n) by keys descending (far to near): LSD radix sort on the keys' bits (the
 * keys are the bit patterns of non-negative floats, which order as unsigned integers). */
static void sort_far_to_near(insitu__splat *s, size_t n)
{
    uint32_t *k = s->keys, *kt = s->keys_tmp, *o = s->order, *ot = s->order_tmp;
    for (int pass = 0; pass < 4; ++pass) {
        size_t count[257] = {0};
        int shift = 8 * pass;
        for (size_t i = 0; i < n; ++i)
            count[255 - ((k[i] >> shift) & 255u) + 1]++;
        for (int b = 0; b < 256; ++b)
            count[b + 1] += count[b];
        for (size_t i = 0; i < n; ++i) {
            size_t j = count[255 - ((k[i] >> shift) & 255u)]++;
            kt[j] = k[i];
            ot[j] = o[i];
        }
        uint32_t *t = k; k = kt; kt = t;
        t = o; o = ot; ot = t;
    }
    /* four passes: the result is back in s->keys / s->order */
}

/* The octree of the near particles (scene space), its entries remapped to indices into the
 * shared point buffers, uploaded to the splat module's own node and entry buffers. */
static insitu_result build_near_tree(insitu__splat *s, const insitu__splat_scene *sc, insitu__msg *m)
{
    size_t nn = s->near_count;
    insitu__particle_set ps;
    memset(&ps, 0, sizeof ps);
    ps.count = nn;
    ps.pos = malloc(nn * 3 * sizeof(double));
    ps.radius = malloc(nn * sizeof(double));
    ps.kappa = sc->kappa;
    if (!ps.pos || !ps.radius) {
        free(ps.pos);
        free(ps.radius);
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory for the near-field octree (%zu particles)", nn);
    }
    for (size_t k = 0; k < nn; ++k) {
        const float *p = &s->pts[4 * (size_t)s->near_idx[k]];
        for (int a = 0; a < 3; ++a)
            ps.pos[3 * k + a] = p[a];
        ps.radius[k] = p[3];
    }
    insitu__octree *tree = NULL;
    insitu__octree_gpu gpu = {0};
    insitu_result res = insitu__octree_build_threads(&ps, sc->leaf_threshold, sc->max_depth,
                                                     sc->build_threads, &tree, m);
    free(ps.pos);
    free(ps.radius);
    if (res == INSITU_OK)
        res = insitu__octree_encode(tree, &gpu, m);
    insitu__octree_free(&tree);
    if (res != INSITU_OK) {
        insitu__octree_gpu_free(&gpu);
        return res;
    }
    for (size_t e = 0; e < gpu.entry_count; ++e)
        gpu.entries[e] = s->near_idx[gpu.entries[e]];
    insitu__gl_clear_errors();
    res = upload(s, &s->near_nodes, &s->nodes_cap, gpu.nodes, gpu.node_words * sizeof(uint32_t), m);
    if (res == INSITU_OK)
        res = upload(s, &s->near_entries, &s->entries_cap, gpu.entries, gpu.entry_count * sizeof(uint32_t), m);
    memcpy(s->near_min, gpu.root_min, sizeof s->near_min);
    s->near_size = gpu.root_size;
    insitu__octree_gpu_free(&gpu);
    return res;
}

insitu_result insitu__splat_prepare(insitu__splat *s, const insitu__splat_scene *sc, insitu__msg *m)
{
    size_t n = sc->count;
    if (n == 0 || (!(sc->far_distance < INFINITY) && sc->far_from >= n)) {
        s->far_count = s->near_count = 0;
        s->made = false;
        return INSITU_OK;
    }
    if (n > (size_t)INT32_MAX / 6)
        return insitu__fail(m, INSITU_ERR_OVERFLOW, "%zu particles: too many for far-field splats (one draw of 6 "
                            "vertices each, at most %d)", n, INT32_MAX / 6);
    if (s->made && s->made_generation == sc->generation && s->made_distance == sc->far_distance &&
        s->made_eye[0] == sc->eye[0] && s->made_eye[1] == sc->eye[1] && s->made_eye[2] == sc->eye[2] &&
        s->made_leaf == sc->leaf_threshold && s->made_depth == sc->max_depth && s->count == n &&
        s->made_far_from == sc->far_from) {
        s->build_ms = 0;
        return INSITU_OK;
    }
    double t0 = insitu__now_ms();
    s->made = false;
    s->far_count = s->near_count = 0;
    if (!s->have_pts || s->generation != sc->generation || s->count != n) {
        if (!sc->set || !sc->points || sc->set->count < n)
            return insitu__fail(m, INSITU_ERR_CALL_ORDER, "far-field splats: the uploaded particles are not at hand");
        size_t bytes;
        if (!insitu__mul_size(n, 4 * sizeof(float), &bytes))
            return insitu__fail(m, INSITU_ERR_OVERFLOW, "too many particles");
        float *p = realloc(s->pts, bytes);
        if (!p)
            return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory for far-field splats (%zu particles)", n);
        s->pts = p;
        s->have_pts = false;
        for (size_t i = 0; i < n; ++i) {
            uint32_t col[INSITU_COLOR_WORDS];
            insitu__point_words(sc->points, sc->set, i, p + INSITU_POINT_WORDS * i, col);
        }
        s->count = n;
        s->generation = sc->generation;
        s->have_pts = true;
    }
    if (!grow_scratch(s, n))
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory for far-field splats (%zu particles)", n);
    double limit = sc->far_distance / sc->scale; /* in scene units */
    size_t nf = 0, nn = 0, far_tree = 0, near_out = 0;
    for (size_t i = 0; i < n; ++i) {
        const float *p = &s->pts[4 * i];
        double dx = p[0] - sc->eye[0], dy = p[1] - sc->eye[1], dz = p[2] - sc->eye[2];
        double D = sqrt(dx * dx + dy * dy + dz * dz), r = p[3];
        bool out = i >= sc->far_from;
        if ((out || D > limit) && D > r * (1.0 + 1e-5)) {
            far_tree += !out;
            float fd = (float)D;
            uint32_t key;
            memcpy(&key, &fd, sizeof key);
            s->keys[nf] = key;
            s->order[nf] = (uint32_t)i;
            nf++;
        } else {
            near_out += out;
            s->near_idx[nn++] = (uint32_t)i;
        }
    }
    s->far_count = nf;
    s->near_count = nn;
    /* Only particles out of the tree are far, and none of them is near: the near ones are the
     * tree's very particles, so the raycast keeps walking it. */
    s->near_main = far_tree == 0 && near_out == 0;
    insitu_result res = INSITU_OK;
    if (nf > 0) {
        sort_far_to_near(s, nf);
        insitu__gl_clear_errors();
        res = upload(s, &s->order_ssbo, &s->order_cap, s->order, nf * sizeof *s->order, m);
        if (res == INSITU_OK && nn > 0 && !s->near_main)
            res = build_near_tree(s, sc, m);
    }
    if (res != INSITU_OK) {
        s->far_count = s->near_count = 0;
        return res;
    }
    s->made = true;
    s->made_generation = sc->generation;
    memcpy(s->made_eye, sc->eye, sizeof s->made_eye);
    s->made_distance = sc->far_distance;
    s->made_far_from = sc->far_from;
    s->made_leaf = sc->leaf_threshold;
    s->made_depth = sc->max_depth;
    s->build_ms = insitu__now_ms() - t0;
    return INSITU_OK;
}

double insitu__splat_build_ms(const insitu__splat *s)
{
    return s ? s->build_ms : 0;
}

size_t insitu__splat_far_count(const insitu__splat *s)
{
    return s ? s->far_count : 0;
}

size_t insitu__splat_near_count(const insitu__splat *s)
{
    return s ? s->near_count : 0;
}

insitu_result insitu__splat_draw(insitu__splat *s, const insitu__splat_scene *sc, const insitu__view *v,
                                 insitu__msg *m)
{
    if (s->far_count == 0)
        return INSITU_OK;
    insitu__gl_clear_errors();
    insitu_result res = ensure_program(s, m);
    if (res == INSITU_OK)
        res = ensure_fbo(s, v->width, v->height, m);
    if (res != INSITU_OK)
        return res;
    GLuint p = s->program;
    glProgramUniform2f(p, glGetUniformLocation(p, "u_resolution"), (float)v->width, (float)v->height);
    insitu__gl_uniform3(p, "u_eye", sc->eye);
    insitu__gl_uniform3(p, "u_right", v->right);
    insitu__gl_uniform3(p, "u_up", v->up);
    insitu__gl_uniform3(p, "u_forward", v->forward);
    insitu__gl_uniform1(p, "u_tan_half_fov", v->tan_half_fov);
    insitu__gl_uniform1(p, "u_aspect", v->aspect);
    insitu__gl_uniform1(p, "u_kappa", sc->kappa);
    static const float clear_color[4] = {0, 0, 0, 0}, clear_depth[4] = {3.4e38f, 0, 0, 0};
    glClearNamedFramebufferfv(s->fbo, GL_COLOR, 0, clear_color);
    glClearNamedFramebufferfv(s->fbo, GL_COLOR, 1, clear_depth);
    glBindFramebuffer(GL_DRAW_FRAMEBUFFER, s->fbo);
    glViewport(0, 0, v->width, v->height);
    glDisable(GL_DEPTH_TEST);
    glDisable(GL_CULL_FACE);
    glEnablei(GL_BLEND, 0);
    glBlendEquationi(0, GL_FUNC_ADD);
    glBlendFunci(0, GL_ONE, GL_ONE_MINUS_SRC_ALPHA);   /* premultiplied "over", back to front */
    glEnablei(GL_BLEND, 1);
    glBlendEquationi(1, GL_MIN);                       /* nearest far particle's depth */
    glUseProgram(p);
    glBindBufferBase(GL_SHADER_STORAGE_BUFFER, INSITU_BUF_POINTS, (GLuint)sc->points_buffer);
    glBindBufferBase(GL_SHADER_STORAGE_BUFFER, INSITU_BUF_COLORS, (GLuint)sc->colors_buffer);
    glBindBufferBase(GL_SHADER_STORAGE_BUFFER, INSITU_BUF_ORDER, s->order_ssbo);
    glBindVertexArray((GLuint)sc->vao);
    glDrawArrays(GL_TRIANGLES, 0, (GLsizei)(6 * s->far_count));
    glDisablei(GL_BLEND, 0);
    glDisablei(GL_BLEND, 1);
    glBlendEquationi(1, GL_FUNC_ADD);
    glMemoryBarrier(GL_TEXTURE_FETCH_BARRIER_BIT | GL_FRAMEBUFFER_BARRIER_BIT);
    glBindFramebuffer(GL_FRAMEBUFFER, 0);
    return insitu__gl_check("drawing far-field splats", m);
}

void insitu__splat_bind(const insitu__splat *s, unsigned program, int color_unit, int depth_unit)
{
    GLuint p = (GLuint)program;
    glBindTextureUnit((GLuint)color_unit, s->color_tex);
    glBindTextureUnit((GLuint)depth_unit, s->depth_tex);
    glProgramUniform1i(p, glGetUniformLocation(p, "u_splat_color"), color_unit);
    glProgramUniform1i(p, glGetUniformLocation(p, "u_splat_depth"), depth_unit);
    if (s->near_count > 0 && !s->near_main) {
        glProgramUniform3f(p, glGetUniformLocation(p, "u_oct_min"), (float)s->near_min[0], (float)s->near_min[1],
                           (float)s->near_min[2]);
        glProgramUniform1f(p, glGetUniformLocation(p, "u_oct_size"), (float)s->near_size);
    }
}

void insitu__splat_near_buffers(const insitu__splat *s, unsigned *nodes, unsigned *entries)
{
    if (s->near_count > 0 && !s->near_main) {
        *nodes = s->near_nodes;
        *entries = s->near_entries;
    }
}
