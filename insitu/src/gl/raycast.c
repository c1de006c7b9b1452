/* gl/raycast.c -- the GPU raycaster: one shader program per feature set, the grid texture and
 * transfer function, one full-screen pass per camera (cut into passes of a bounded loop
 * budget), readback. The particle buffers are particle_upload.c's; scene space is described
 * in renderer_int.h. */
#define _POSIX_C_SOURCE 200809L
#include "gl/renderer_int.h"
#include "gl/gl_util.h"
#include "gl/shaders.h"
#include "transfer.h"
#include "testing.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define LOCAL_MAX 32

int insitu__gl_explicit_flush = -1;

insitu_result insitu__renderer_create(insitu__renderer **out, insitu__msg *m)
{
    *out = NULL;
    insitu__renderer *r = calloc(1, sizeof *r);
    if (!r)
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory");
    r->grid_want_half = true;   /* the default preset's choice (balanced: hardware filter) */
    insitu__gl_clear_errors();
    glCreateVertexArrays(1, &r->vao);
    INSITU__GL_NEW(&r->gl_names, 1);
    const char *ren = (const char *)glGetString(GL_RENDERER);
    r->software = ren && (strstr(ren, "llvmpipe") || strstr(ren, "softpipe"));
    r->flush_explicit = insitu__gl_explicit_flush < 0 ? !r->software : insitu__gl_explicit_flush > 0;
    insitu__renderer_set_list_holes(r, -1);
    insitu_result res = insitu__gl_check("creating the vertex array", m);
    if (res != INSITU_OK) {
        free(r);
        return res;
    }
    *out = r;
    return INSITU_OK;
}

static void free_targets(insitu__renderer *r)
{
    if (r->fbo) {
        glDeleteFramebuffers(1, &r->fbo);
        INSITU__GL_GONE(&r->gl_names, 1);
    }
    if (r->counters) {
        glDeleteBuffers(1, &r->counters);
        INSITU__GL_GONE(&r->gl_names, 1);
    }
    r->counters = 0;
    for (int i = 0; i < 4; ++i)
        if (r->targets[i]) {
            glDeleteTextures(1, &r->targets[i]);
            INSITU__GL_GONE(&r->gl_names, 1);
        }
    r->fbo = 0;
    memset(r->targets, 0, sizeof r->targets);
    r->fb_w = r->fb_h = 0;
}

void insitu__renderer_destroy(insitu__renderer **rp)
{
    if (!rp || !*rp)
        return;
    insitu__renderer *r = *rp;
    for (int i = 0; i < r->program_count; ++i)
        glDeleteProgram(r->programs[i].id);
    if (r->grid_tex)
        glDeleteTextures(1, &r->grid_tex);
    if (r->tf_tex)
        glDeleteTextures(1, &r->tf_tex);
    insitu__renderer_free_particles(r);
    insitu__points_free(&r->pts);
    free_targets(r);
    insitu__splat_destroy(&r->splat);
    if (r->vao)
        glDeleteVertexArrays(1, &r->vao);
    free(r->scratch);
    free(r);
    *rp = NULL;
}

/* ------------------------------------------------------------------ programs */

