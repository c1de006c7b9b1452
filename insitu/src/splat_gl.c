/* splat_gl.c -- far-field splats, the paper's hybrid two-pass mode (Sec. 3.2, end; Fig. 6).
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
 * One classification serves both passes: a bit per particle (SSBO binding 4) that the
 * raycast tests to skip far particles, and the sorted list of far ones (binding 5) that the
 * splat pass draws, both made here from the same test in double. A particle whose sphere
 * holds the eye is always near (no quad can cover it; the raycast handles it exactly).
 *
 * The classification needs the particles' positions on the CPU. They are read back once per
 * particle upload from the raycast's own point buffer (binding 2, scene space), so the
 * splats use exactly the numbers the raycast uses, and nothing is kept when far-field
 * splats are off. */
#define _POSIX_C_SOURCE 200809L
#include "internal.h"

#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>

#include <math.h>
#include <stdlib.h>
#include <string.h>

struct insitu__splat {
    GLuint program;
    GLuint fbo, color_tex, depth_tex;
    int w, h;
    GLuint bits_ssbo, order_ssbo;
    size_t bits_cap, order_cap;        /* bytes */
    /* CPU copy of the point buffer (centre, radius in scene space) */
    float *pts;
    size_t count;
    uint64_t generation;
    bool have_pts;
    /* per-view scratch */
    uint32_t *bits;
    uint32_t *order, *order_tmp;
    uint32_t *keys, *keys_tmp;
    size_t scratch_cap;
    size_t far_count, near_count;
};

static insitu_result gl_check(const char *what, insitu__msg *m)
{
    GLenum e = glGetError(), first = e;
    while (e != GL_NO_ERROR)
        e = glGetError();
    if (first == GL_NO_ERROR)
        return INSITU_OK;
    if (first == GL_OUT_OF_MEMORY)
        return insitu__fail(m, INSITU_ERR_GL, "%s: the GPU is out of memory (GL_OUT_OF_MEMORY)", what);
    return insitu__fail(m, INSITU_ERR_GL, "%s: OpenGL error 0x%04x", what, (unsigned)first);
}

insitu_result insitu__splat_create(insitu__splat **out, insitu__msg *m)
{
    *out = calloc(1, sizeof **out);
    if (!*out)
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory");
    return INSITU_OK;
}

static void free_fbo(insitu__splat *s)
{
    if (s->fbo)
        glDeleteFramebuffers(1, &s->fbo);
    if (s->color_tex)
        glDeleteTextures(1, &s->color_tex);
    if (s->depth_tex)
        glDeleteTextures(1, &s->depth_tex);
    s->fbo = s->color_tex = s->depth_tex = 0;
    s->w = s->h = 0;
}

void insitu__splat_destroy(insitu__splat **sp)
{
    if (!sp || !*sp)
        return;
    insitu__splat *s = *sp;
    free_fbo(s);
    if (s->program)
        glDeleteProgram(s->program);
    if (s->bits_ssbo)
        glDeleteBuffers(1, &s->bits_ssbo);
    if (s->order_ssbo)
        glDeleteBuffers(1, &s->order_ssbo);
    free(s->pts);
    free(s->bits);
    free(s->order);
    free(s->order_tmp);
    free(s->keys);
    free(s->keys_tmp);
    free(s);
    *sp = NULL;
}

static insitu_result compile(GLenum type, const char *src, GLuint *out, insitu__msg *m)
{
    GLuint sh = glCreateShader(type);
    glShaderSource(sh, 1, &src, NULL);
    glCompileShader(sh);
    GLint ok = 0;
    glGetShaderiv(sh, GL_COMPILE_STATUS, &ok);
    if (!ok) {
        char log[1024] = "";
        glGetShaderInfoLog(sh, sizeof log, NULL, log);
        glDeleteShader(sh);
        return insitu__fail(m, INSITU_ERR_GL, "splat %s shader does not compile: %s",
                            type == GL_VERTEX_SHADER ? "vertex" : "fragment", log);
    }
    *out = sh;
    return INSITU_OK;
}