static insitu_result get_program(insitu__renderer *r, unsigned key, GLuint *out, insitu__msg *m)
{
    for (int i = 0; i < r->program_count; ++i)
        if (r->programs[i].key == key) {
            *out = r->programs[i].id;
            return INSITU_OK;
        }
    char defs[512];
    snprintf(defs, sizeof defs, "%s%s%s%s%s%s%s%s#define POINT_MODE %u\n#define LOCAL_MAX %d\n#line 2\n",
             key & INSITU__F_GRID ? "#define HAS_GRID 1\n" : "",
             key & INSITU__F_GRID_INVALID ? "#define GRID_INVALID 1\n" : "",
             key & INSITU__F_EXACT ? "#define EXACT_FILTER 1\n" : "",
             key & INSITU__F_PARTICLES ? "#define HAS_PARTICLES 1\n" : "",
             key & INSITU__F_SORT ? "#define SORT 1\n" : "",
             key & INSITU__F_LAYERS ? "#define LAYERS 1\n" : "",
             key & INSITU__F_DEPTH ? "#define DEPTH 1\n" : "",
             key & INSITU__F_SPLATS ? "#define HAS_SPLATS 1\n" : "",
             (key >> INSITU__F_MODE_SHIFT) & 3u, LOCAL_MAX);
    insitu__fault fault = insitu__fault_now();
    if (fault == INSITU__FAULT_SHADER_COMPILE) /* the driver's compiler rejects the source */
        strcat(defs, "#error insitu fault injection: a fragment shader that does not compile\n");
    GLuint sh[3], p;
    int nsh = 0;
    long *names = &r->gl_names;
    /* vertex, fragment, and under the link fault a second fragment shader: the linker
     * rejects a program with two main()s */
    int want = fault == INSITU__FAULT_SHADER_LINK ? 3 : 2;
    insitu_result res = INSITU_OK;
    for (; nsh < want; ++nsh) {
        bool vert = nsh == 0;
        res = insitu__gl_compile(names, "", vert ? GL_VERTEX_SHADER : GL_FRAGMENT_SHADER,
                                 vert ? insitu__shader_raycast_vert : insitu__shader_raycast_frag,
                                 vert ? "#line 2\n" : defs, &sh[nsh], m);
        if (res != INSITU_OK)
            break;
    }
    if (res != INSITU_OK) {
        for (int i = 0; i < nsh; ++i)
            glDeleteShader(sh[i]);
        INSITU__GL_GONE(names, nsh);
        return res;
    }
    if ((res = insitu__gl_link(names, "raycast", sh, nsh, &p, m)) != INSITU_OK)
        return res;
    if (r->program_count == INSITU__MAX_PROGRAMS) {
        glDeleteProgram(r->programs[0].id);
        INSITU__GL_GONE(&r->gl_names, 1);
        memmove(r->programs, r->programs + 1, sizeof(insitu__program) * (INSITU__MAX_PROGRAMS - 1));
        r->program_count--;
    }
    r->programs[r->program_count].key = key;
    r->programs[r->program_count].id = p;
    r->program_count++;
    *out = p;
    return INSITU_OK;
}

/* ------------------------------------------------------------------ grid */

static double load_value(insitu_dtype t, const void *values, size_t i)
{
    if (t == INSITU_FLOAT64)
        return ((const double *)values)[i];
    return ((const float *)values)[i];
}

/* (Re)creates the grid texture when `realloc_tex` and fills it from r->scratch (the scaled
 * values, `comps` per node). GL errors are for the caller to check. */