static insitu_result ensure_program(insitu__splat *s, insitu__msg *m)
{
    if (s->program)
        return INSITU_OK;
    GLuint vs, fs;
    insitu_result res = compile(GL_VERTEX_SHADER, insitu__shader_splat_vert, &vs, m);
    if (res != INSITU_OK)
        return res;
    res = compile(GL_FRAGMENT_SHADER, insitu__shader_splat_frag, &fs, m);
    if (res != INSITU_OK) {
        glDeleteShader(vs);
        return res;
    }
    GLuint p = glCreateProgram();
    glAttachShader(p, vs);
    glAttachShader(p, fs);
    glLinkProgram(p);
    glDeleteShader(vs);
    glDeleteShader(fs);
    GLint ok = 0;
    glGetProgramiv(p, GL_LINK_STATUS, &ok);
    if (!ok) {
        char log[1024] = "";
        glGetProgramInfoLog(p, sizeof log, NULL, log);
        glDeleteProgram(p);
        return insitu__fail(m, INSITU_ERR_GL, "splat program does not link: %s", log);
    }
    s->program = p;
    return INSITU_OK;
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
    glTextureStorage2D(s->depth_tex, 1, GL_R32F, w, h);
    glNamedFramebufferTexture(s->fbo, GL_COLOR_ATTACHMENT0, s->color_tex, 0);
    glNamedFramebufferTexture(s->fbo, GL_COLOR_ATTACHMENT1, s->depth_tex, 0);
    static const GLenum bufs[2] = {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1};
    glNamedFramebufferDrawBuffers(s->fbo, 2, bufs);
    GLenum st = glCheckNamedFramebufferStatus(s->fbo, GL_FRAMEBUFFER);
    insitu_result res = gl_check("creating the splat framebuffer", m);
    if (res == INSITU_OK && st != GL_FRAMEBUFFER_COMPLETE)
        res = insitu__fail(m, INSITU_ERR_GL, "splat framebuffer of %dx%d incomplete (0x%04x)", w, h, (unsigned)st);
    if (res != INSITU_OK) {
        free_fbo(s);
        return res;
    }
    s->w = w;
    s->h = h;
    return INSITU_OK;
}

static insitu_result upload(GLuint *buf, size_t *cap, const void *data, size_t bytes, insitu__msg *m)
{
    if (bytes == 0)
        bytes = 4; /* an empty buffer cannot be bound */
    if (!*buf || *cap < bytes) {
        if (*buf)
            glDeleteBuffers(1, buf);
        glCreateBuffers(1, buf);
        glNamedBufferData(*buf, (GLsizeiptr)bytes, NULL, GL_DYNAMIC_DRAW);
        *cap = bytes;
    }
    if (data)
        glNamedBufferSubData(*buf, 0, (GLsizeiptr)bytes, data);
    return gl_check("uploading the far-field lists", m);
}