static void grid_texture(insitu__renderer *r, const int64_t dims[3], size_t comps, bool half, bool realloc_tex)
{
    if (realloc_tex) {
        if (r->grid_tex) {
            glDeleteTextures(1, &r->grid_tex);
            INSITU__GL_GONE(&r->gl_names, 1);
        }
        glCreateTextures(GL_TEXTURE_3D, 1, &r->grid_tex);
        INSITU__GL_NEW(&r->gl_names, 1);
        glTextureStorage3D(r->grid_tex, 1, comps == 1 ? (half ? GL_R16F : GL_R32F) : GL_RG32F, (GLsizei)dims[0],
                           (GLsizei)dims[1], (GLsizei)dims[2]);
        glTextureParameteri(r->grid_tex, GL_TEXTURE_MIN_FILTER, GL_LINEAR);
        glTextureParameteri(r->grid_tex, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
        glTextureParameteri(r->grid_tex, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
        glTextureParameteri(r->grid_tex, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);
        glTextureParameteri(r->grid_tex, GL_TEXTURE_WRAP_R, GL_CLAMP_TO_EDGE);
    }
    glPixelStorei(GL_UNPACK_ALIGNMENT, 4);
    glTextureSubImage3D(r->grid_tex, 0, 0, 0, 0, (GLsizei)dims[0], (GLsizei)dims[1], (GLsizei)dims[2],
                        comps == 1 ? GL_RED : GL_RG, GL_FLOAT, r->scratch);
}

insitu_result insitu__renderer_set_grid(insitu__renderer *r, const insitu__grid_view *g,
                                        const insitu__transfer *tf, uint64_t *invalid_out,
                                        insitu__msg *m)
{
    size_t n = 1;
    for (int a = 0; a < 3; ++a)
        if (!insitu__mul_size(n, (size_t)g->dims[a], &n))
            return insitu__fail(m, INSITU_ERR_OVERFLOW, "grid dims overflow size_t");
    GLint max3d = 0;
    glGetIntegerv(GL_MAX_3D_TEXTURE_SIZE, &max3d);
    for (int a = 0; a < 3; ++a)
        if (g->dims[a] > max3d)
            return insitu__fail(m, INSITU_ERR_GL, "grid dims[%d] = %lld exceeds the GPU's 3D texture "
                                "limit of %d", a, (long long)g->dims[a], (int)max3d);
    /* Scale on the CPU (double), so the shader interpolates t, as the reference does. */
    uint64_t invalid = 0;
    for (size_t i = 0; i < n; ++i)
        if (!isfinite(load_value(g->dtype, g->values, i)))
            invalid++;
    size_t comps = invalid ? 2 : 1, need;
    if (!insitu__mul_size(n, comps, &need))
        return insitu__fail(m, INSITU_ERR_OVERFLOW, "grid too large");
    if (need > r->scratch_len) {
        float *s = realloc(r->scratch, need * sizeof(float));
        if (!s)
            return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory scaling the grid (%zu values)", n);
        r->scratch = s;
        r->scratch_len = need;
    }
    for (size_t i = 0; i < n; ++i) {
        double t;
        bool ok = insitu__transfer_scale(tf, load_value(g->dtype, g->values, i), &t);
        /* within half float's range: beyond 65504 colormap ranges every colour is saturated
         * (an interpolated value crosses the range's end within 1e-5 of a node) */
        t = fmin(fmax(t, -65504.0), 65504.0);
        if (comps == 1) {
            r->scratch[i] = (float)t;
        } else {
            r->scratch[2 * i] = ok ? (float)t : 0.0f;
            r->scratch[2 * i + 1] = ok ? 1.0f : 0.0f;
        }
    }
    insitu__gl_clear_errors();
    bool half = comps == 1 && r->grid_want_half;
    bool realloc_tex = !r->grid_tex || r->gdims[0] != g->dims[0] || r->gdims[1] != g->dims[1] ||
                       r->gdims[2] != g->dims[2] || r->grid_invalid != (invalid > 0) || r->grid_half != half;
    grid_texture(r, g->dims, comps, half, realloc_tex);
    if (!r->tf_tex) {
        glCreateTextures(GL_TEXTURE_1D, 1, &r->tf_tex);
        INSITU__GL_NEW(&r->gl_names, 1);
        glTextureStorage1D(r->tf_tex, 1, GL_RGBA32F, INSITU__TF_SIZE);
        glTextureParameteri(r->tf_tex, GL_TEXTURE_MIN_FILTER, GL_LINEAR);
        glTextureParameteri(r->tf_tex, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
        glTextureParameteri(r->tf_tex, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
    }
    float lut[INSITU__TF_SIZE * 4];
    insitu__transfer_lut(tf, INSITU__TF_SIZE, lut);
    glTextureSubImage1D(r->tf_tex, 0, 0, INSITU__TF_SIZE, GL_RGBA, GL_FLOAT, lut);
    insitu_result res = insitu__gl_check("uploading the grid", m);
    if (res != INSITU_OK) {
        if (r->grid_tex) {
            glDeleteTextures(1, &r->grid_tex);
            INSITU__GL_GONE(&r->gl_names, 1);
        }
        r->grid_tex = 0;
        r->has_grid = false;
        return res;
    }
    for (int a = 0; a < 3; ++a) {
        r->gdims[a] = g->dims[a];
        r->gorigin[a] = g->origin[a];
        r->gspacing[a] = g->spacing[a];
        r->glo[a] = g->origin[a] - 0.5 * g->spacing[a];
        r->ghi[a] = g->origin[a] + ((double)g->dims[a] - 0.5) * g->spacing[a];
    }
    r->grid_invalid = invalid > 0;
    r->grid_half = half;
    r->grid_bytes = n * (half ? 2 : comps * sizeof(float));
    r->has_grid = true;
    if (invalid_out)
        *invalid_out = invalid;
    return INSITU_OK;
}

insitu_result insitu__renderer_clear_grid(insitu__renderer *r)
{
    r->has_grid = false;
    return INSITU_OK;
}

/* ------------------------------------------------------------------ particles */

/* ------------------------------------------------------------------ drawing */

static insitu_result ensure_targets(insitu__renderer *r, int w, int h, unsigned layers, insitu__msg *m)
{
    if (r->fbo && r->fb_w == w && r->fb_h == h && r->fb_layers == layers)
        return INSITU_OK;
    free_targets(r);
    glCreateFramebuffers(1, &r->fbo);
    INSITU__GL_NEW(&r->gl_names, 1);
    glNamedFramebufferParameteri(r->fbo, GL_FRAMEBUFFER_DEFAULT_WIDTH, w);
    glNamedFramebufferParameteri(r->fbo, GL_FRAMEBUFFER_DEFAULT_HEIGHT, h);
    int n = (layers & (INSITU__LAYER_GRID | INSITU__LAYER_POINTS)) ? 4 : 2;
    for (int i = 0; i < n; ++i) {
        glCreateTextures(GL_TEXTURE_2D, 1, &r->targets[i]);
        INSITU__GL_NEW(&r->gl_names, 1);
        glTextureStorage2D(r->targets[i], 1, GL_RGBA32F, w, h);
    }
    glCreateBuffers(1, &r->counters);
    INSITU__GL_NEW(&r->gl_names, 1);
    glNamedBufferStorage(r->counters, 2 * sizeof(GLuint), NULL, GL_DYNAMIC_STORAGE_BIT);
    insitu_result res = insitu__gl_check_framebuffer(r->fbo, "creating the ray state images", "", w, h, m);
    if (res != INSITU_OK) {
        free_targets(r);
        return res;
    }
    r->fb_w = w;
    r->fb_h = h;
    r->fb_layers = layers;
    return INSITU_OK;
}

/* The hybrid mode (gl/splat.c): with [render] far_field_distance finite, classify this
 * view's particles, and if any are far, draw them as splats first and have the raycast
 * composite that layer (HAS_SPLATS) while it walks an octree of the near particles only
 * (gl/splat.c binds it in place of the full one); with no near particle left, the raycast
 * holds no particle code at all. Nothing runs and no code is compiled when none is far. */
static insitu_result far_field_pass(insitu__renderer *r, const insitu__view *v, const insitu__render_settings *rs,
                                    unsigned *key, insitu__msg *m)
{
    r->last_splats = 0;
    /* particles far outside the rest (points/outliers.c) are always splats */
    size_t far_from = r->pts.far_n > 0 && r->uploaded == &r->pts.far_set ? r->pts.far_bulk : r->particle_count;
    if (!r->has_particles || r->particle_count == 0 ||
        (!(rs->far_field_distance < INFINITY) && far_from >= r->particle_count))
        return INSITU_OK;
    insitu_result res = INSITU_OK;
    if (!r->splat && (res = insitu__splat_create(&r->splat, m)) != INSITU_OK)
        return res;
    insitu__splat_scene sc;
    memset(&sc, 0, sizeof sc);
    sc.count = r->particle_count;
    sc.generation = r->particle_generation;
    sc.points_buffer = r->ssbo[INSITU_BUF_POINTS];
    sc.colors_buffer = r->ssbo[INSITU_BUF_COLORS];
    sc.points = &r->pts;       /* the classification's centres: the words of what was uploaded */
    sc.set = r->uploaded;
    sc.vao = r->vao;
    for (int a = 0; a < 3; ++a)
        sc.eye[a] = (v->eye[a] - r->pts.root_min[a]) / r->pts.root_size;
    sc.scale = r->pts.root_size;
    sc.kappa = r->kappa;
    sc.far_distance = rs->far_field_distance;
    sc.far_from = far_from;
    sc.leaf_threshold = r->pts.tree_threshold;   /* the near octree's: auto's pick too */
    sc.max_depth = rs->max_depth;
    sc.build_threads = rs->build_threads;
    if ((res = insitu__splat_prepare(r->splat, &sc, m)) != INSITU_OK)
        return res;
    size_t nfar = insitu__splat_far_count(r->splat);
    if (nfar == 0)
        return INSITU_OK;
    if ((res = insitu__splat_draw(r->splat, &sc, v, m)) != INSITU_OK)
        return res;
    r->last_splats = nfar;
    *key |= INSITU__F_SPLATS;
    if (insitu__splat_near_count(r->splat) == 0)
        *key &= ~(INSITU__F_PARTICLES | INSITU__F_SORT | (3u << INSITU__F_MODE_SHIFT));
    return INSITU_OK;
}

/* Rows a band of the readback holds: at most INSITU__READBACK_BAND bytes of RGBA floats a
 * band (at least one row, at most the frame). */
enum { INSITU__READBACK_BAND = 32 << 20 };
static int readback_band_rows(int width, int height)
{
    size_t row = (size_t)(width > 0 ? width : 1) * 4 * sizeof(float);
    size_t rows = INSITU__READBACK_BAND / row;
    if (rows < 1)
        rows = 1;
    return rows < (size_t)height ? (int)rows : height;
}

size_t insitu__renderer_readback_bytes(int width, int height)
{
    return 2 * (size_t)readback_band_rows(width, height) * (size_t)(width > 0 ? width : 1) * 4 * sizeof(float);
}

insitu_result insitu__renderer_draw(insitu__renderer *r, const insitu__view *v,
                                    const insitu__render_settings *rs, unsigned layers,
                                    insitu__frame *frame, insitu__msg *m)
{
    if (!r->has_grid && !r->has_particles) {
        size_t px = (size_t)v->width * (size_t)v->height;
        memset(frame->rgba, 0, px * 4 * sizeof(float));
        if (frame->grid_rgba) memset(frame->grid_rgba, 0, px * 4 * sizeof(float));
        if (frame->points_rgba) memset(frame->points_rgba, 0, px * 4 * sizeof(float));
        if (frame->depth)
            for (size_t i = 0; i < px; ++i)
                frame->depth[i] = 3.4e38f;
        return INSITU_OK;
    }
    if (!frame->grid_rgba && !frame->points_rgba)
        layers &= ~(unsigned)(INSITU__LAYER_GRID | INSITU__LAYER_POINTS);
    if (!frame->depth)
        layers &= ~(unsigned)INSITU__LAYER_Z;
    unsigned key = 0;
    if (r->has_grid) {
        key |= INSITU__F_GRID;
        if (r->grid_invalid) key |= INSITU__F_GRID_INVALID;
    }
    if (rs->exact_filter) key |= INSITU__F_EXACT;
    r->grid_want_half = !rs->exact_filter;
    if (r->has_grid && !r->grid_invalid && r->grid_half != r->grid_want_half) {
        insitu__gl_clear_errors();
        grid_texture(r, r->gdims, 1, r->grid_want_half, true);
        insitu_result gr = insitu__gl_check("uploading the grid", m);
        if (gr != INSITU_OK)
            return gr;
        r->grid_half = r->grid_want_half;
        r->grid_bytes = (size_t)(r->gdims[0] * r->gdims[1] * r->gdims[2]) * (r->grid_half ? 2 : 4);
    }
    if (r->has_particles) {
        key |= INSITU__F_PARTICLES | ((unsigned)rs->point_mode << INSITU__F_MODE_SHIFT);
        if (rs->sort) key |= INSITU__F_SORT;
    }
    if (layers & (INSITU__LAYER_GRID | INSITU__LAYER_POINTS)) key |= INSITU__F_LAYERS;
    if (layers & INSITU__LAYER_Z) key |= INSITU__F_DEPTH;
    GLuint prog = 0;
    insitu__gl_clear_errors();
    insitu_result res = far_field_pass(r, v, rs, &key, m);
    if (res != INSITU_OK)
        return res;
    res = get_program(r, key, &prog, m);
    if (res != INSITU_OK)
        return res;
    res = ensure_targets(r, v->width, v->height, layers, m);
    if (res != INSITU_OK)
        return res;

    /* Scene space. */
    double origin[3], scale;
    if (r->has_particles) {
        memcpy(origin, r->pts.root_min, sizeof origin);
        scale = r->pts.root_size;
    } else {
        memcpy(origin, r->glo, sizeof origin);
        scale = fmax(r->ghi[0] - r->glo[0], fmax(r->ghi[1] - r->glo[1], r->ghi[2] - r->glo[2]));
    }
    double inv = 1.0 / scale;
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    double eye[3];
    for (int a = 0; a < 3; ++a) {
        eye[a] = (v->eye[a] - origin[a]) * inv;
        if (r->has_grid) {
            lo[a] = fmin(lo[a], (r->glo[a] - origin[a]) * inv);
            hi[a] = fmax(hi[a], (r->ghi[a] - origin[a]) * inv);
        }
        if (r->has_particles) {
            lo[a] = fmin(lo[a], 0.0);
            hi[a] = fmax(hi[a], 1.0);
        }
    }
    glUseProgram(prog);
    glProgramUniform2f(prog, glGetUniformLocation(prog, "u_resolution"), (float)v->width, (float)v->height);
    insitu__gl_uniform3(prog, "u_eye", eye);
    insitu__gl_uniform3(prog, "u_right", v->right);
    insitu__gl_uniform3(prog, "u_up", v->up);
    insitu__gl_uniform3(prog, "u_forward", v->forward);
    insitu__gl_uniform1(prog, "u_tan_half_fov", v->tan_half_fov);
    insitu__gl_uniform1(prog, "u_aspect", v->aspect);
    insitu__gl_uniform1(prog, "u_termination", rs->termination);
    insitu__gl_uniform1(prog, "u_world_scale", scale);
    insitu__gl_uniform3(prog, "u_scene_lo", lo);
    insitu__gl_uniform3(prog, "u_scene_hi", hi);
    double step;
    if (rs->step_world > 0) {
        step = rs->step_world;
    } else if (r->has_grid) {
        step = rs->step_voxels * fmin(r->gspacing[0], fmin(r->gspacing[1], r->gspacing[2]));
    } else {
        step = scale; /* no grid: steps come from the particles alone */
    }
    insitu__gl_uniform1(prog, "u_step", step * inv);
    if (r->has_grid) {
        double glo[3], ghi[3], gor[3], gis[3], gd[3];
        for (int a = 0; a < 3; ++a) {
            glo[a] = (r->glo[a] - origin[a]) * inv;
            ghi[a] = (r->ghi[a] - origin[a]) * inv;
            gor[a] = (r->gorigin[a] - origin[a]) * inv;
            gis[a] = scale / r->gspacing[a];
            gd[a] = (double)r->gdims[a];
        }
        insitu__gl_uniform3(prog, "u_grid_lo", glo);
        insitu__gl_uniform3(prog, "u_grid_hi", ghi);
        insitu__gl_uniform3(prog, "u_grid_origin", gor);
        insitu__gl_uniform3(prog, "u_grid_inv_spacing", gis);
        insitu__gl_uniform3(prog, "u_grid_dims", gd);
        insitu__gl_uniform1(prog, "u_tf_size", INSITU__TF_SIZE);
        glBindTextureUnit(INSITU_TEX_GRID, r->grid_tex);
        glBindTextureUnit(INSITU_TEX_TF, r->tf_tex);
    }
    if (r->has_particles) {
        double zero[3] = {0, 0, 0};
        insitu__gl_uniform3(prog, "u_oct_min", zero);
        insitu__gl_uniform1(prog, "u_oct_size", 1.0);
        insitu__gl_uniform1(prog, "u_kappa", r->kappa);
        insitu__gl_uniform1(prog, "u_particle_step", rs->particle_step);
    }
    if (key & INSITU__F_SPLATS)
        insitu__splat_bind(r->splat, prog, INSITU_TEX_SPLAT_COLOR, INSITU_TEX_SPLAT_DEPTH);
    if (r->has_particles) {
        /* attached every draw: the buffers are replaced when they grow, and the splats swap
         * in their near octree */
        static const GLenum formats[4] = {GL_RG32UI, GL_R32UI, GL_RGBA32F, GL_RG32UI};
        GLuint src[4] = {r->ssbo[INSITU_BUF_NODES], r->ssbo[INSITU_BUF_ENTRIES], r->ssbo[INSITU_BUF_POINTS],
                         r->ssbo[INSITU_BUF_COLORS]};
        if (key & INSITU__F_SPLATS)
            insitu__splat_near_buffers(r->splat, &src[0], &src[1]);
        for (int i = 0; i < 4; ++i) {
            if (!r->tbo[i]) {
                glCreateTextures(GL_TEXTURE_BUFFER, 1, &r->tbo[i]);
                INSITU__GL_NEW(&r->gl_names, 1);
            }
            glTextureBuffer(r->tbo[i], formats[i], src[i]);
            glBindTextureUnit((GLuint)(INSITU_TEX_NODES + i), r->tbo[i]);  /* .. INSITU_TEX_COLORS */
        }
    }
    int nimg = (key & INSITU__F_LAYERS) ? 4 : 2;
    for (int i = 0; i < nimg; ++i)
        glBindImageTexture((GLuint)(INSITU_IMG_STATE0 + i), r->targets[i], 0, GL_FALSE, 0, GL_READ_WRITE,
                           GL_RGBA32F);
    glBindBufferBase(GL_ATOMIC_COUNTER_BUFFER, INSITU_ATOMIC_COUNTERS, r->counters);
    glProgramUniform1i(prog, glGetUniformLocation(prog, "u_budget"), r->budget);
    glBindFramebuffer(GL_DRAW_FRAMEBUFFER, r->fbo);
    glViewport(0, 0, v->width, v->height);
    glDisable(GL_DEPTH_TEST);
    glDisable(GL_BLEND);
    glBindVertexArray(r->vao);
    /* Passes until every ray is done; each pass goes on where the last one stopped. */
    GLuint counts[2] = {0, 0};
    int pass = 0;
    for (;; ++pass) {
        static const GLuint zero[2] = {0, 0};
        glNamedBufferSubData(r->counters, 0, sizeof zero, zero);
        glProgramUniform1i(prog, glGetUniformLocation(prog, "u_first_pass"), pass == 0);
        glDrawArrays(GL_TRIANGLES, 0, 3);
        glMemoryBarrier(GL_SHADER_IMAGE_ACCESS_BARRIER_BIT | GL_ATOMIC_COUNTER_BARRIER_BIT |
                        GL_BUFFER_UPDATE_BARRIER_BIT | GL_TEXTURE_UPDATE_BARRIER_BIT);
        glGetNamedBufferSubData(r->counters, 0, sizeof counts, counts);
        if (counts[0] == 0 || counts[1] > 0 || pass >= 100000)
            break;
    }
    r->last_passes = pass + 1;
    glBindFramebuffer(GL_FRAMEBUFFER, 0);
    res = insitu__gl_check("raycasting", m);
    if (res != INSITU_OK)
        return res;
    if (counts[1] > 0)
        return insitu__fail(m, INSITU_ERR_GL,
                            "%u rays need more than %d shader loop iterations in one step (an octree leaf "
                            "with about that many overlapping particles); this driver cannot run that",
                            counts[1], r->budget);
    if (counts[0] > 0)
        return insitu__fail(m, INSITU_ERR_GL, "%u rays unfinished after %d passes", counts[0], pass + 1);
    /* Read back in bands of rows (insitu__renderer_readback_bytes): one call's size is a
     * GLsizei, and a whole 16384x16384 RGBA float image is 4 GiB. Frames up to 2 million
     * pixels are one band. */
    int w = v->width, h = v->height;
    size_t row_floats = (size_t)w * 4;
    int band = readback_band_rows(w, h);
    float *tmp = malloc((size_t)band * row_floats * sizeof(float) * 2);
    if (!tmp)
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory reading back %dx%d", v->width, v->height);
    float *st1 = tmp + (size_t)band * row_floats;
    glPixelStorei(GL_PACK_ALIGNMENT, 4);
    double samples = 0.0;
    float *outs[2] = {frame->grid_rgba, frame->points_rgba};
    for (int y0 = 0; y0 < h; y0 += band) { /* GL rows go bottom up; frames top down */
        int n = h - y0 < band ? h - y0 : band;
        GLsizei bytes = (GLsizei)((size_t)n * row_floats * sizeof(float));
        glGetTextureSubImage(r->targets[0], 0, 0, y0, 0, w, n, 1, GL_RGBA, GL_FLOAT, bytes, tmp);
        glGetTextureSubImage(r->targets[1], 0, 0, y0, 0, w, n, 1, GL_RGBA, GL_FLOAT, bytes, st1);
        for (int j = 0; j < n; ++j) {
            int y = h - 1 - (y0 + j);
            const float *src = tmp + (size_t)j * row_floats;
            const float *s1 = st1 + (size_t)j * row_floats;
            float *dst = frame->rgba + (size_t)y * row_floats;
            for (int x = 0; x < w; ++x) {
                samples += floor(0.5 * s1[4 * x + 3]);   /* w = 2 * samples + splat done */
                dst[4 * x] = src[4 * x];
                dst[4 * x + 1] = src[4 * x + 1];
                dst[4 * x + 2] = src[4 * x + 2];
                dst[4 * x + 3] = 1.0f - src[4 * x + 3];
                if (key & INSITU__F_DEPTH)
                    frame->depth[(size_t)y * (size_t)w + (size_t)x] = s1[4 * x + 2];
            }
        }
        if (key & INSITU__F_LAYERS) {
            for (int k = 0; k < 2; ++k) {
                if (!outs[k])
                    continue;
                glGetTextureSubImage(r->targets[2 + k], 0, 0, y0, 0, w, n, 1, GL_RGBA, GL_FLOAT, bytes, tmp);
                for (int j = 0; j < n; ++j)
                    memcpy(outs[k] + (size_t)(h - 1 - (y0 + j)) * row_floats, tmp + (size_t)j * row_floats,
                           row_floats * sizeof(float));
            }
        }
    }
    r->last_samples = samples / ((double)w * (double)h);
    free(tmp);
    return insitu__gl_check("reading the frame back", m);
}

/* How updates edit the leaf lists (octree/, HOLES and DENSE LISTS). Dense lists are edited
 * as sets (the shader's ORDER-FREE LISTS), a word an edit: at 1% of 150,000 particles moved
 * 2.5% of a rebuild's bytes, lists with holes 6% (an addition moves words to the nearest hole
 * to keep its list sorted), and a frame reads the holes too (5-7% slower on llvmpipe). So auto
 * is dense on every device; holes stay a setting. The loop budget follows: llvmpipe (and
 * softpipe) end a shader invocation's loops after 65535 iterations in all, silently, and an
 * invocation is a 4x4 block whose lanes' divergent loops add up (measured: two branches of 40000 iterations each come to 65535). So each ray gets
 * 65535 / 16 iterations per pass and goes on in the next; with holes a fifth less, since the
 * shader goes through holes (at most a quarter of a list's particles) without counting them,
 * so that a pass ends where it would on a fresh build's tree. GPUs get a generous budget that
 * still keeps one pass short enough for display watchdogs. */
void insitu__renderer_set_list_holes(insitu__renderer *r, int on)
{
    if (!r)
        return;
    r->holes = on > 0;
    if (!r->budget_pinned)
        r->budget = !r->software ? 4000000 : r->holes ? 65535 / 20 - 64 : 65535 / 16 - 64;
}

bool insitu__renderer_list_holes(const insitu__renderer *r)
{
    return r && r->holes;
}