static bool grow_scratch(insitu__splat *s, size_t n)
{
    if (n <= s->scratch_cap)
        return true;
    size_t words = n / 32 + 1;
    uint32_t *b = realloc(s->bits, words * sizeof *b);
    if (b) s->bits = b;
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

insitu_result insitu__splat_prepare(insitu__splat *s, const insitu__splat_scene *sc, insitu__msg *m)
{
    s->far_count = s->near_count = 0;
    size_t n = sc->count;
    if (n == 0 || !(sc->far_distance < INFINITY))
        return INSITU_OK;
    if (n > UINT32_MAX)
        return insitu__fail(m, INSITU_ERR_OVERFLOW, "too many particles for far-field splats");
    if (!s->have_pts || s->generation != sc->generation || s->count != n) {
        size_t bytes;
        if (!insitu__mul_size(n, 4 * sizeof(float), &bytes))
            return insitu__fail(m, INSITU_ERR_OVERFLOW, "too many particles");
        float *p = realloc(s->pts, bytes);
        if (!p)
            return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory for far-field splats (%zu particles)", n);
        s->pts = p;
        while (glGetError() != GL_NO_ERROR)
            ;
        glGetNamedBufferSubData((GLuint)sc->points_buffer, 0, (GLsizeiptr)bytes, p);
        insitu_result res = gl_check("reading the point buffer back for far-field splats", m);
        if (res != INSITU_OK)
            return res;
        s->count = n;
        s->generation = sc->generation;
        s->have_pts = true;
    }
    if (!grow_scratch(s, n))
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory for far-field splats (%zu particles)", n);
    size_t words = (n + 31) / 32;
    memset(s->bits, 0, words * sizeof *s->bits);
    double limit = sc->far_distance / sc->scale; /* in scene units */
    size_t nf = 0;
    for (size_t i = 0; i < n; ++i) {
        const float *p = &s->pts[4 * i];
        double dx = p[0] - sc->eye[0], dy = p[1] - sc->eye[1], dz = p[2] - sc->eye[2];
        double D = sqrt(dx * dx + dy * dy + dz * dz), r = p[3];
        if (D > limit && D > r * (1.0 + 1e-5)) {
            s->bits[i >> 5] |= UINT32_C(1) << (i & 31);
            float fd = (float)D;
            uint32_t key;
            memcpy(&key, &fd, sizeof key);
            s->keys[nf] = key;
            s->order[nf] = (uint32_t)i;
            nf++;
        }
    }
    s->far_count = nf;
    s->near_count = n - nf;
    if (nf == 0)
        return INSITU_OK;
    sort_far_to_near(s, nf);
    while (glGetError() != GL_NO_ERROR)
        ;
    insitu_result res = upload(&s->bits_ssbo, &s->bits_cap, s->bits, words * sizeof *s->bits, m);
    if (res == INSITU_OK)
        res = upload(&s->order_ssbo, &s->order_cap, s->order, nf * sizeof *s->order, m);
    if (res != INSITU_OK)
        s->far_count = 0;
    return res;
}

size_t insitu__splat_far_count(const insitu__splat *s)
{
    return s ? s->far_count : 0;
}

size_t insitu__splat_near_count(const insitu__splat *s)
{
    return s ? s->near_count : 0;
}

static void uniform3(GLuint p, const char *name, const double v[3])
{
    glProgramUniform3f(p, glGetUniformLocation(p, name), (float)v[0], (float)v[1], (float)v[2]);
}

static void uniform1(GLuint p, const char *name, double v)
{
    glProgramUniform1f(p, glGetUniformLocation(p, name), (float)v);
}

insitu_result insitu__splat_draw(insitu__splat *s, const insitu__splat_scene *sc, const insitu__view *v,
                                 insitu__msg *m)
{
    if (s->far_count == 0)
        return INSITU_OK;
    while (glGetError() != GL_NO_ERROR)
        ;
    insitu_result res = ensure_program(s, m);
    if (res == INSITU_OK)
        res = ensure_fbo(s, v->width, v->height, m);
    if (res != INSITU_OK)
        return res;
    GLuint p = s->program;
    glProgramUniform2f(p, glGetUniformLocation(p, "u_resolution"), (float)v->width, (float)v->height);
    uniform3(p, "u_eye", sc->eye);
    uniform3(p, "u_right", v->right);
    uniform3(p, "u_up", v->up);
    uniform3(p, "u_forward", v->forward);
    uniform1(p, "u_tan_half_fov", v->tan_half_fov);
    uniform1(p, "u_aspect", v->aspect);
    uniform1(p, "u_kappa", sc->kappa);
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
    glBindBufferBase(GL_SHADER_STORAGE_BUFFER, 2, (GLuint)sc->points_buffer);
    glBindBufferBase(GL_SHADER_STORAGE_BUFFER, 3, (GLuint)sc->colors_buffer);
    glBindBufferBase(GL_SHADER_STORAGE_BUFFER, 5, s->order_ssbo);
    glBindVertexArray((GLuint)sc->vao);
    glDrawArraysInstanced(GL_TRIANGLE_STRIP, 0, 4, (GLsizei)s->far_count);
    glDisablei(GL_BLEND, 0);
    glDisablei(GL_BLEND, 1);
    glBlendEquationi(1, GL_FUNC_ADD);
    glMemoryBarrier(GL_TEXTURE_FETCH_BARRIER_BIT | GL_FRAMEBUFFER_BARRIER_BIT);
    glBindFramebuffer(GL_FRAMEBUFFER, 0);
    return gl_check("drawing far-field splats", m);
}

void insitu__splat_bind(const insitu__splat *s, unsigned program, int color_unit, int depth_unit)
{
    GLuint p = (GLuint)program;
    glBindTextureUnit((GLuint)color_unit, s->color_tex);
    glBindTextureUnit((GLuint)depth_unit, s->depth_tex);
    glProgramUniform1i(p, glGetUniformLocation(p, "u_splat_color"), color_unit);
    glProgramUniform1i(p, glGetUniformLocation(p, "u_splat_depth"), depth_unit);
    glBindBufferBase(GL_SHADER_STORAGE_BUFFER, 4, s->bits_ssbo);
}
