/* render_gl.c -- the GPU raycaster: uploads (grid texture, transfer function, octree
 * buffers), one shader program per feature set, one full-screen pass per camera, readback.
 *
 * Scene space: world coordinates shifted and scaled in double on the CPU so that the shader
 * works on numbers near [0,1] in float. With particles it is the octree's root cube
 * (p_scene = (p - root_min) / root_size), so a particle at 1e9 with radius 1e-3 keeps its
 * precision; without particles it is the grid's box. */
#define _POSIX_C_SOURCE 200809L
#include "internal.h"

#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>

#include <math.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define TF_SIZE 4096
#define MAX_PROGRAMS 32
#define LOCAL_MAX 32

enum { /* program feature bits */
    F_GRID = 1u << 0, F_GRID_INVALID = 1u << 1, F_EXACT = 1u << 2, F_PARTICLES = 1u << 3,
    F_SORT = 1u << 4, F_LAYERS = 1u << 5, F_DEPTH = 1u << 6, F_SPLATS = 1u << 7,
    F_MODE_SHIFT = 8 /* two bits of point mode */
};

typedef struct program {
    unsigned key;
    GLuint id;
} program;

struct insitu__renderer {
    GLuint vao;
    program programs[MAX_PROGRAMS];
    int program_count;
    /* grid */
    bool has_grid;
    GLuint grid_tex, tf_tex;
    int64_t gdims[3];
    bool grid_invalid;         /* texture is RG: (t * valid, valid) */
    /* R16F instead of R32F (grids without invalid values): half the texture, and on llvmpipe,
     * whose trilinear fetches wait on memory, 8% of the paper scene's frame at balanced (its
     * RMSE moved by 3e-8: t keeps 11 bits, the LUT itself has 4096 entries). Chosen per draw
     * (not with exact_filter); set_grid uploads in the last draw's choice. */
    bool grid_half, grid_want_half;
    double glo[3], ghi[3];     /* world box of the cells */
    double gorigin[3], gspacing[3];
    float *scratch;
    size_t scratch_len;
    size_t grid_bytes;
    /* particles */
    bool has_particles;
    insitu__octree *tree;
    GLuint ssbo[4];
    size_t ssbo_bytes[4];      /* capacity of each buffer */
    /* Buffer textures over the same four buffers (or the far-field splats' near octree),
     * what the raycast reads them through: on llvmpipe a texel fetch is one gather and an
     * SSBO load a per-lane loop (measured on the paper scene at balanced: 5% faster). */
    GLuint tbo[4];
    double root_min[3], root_size;
    double kappa;
    /* Slots (see set_particles): the uploaded particles in slot order, what the tree indexes. */
    insitu__particle_set slots, scratch_set;  /* owned arrays; scratch_set: the next step's */
    size_t slots_cap, scratch_cap;
    uint32_t *slot_src, *scratch_src;         /* slot -> index in the set handed over */
    int64_t *slot_id, *scratch_id;            /* slot -> id, when matched by id */
    bool slots_valid, slots_by_id;
    bool copy_points;          /* tests: a rebuild's point words through memory of our own */
    bool fresh_builds;         /* bench: rebuilds in memory of their own (no BUILD REUSE) */
    insitu__update_policy policy;
    int tree_threshold, tree_depth;
    int tree_asked;            /* the settings' leaf_threshold (0: auto) the tree was made for */
    size_t auto_count;         /* auto: the particle count it picked tree_threshold at */
    double ms_per_moved, ms_per_particle;     /* running estimates: update, rebuild */
    int rebuilds_by_estimate;  /* steps in a row rebuilt because the estimate said so */
    int reprobe_after;         /* ... after which the update is measured again (0: 16) */
    int updates_by_estimate;   /* steps in a row updated by the estimate, a rebuild close */
    int rebuild_reprobe_after; /* ... after which the rebuild is measured again (0: 4) */
    bool probe_rebuild;        /* update_by_index found the rebuild due to be re-measured */
    uint32_t *pt_changed;      /* slots whose point data changed this step, ascending */
#define PT_CENTRE 1u           /* ... centre or radius: binding 2's words */
#define PT_COLOUR 2u           /* ... colour or sigma: binding 3's words */
    size_t pt_changed_n, pt_changed_cap;
    uint8_t *pt_what;          /* for each: PT_CENTRE, PT_COLOUR (the buffer words to upload) */
    size_t pt_what_cap;
    uint32_t *moved_slots;     /* slots whose centre or radius changed (or born, died) */
    size_t moved_n, moved_cap;
    /* merge_coincident's table of the slots (see COINCIDENCE, STEP TO STEP) */
    uint64_t *coin_table;
    size_t coin_cap;
    bool coin_valid;
    insitu__particle_update last;
    /* ray state images (see raycast_frag.glsl), an attachment-less framebuffer, counters */
    GLuint fbo, targets[4], counters;
    int fb_w, fb_h;
    unsigned fb_layers;
    int budget;                /* loop iterations per shader invocation and pass */
    bool software;             /* llvmpipe or softpipe: the GPU is the host's cores */
    bool holes;                /* updates edit lists with holes (see set_list_holes) */
    int lists_asked;           /* the settings' update_lists last applied */
    int last_passes;
    long gl_names;             /* live GL objects created here (NAMES_NEW / NAMES_GONE) */
    /* far-field splats (splat_gl.c), created on first use */
    insitu__splat *splat;
    uint64_t particle_generation;  /* bumped by every particle upload */
    size_t particle_count;         /* particles in the point buffers */
    size_t last_splats;
    double last_samples;       /* mean march steps per pixel of the last draw */
};

/* Every GL object the renderer creates is counted here and uncounted where it is deleted, so
 * the soak benchmark sees a leak (a name overwritten or never deleted) as growth. */
#define NAMES_NEW(r, n) ((r)->gl_names += (long)(n))
#define NAMES_GONE(r, n) ((r)->gl_names -= (long)(n))

static insitu_result gl_check(const char *what, insitu__msg *m)
{
    GLenum e = glGetError(), first = e;
    while (e != GL_NO_ERROR)
        e = glGetError();
    if (insitu__fault_now() == INSITU__FAULT_GL_OUT_OF_MEMORY)
        first = GL_OUT_OF_MEMORY; /* as a driver reports an allocation it cannot make */
    if (first == GL_NO_ERROR)
        return INSITU_OK;
    if (first == GL_OUT_OF_MEMORY)
        return insitu__fail(m, INSITU_ERR_GL, "%s: the GPU is out of memory (GL_OUT_OF_MEMORY)", what);
    return insitu__fail(m, INSITU_ERR_GL, "%s: OpenGL error 0x%04x", what, (unsigned)first);
}

insitu_result insitu__renderer_create(insitu__renderer **out, insitu__msg *m)
{
    *out = NULL;
    insitu__renderer *r = calloc(1, sizeof *r);
    if (!r)
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory");
    r->grid_want_half = true;   /* the default preset's choice (balanced: hardware filter) */
    while (glGetError() != GL_NO_ERROR)
        ;
    glCreateVertexArrays(1, &r->vao);
    NAMES_NEW(r, 1);
    const char *ren = (const char *)glGetString(GL_RENDERER);
    r->software = ren && (strstr(ren, "llvmpipe") || strstr(ren, "softpipe"));
    insitu__renderer_set_list_holes(r, -1);
    insitu_result res = gl_check("creating the vertex array", m);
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
        NAMES_GONE(r, 1);
    }
    if (r->counters) {
        glDeleteBuffers(1, &r->counters);
        NAMES_GONE(r, 1);
    }
    r->counters = 0;
    for (int i = 0; i < 4; ++i)
        if (r->targets[i]) {
            glDeleteTextures(1, &r->targets[i]);
            NAMES_GONE(r, 1);
        }
    r->fbo = 0;
    memset(r->targets, 0, sizeof r->targets);
    r->fb_w = r->fb_h = 0;
}

static void free_particles(insitu__renderer *r)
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
    insitu__octree_free(&r->tree);
    r->has_particles = false;
    r->slots_valid = false;
}

static void free_set(insitu__particle_set *ps)
{
    free(ps->pos);
    free(ps->radius);
    free(ps->sigma);
    free(ps->rgb);
    memset(ps, 0, sizeof *ps);
}

static bool grow_u32(uint32_t **v, size_t *cap, size_t n)
{
    if (n <= *cap && *v)
        return true;
    size_t c = n + n / 4 + 16;
    uint32_t *nv = insitu__big_realloc(*v, c * sizeof *nv);
    if (!nv)
        return false;
    *v = nv;
    *cap = c;
    return true;
}

static void free_slots(insitu__renderer *r)
{
    free(r->pt_changed);
    r->pt_changed = NULL;
    r->pt_changed_n = r->pt_changed_cap = 0;
    free(r->pt_what);
    r->pt_what = NULL;
    r->pt_what_cap = 0;
    free(r->moved_slots);
    r->moved_slots = NULL;
    r->moved_cap = 0;
    free(r->coin_table);
    r->coin_table = NULL;
    r->coin_cap = 0;
    r->coin_valid = false;
    free_set(&r->slots);
    free_set(&r->scratch_set);
    free(r->slot_src);
    free(r->scratch_src);
    free(r->slot_id);
    free(r->scratch_id);
    r->slot_src = r->scratch_src = NULL;
    r->slot_id = r->scratch_id = NULL;
    r->slots_cap = r->scratch_cap = 0;
    r->slots_valid = false;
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
    free_particles(r);
    free_slots(r);
    free_targets(r);
    insitu__splat_destroy(&r->splat);
    if (r->vao)
        glDeleteVertexArrays(1, &r->vao);
    free(r->scratch);
    free(r);
    *rp = NULL;
}

/* ------------------------------------------------------------------ programs */

static insitu_result compile(insitu__renderer *r, GLenum type, const char *src, const char *defines,
                             GLuint *out, insitu__msg *m)
{
    /* Insert the defines after the #version line. */
    const char *nl = strchr(src, '\n');
    size_t vlen = nl ? (size_t)(nl - src) + 1 : 0;
    const char *parts[3] = {src, defines, src + vlen};
    GLint lens[3] = {(GLint)vlen, (GLint)strlen(defines), (GLint)strlen(src + vlen)};
    GLuint sh = glCreateShader(type);
    if (!sh)
        return gl_check("creating a shader", m) == INSITU_OK
                   ? insitu__fail(m, INSITU_ERR_GL, "glCreateShader failed") : INSITU_ERR_GL;
    NAMES_NEW(r, 1);
    glShaderSource(sh, 3, parts, lens);
    glCompileShader(sh);
    GLint ok = 0;
    glGetShaderiv(sh, GL_COMPILE_STATUS, &ok);
    if (!ok) {
        char log[1024] = "";
        glGetShaderInfoLog(sh, sizeof log, NULL, log);
        glDeleteShader(sh);
        NAMES_GONE(r, 1);
        return insitu__fail(m, INSITU_ERR_GL, "%s shader does not compile: %s",
                            type == GL_VERTEX_SHADER ? "vertex"
                            : type == GL_COMPUTE_SHADER ? "compute" : "fragment", log);
    }
    *out = sh;
    return INSITU_OK;
}

static insitu_result get_program(insitu__renderer *r, unsigned key, GLuint *out, insitu__msg *m)
{
    for (int i = 0; i < r->program_count; ++i)
        if (r->programs[i].key == key) {
            *out = r->programs[i].id;
            return INSITU_OK;
        }
    char defs[512];
    snprintf(defs, sizeof defs, "%s%s%s%s%s%s%s%s#define POINT_MODE %u\n#define LOCAL_MAX %d\n#line 2\n",
             key & F_GRID ? "#define HAS_GRID 1\n" : "",
             key & F_GRID_INVALID ? "#define GRID_INVALID 1\n" : "",
             key & F_EXACT ? "#define EXACT_FILTER 1\n" : "",
             key & F_PARTICLES ? "#define HAS_PARTICLES 1\n" : "",
             key & F_SORT ? "#define SORT 1\n" : "",
             key & F_LAYERS ? "#define LAYERS 1\n" : "",
             key & F_DEPTH ? "#define DEPTH 1\n" : "",
             key & F_SPLATS ? "#define HAS_SPLATS 1\n" : "",
             (key >> F_MODE_SHIFT) & 3u, LOCAL_MAX);
    insitu__fault fault = insitu__fault_now();
    if (fault == INSITU__FAULT_SHADER_COMPILE) /* the driver's compiler rejects the source */
        strcat(defs, "#error insitu fault injection: a fragment shader that does not compile\n");
    GLuint vs, fs, fs2 = 0;
    insitu_result res = compile(r, GL_VERTEX_SHADER, insitu__shader_raycast_vert, "#line 2\n", &vs, m);
    if (res != INSITU_OK)
        return res;
    res = compile(r, GL_FRAGMENT_SHADER, insitu__shader_raycast_frag, defs, &fs, m);
    if (res != INSITU_OK) {
        glDeleteShader(vs);
        NAMES_GONE(r, 1);
        return res;
    }
    /* the linker rejects a program with two main()s */
    if (fault == INSITU__FAULT_SHADER_LINK &&
        (res = compile(r, GL_FRAGMENT_SHADER, insitu__shader_raycast_frag, defs, &fs2, m)) != INSITU_OK) {
        glDeleteShader(vs);
        glDeleteShader(fs);
        NAMES_GONE(r, 2);
        return res;
    }
    GLuint p = glCreateProgram();
    if (!p) {
        glDeleteShader(vs);
        glDeleteShader(fs);
        NAMES_GONE(r, 2);
        if (fs2) {
            glDeleteShader(fs2);
            NAMES_GONE(r, 1);
        }
        return gl_check("creating the raycast program", m) == INSITU_OK
                   ? insitu__fail(m, INSITU_ERR_GL, "glCreateProgram failed") : INSITU_ERR_GL;
    }
    NAMES_NEW(r, 1);
    glAttachShader(p, vs);
    glAttachShader(p, fs);
    if (fs2)
        glAttachShader(p, fs2);
    glLinkProgram(p);
    /* Detached, the shaders really go (attached, a deleted shader lives as long as the
     * program, with its source and compiled code). */
    glDetachShader(p, vs);
    glDetachShader(p, fs);
    glDeleteShader(vs);
    glDeleteShader(fs);
    NAMES_GONE(r, 2);
    if (fs2) {
        glDetachShader(p, fs2);
        glDeleteShader(fs2);
        NAMES_GONE(r, 1);
    }
    GLint ok = 0;
    glGetProgramiv(p, GL_LINK_STATUS, &ok);
    if (!ok) {
        char log[1024] = "";
        glGetProgramInfoLog(p, sizeof log, NULL, log);
        glDeleteProgram(p);
        NAMES_GONE(r, 1);
        return insitu__fail(m, INSITU_ERR_GL, "raycast program does not link: %s", log);
    }
    if (r->program_count == MAX_PROGRAMS) {
        glDeleteProgram(r->programs[0].id);
        NAMES_GONE(r, 1);
        memmove(r->programs, r->programs + 1, sizeof(program) * (MAX_PROGRAMS - 1));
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
            NAMES_GONE(r, 1);
        }
        glCreateTextures(GL_TEXTURE_3D, 1, &r->grid_tex);
        NAMES_NEW(r, 1);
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
    while (glGetError() != GL_NO_ERROR)
        ;
    bool half = comps == 1 && r->grid_want_half;
    bool realloc_tex = !r->grid_tex || r->gdims[0] != g->dims[0] || r->gdims[1] != g->dims[1] ||
                       r->gdims[2] != g->dims[2] || r->grid_invalid != (invalid > 0) || r->grid_half != half;
    grid_texture(r, g->dims, comps, half, realloc_tex);
    if (!r->tf_tex) {
        glCreateTextures(GL_TEXTURE_1D, 1, &r->tf_tex);
        NAMES_NEW(r, 1);
        glTextureStorage1D(r->tf_tex, 1, GL_RGBA32F, TF_SIZE);
        glTextureParameteri(r->tf_tex, GL_TEXTURE_MIN_FILTER, GL_LINEAR);
        glTextureParameteri(r->tf_tex, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
        glTextureParameteri(r->tf_tex, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
    }
    float lut[TF_SIZE * 4];
    insitu__transfer_lut(tf, TF_SIZE, lut);
    glTextureSubImage1D(r->tf_tex, 0, 0, TF_SIZE, GL_RGBA, GL_FLOAT, lut);
    insitu_result res = gl_check("uploading the grid", m);
    if (res != INSITU_OK) {
        if (r->grid_tex) {
            glDeleteTextures(1, &r->grid_tex);
            NAMES_GONE(r, 1);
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

/* Buffer i holds data[0 .. bytes); a buffer made here gets `room` bytes more. */
/* GROWN BUFFERS. Rebuilt trees differ in size from step to step (by ~0.1% at 1,000,000
 * particles), and each new largest one made its buffer anew, exactly its size: on llvmpipe
 * 100 MB of fresh pages, 250-450 ms a time (steps 1 and 11 of 14 rebuilds in a row, against
 * 160 ms for the others). So a buffer made anew for data that outgrew it, with no room asked
 * for, gets an eighth more than the data. The first one is the data's size: the memory the tree
 * was budgeted (particle_memory), until the data shows that it changes. (A tree that may be
 * updated asks for room, a sixteenth: that absorbs such changes already.) */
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
    insitu_result res = gl_check("uploading particle buffers", m);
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


/* Particles at exactly the same place with exactly the same radius are one kernel with the
 * summed extinction and the extinction-weighted colour: exact for this model (the kernels
 * add), and it keeps a pile of coincident particles from becoming a leaf that no ray can
 * afford to walk. Returns false when there is nothing to merge (out stays empty). */
typedef struct merge_key {
    double x, y, z, r;
    size_t first;
} merge_key;

static uint64_t hash_particle(const double *p, double r)
{
    uint64_t h = 1469598103934665603ull, w[4];
    memcpy(&w[0], &p[0], 8); memcpy(&w[1], &p[1], 8); memcpy(&w[2], &p[2], 8); memcpy(&w[3], &r, 8);
    for (int i = 0; i < 4; ++i) {
        h ^= w[i];
        h *= 1099511628211ull;
        h ^= h >> 29;
    }
    return h;
}

#define COIN_EMPTY UINT32_MAX
/* A table entry: the particle's index, and above it the low 32 bits of its hash_particle, so
 * that a probe compares hashes before it reads a particle's centre (a cache miss each at
 * 1,000,000 particles) and a deletion finds an entry's home without hashing its centre. */
static inline uint64_t coin_entry(uint32_t i, uint64_t hash)
{
    return (uint64_t)(uint32_t)hash << 32 | i;
}

static inline uint32_t coin_index(uint64_t e)
{
    return (uint32_t)e;
}

/* An entry's home slot: from its stored hash bits when the table has at most 2^32 slots. */
static inline size_t coin_home(uint64_t e, size_t mask, const insitu__particle_set *ps)
{
    if ((uint64_t)mask <= UINT32_MAX)
        return (size_t)(e >> 32) & mask;
    uint32_t i = coin_index(e);
    return (size_t)hash_particle(&ps->pos[3 * (size_t)i], ps->radius[i]) & mask;
}

/* keep (may be NULL): *keep takes the table (cap entries: coin_entry, or COIN_EMPTY as the
 * index; linear probing from hash_particle), for coin_update when nothing was merged (the
 * caller knows: *merged). A table already there of the size needed is written over: at
 * 1,000,000 particles a new one was 16 MB of fresh pages a rebuild, 4,000 page faults (a tenth
 * of the merge's time or more in a VM). rep, each particle's kernel, is made at the first
 * coincidence (the particles before it are kernels 0, 1, ...): most steps have none. */
static insitu_result merge_coincident(const insitu__particle_set *ps, insitu__particle_set *out, bool *merged,
                                      uint64_t **keep, size_t *keep_cap, insitu__msg *m)
{
    *merged = false;
    memset(out, 0, sizeof *out);
    size_t n = ps->count, cap = 16;
    while (cap < 2 * n)
        cap *= 2;
    uint64_t *table = NULL;
    if (keep && *keep && *keep_cap == cap) {
        table = *keep;
        *keep = NULL;
        *keep_cap = 0;
    } else if (!(table = insitu__big_malloc(cap * sizeof *table))) {
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory merging particles");
    }
    size_t *rep = NULL;
    memset(table, 0xff, cap * sizeof *table);   /* COIN_EMPTY indices */
    size_t unique = 0;
    /* The probes miss the cache (the table is 16 to 32 bytes a particle): each slot is asked
     * for AHEAD particles before it is read. */
    enum { AHEAD = 16 };
    uint64_t ring[AHEAD];
    for (size_t i = 0; i < n && i < AHEAD; ++i) {
        ring[i] = hash_particle(&ps->pos[3 * i], ps->radius[i]);
        __builtin_prefetch(&table[ring[i] & (cap - 1)]);
    }
    for (size_t i = 0; i < n; ++i) {
        const double *p = &ps->pos[3 * i];
        uint64_t hash = ring[i % AHEAD];
        size_t h = (size_t)hash & (cap - 1);
        if (i + AHEAD < n) {
            uint64_t a = hash_particle(&ps->pos[3 * (i + AHEAD)], ps->radius[i + AHEAD]);
            ring[i % AHEAD] = a;
            __builtin_prefetch(&table[a & (cap - 1)]);
        }
        for (;;) {
            uint64_t e = table[h];
            uint32_t j = coin_index(e);
            if (j == COIN_EMPTY) {
                table[h] = coin_entry((uint32_t)i, hash);
                if (rep)
                    rep[i] = unique;
                unique++;
                break;
            }
            const double *q = &ps->pos[3 * j];
            if ((uint32_t)(e >> 32) == (uint32_t)hash && q[0] == p[0] && q[1] == p[1] &&
                q[2] == p[2] && ps->radius[j] == ps->radius[i]) {
                if (!rep) {
                    if (!(rep = malloc(n * sizeof *rep))) {
                        free(table);
                        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                                            "out of memory merging particles");
                    }
                    for (size_t k = 0; k < i; ++k)
                        rep[k] = k;
                }
                rep[i] = rep[j];
                break;
            }
            h = (h + 1) & (cap - 1);
        }
    }
    if (keep) {
        free(*keep);
        *keep = table;
        *keep_cap = cap;
    } else {
        free(table);
    }
    if (unique == n) {
        free(rep);
        return INSITU_OK;
    }
    out->count = unique;
    out->kappa = ps->kappa;
    out->pos = calloc(3 * unique, sizeof(double));
    out->radius = calloc(unique, sizeof(double));
    out->sigma = calloc(unique, sizeof(double));
    out->rgb = calloc(3 * unique, sizeof(double));
    if (!out->pos || !out->radius || !out->sigma || !out->rgb) {
        free(rep);
        free(out->pos); free(out->radius); free(out->sigma); free(out->rgb);
        memset(out, 0, sizeof *out);
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory merging particles");
    }
    for (size_t i = 0; i < n; ++i) {
        size_t k = rep[i];
        memcpy(&out->pos[3 * k], &ps->pos[3 * i], 3 * sizeof(double));
        out->radius[k] = ps->radius[i];
        out->sigma[k] += ps->sigma[i];
        for (int a = 0; a < 3; ++a)
            out->rgb[3 * k + a] += ps->sigma[i] * ps->rgb[3 * i + a];
    }
    for (size_t k = 0; k < unique; ++k)
        for (int a = 0; a < 3; ++a)
            out->rgb[3 * k + a] = out->sigma[k] > 0 ? out->rgb[3 * k + a] / out->sigma[k] : 0.0;
    free(rep);
    *merged = true;
    return INSITU_OK;
}

/* COINCIDENCE, STEP TO STEP. Matched by index, a step can only make two particles coincide
 * through a particle whose centre or radius changed (the others did not coincide last step).
 * So the table merge_coincident made for the slots is kept (coin_valid) and brought to the
 * new step by taking out the changed slots (their old keys, from prev; backward-shift
 * deletion, so no tombstones) and putting them back with their new keys (from next): a
 * collision there is a coincidence. Returns false when the table cannot answer (grown past
 * half full, or a key missing, which cannot happen); the caller then runs merge_coincident. */
static bool coin_find(const uint64_t *tab, size_t mask, const insitu__particle_set *ps, uint32_t s,
                      size_t *at)
{
    size_t h = (size_t)hash_particle(&ps->pos[3 * (size_t)s], ps->radius[s]) & mask;
    for (size_t probes = 0; probes <= mask; ++probes) {
        uint32_t j = coin_index(tab[h]);
        if (j == s) {
            *at = h;
            return true;
        }
        if (j == COIN_EMPTY)
            return false;
        h = (h + 1) & mask;
    }
    return false;
}

/* The changed slots are scattered, and so are their particles and their table entries (at
 * 1,000,000 particles a miss each): in coin_update's passes over them, a slot's particle
 * (in ps) is asked for COIN_AHEAD slots before it is hashed, its entry COIN_AHEAD / 2 before
 * it is probed. */
#define COIN_AHEAD 16

static inline void coin_prefetch(const uint64_t *tab, size_t mask, const insitu__particle_set *ps,
                                 const uint32_t *changed, size_t nchanged, size_t i)
{
    if (i + COIN_AHEAD < nchanged && changed[i + COIN_AHEAD] < ps->count) {
        __builtin_prefetch(&ps->pos[3 * (size_t)changed[i + COIN_AHEAD]]);
        __builtin_prefetch(&ps->radius[changed[i + COIN_AHEAD]]);
    }
    if (i + COIN_AHEAD / 2 < nchanged && changed[i + COIN_AHEAD / 2] < ps->count) {
        size_t a = changed[i + COIN_AHEAD / 2];
        __builtin_prefetch(&tab[(size_t)hash_particle(&ps->pos[3 * a], ps->radius[a]) & mask]);
    }
}

static bool coin_update(insitu__renderer *r, const insitu__particle_set *prev, const insitu__particle_set *next,
                        const uint32_t *changed, size_t nchanged, bool *coincident)
{
    *coincident = false;
    uint64_t *tab = r->coin_table;
    size_t mask = r->coin_cap - 1;
    if (!tab || 2 * next->count > r->coin_cap)
        return false;
    for (size_t i = 0; i < nchanged; ++i) {
        uint32_t s = changed[i];
        coin_prefetch(tab, mask, prev, changed, nchanged, i);
        if (s >= prev->count)
            continue;   /* born */
        size_t h;
        if (!coin_find(tab, mask, prev, s, &h))
            return false;
        size_t j = h;
        for (;;) {   /* backward shift: entries after h whose home is not in (h, j] move up */
            j = (j + 1) & mask;
            uint64_t e = tab[j];
            if (coin_index(e) == COIN_EMPTY)
                break;
            size_t k = coin_home(e, mask, prev);
            bool stays = h <= j ? (h < k && k <= j) : (h < k || k <= j);
            if (!stays) {
                tab[h] = e;
                h = j;
            }
        }
        tab[h] = UINT64_MAX;   /* COIN_EMPTY */
    }
    for (size_t i = 0; i < nchanged; ++i) {
        uint32_t s = changed[i];
        coin_prefetch(tab, mask, next, changed, nchanged, i);
        if (s >= next->count)
            continue;   /* died */
        const double *p = &next->pos[3 * (size_t)s];
        double rad = next->radius[s];
        uint64_t hash = hash_particle(p, rad);
        size_t h = (size_t)hash & mask;
        for (;;) {
            uint64_t e = tab[h];
            uint32_t j = coin_index(e);
            if (j == COIN_EMPTY) {
                tab[h] = coin_entry(s, hash);
                break;
            }
            const double *q = &next->pos[3 * (size_t)j];
            if ((uint32_t)(e >> 32) == (uint32_t)hash && q[0] == p[0] && q[1] == p[1] &&
                q[2] == p[2] && next->radius[j] == rad) {
                *coincident = true;
                return true;
            }
            h = (h + 1) & mask;
        }
    }
    return true;
}

/* SLOTS. The particle buffers and the tree's entries are indexed by slot, not by the order the
 * simulation hands the particles over in. Matched by id (insitu_particles.ids), a particle
 * keeps its slot from step to step however the simulation reorders its arrays; without ids
 * slot = index. Slots stay dense, 0 .. count - 1: survivors keep their slot when it is below
 * the new count, and the free slots below it go, in ascending order, first to the survivors
 * whose slot is not, then to the newborn (in the order handed over). A particle whose centre
 * or radius changed (or that took over a slot) goes to insitu__octree_update; one whose colour
 * or sigma changed is re-uploaded in place. */
static bool grow_set(insitu__particle_set *ps, size_t *cap, uint32_t **src, int64_t **ids, size_t n)
{
    if (n <= *cap && ps->pos)
        return true;
    size_t c = n + n / 4 + 16;
    /* (large: huge pages, insitu__big_realloc; at 1,000,000 particles these are 2 x 76 MB,
     * whose first writes at 4 KiB pages took 0.3-0.5 s of system time on the CI machine) */
    double *pos = insitu__big_realloc(ps->pos, 3 * c * sizeof *pos);
    if (pos) ps->pos = pos;
    double *rad = insitu__big_realloc(ps->radius, c * sizeof *rad);
    if (rad) ps->radius = rad;
    double *sig = insitu__big_realloc(ps->sigma, c * sizeof *sig);
    if (sig) ps->sigma = sig;
    double *rgb = insitu__big_realloc(ps->rgb, 3 * c * sizeof *rgb);
    if (rgb) ps->rgb = rgb;
    uint32_t *sr = insitu__big_realloc(*src, c * sizeof *sr);
    if (sr) *src = sr;
    int64_t *id = insitu__big_realloc(*ids, c * sizeof *id);
    if (id) *ids = id;
    if (!pos || !rad || !sig || !rgb || !sr || !id)
        return false;
    *cap = c;
    return true;
}

static uint64_t hash_id(int64_t id)
{
    uint64_t h = (uint64_t)id * 0x9E3779B97F4A7C15ull;
    return h ^ (h >> 31);
}

/* Fills r->scratch_set (and scratch_src, scratch_id) with `in` in slot order, matched against
 * the current slots. *matched: false when there was nothing to match against (every slot new). */
static insitu_result assign_slots(insitu__renderer *r, const insitu__particle_set *in, bool *matched,
                                  insitu__msg *m)
{
    size_t n = in->count;
    if (!grow_set(&r->scratch_set, &r->scratch_cap, &r->scratch_src, &r->scratch_id, n))
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory for %zu particle slots", n);
    uint32_t *src = r->scratch_src;
    bool by_id = in->ids != NULL;
    *matched = r->slots_valid && r->slots_by_id == by_id;
    if (!by_id || !*matched) {
        for (size_t i = 0; i < n; ++i)
            src[i] = (uint32_t)i;
    }
    /* The ids in the slots' order, none born (a simulation that keeps its arrays' order):
     * every particle keeps its slot, and the ids are unique since the slots' were. */
    bool same_order = by_id && *matched && n <= r->slots.count &&
                      (n == 0 || memcmp(in->ids, r->slot_id, n * sizeof *in->ids) == 0);
    if (same_order)
        for (size_t i = 0; i < n; ++i)
            src[i] = (uint32_t)i;
    if (by_id && !same_order) {
        size_t nold = *matched ? r->slots.count : 0, cap = 16;
        while (cap < 2 * (n + nold))
            cap *= 2;
        /* id -> (old slot or NONE, input index that claimed it or NONE) */
        struct ent { int64_t id; uint32_t slot, claimed; } *tab = insitu__big_malloc(cap * sizeof *tab);
        uint32_t *mt = malloc((n ? n : 1) * sizeof *mt);
        unsigned char *kept = calloc(n ? n : 1, 1);
        if (!tab || !mt || !kept) {
            free(tab); free(mt); free(kept);
            return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory matching particle ids");
        }
        for (size_t i = 0; i < cap; ++i)
            tab[i].slot = tab[i].claimed = UINT32_MAX, tab[i].id = 0;
        for (size_t s = 0; s < nold; ++s) {
            size_t h = hash_id(r->slot_id[s]) & (cap - 1);
            while (tab[h].slot != UINT32_MAX || tab[h].claimed != UINT32_MAX)
                h = (h + 1) & (cap - 1);
            tab[h].id = r->slot_id[s];
            tab[h].slot = (uint32_t)s;
        }
        insitu_result res = INSITU_OK;
        for (size_t i = 0; i < n && res == INSITU_OK; ++i) {
            int64_t id = in->ids[i];
            size_t h = hash_id(id) & (cap - 1);
            while ((tab[h].slot != UINT32_MAX || tab[h].claimed != UINT32_MAX) && tab[h].id != id)
                h = (h + 1) & (cap - 1);
            if (tab[h].claimed != UINT32_MAX) {
                res = insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                                   "particles: id %lld is given twice (particles %lu and %zu); ids "
                                   "must be unique", (long long)id, (unsigned long)tab[h].claimed, i);
                break;
            }
            tab[h].id = id;
            tab[h].claimed = (uint32_t)i;
            mt[i] = tab[h].slot;   /* UINT32_MAX: newborn */
        }
        if (res == INSITU_OK && *matched) {
            /* Survivors below the new count keep their slot; the rest fill the holes. */
            for (size_t i = 0; i < n; ++i)
                if (mt[i] < n) {
                    kept[mt[i]] = 1;
                    src[mt[i]] = (uint32_t)i;
                }
            size_t hole = 0;
            for (int pass = 0; pass < 2; ++pass)
                for (size_t i = 0; i < n; ++i) {
                    bool mine = pass == 0 ? (mt[i] != UINT32_MAX && mt[i] >= n) : mt[i] == UINT32_MAX;
                    if (!mine)
                        continue;
                    while (kept[hole])
                        hole++;
                    kept[hole] = 1;
                    src[hole] = (uint32_t)i;
                }
        }
        free(tab); free(mt); free(kept);
        if (res != INSITU_OK)
            return res;
    }
    insitu__particle_set *ps = &r->scratch_set;
    ps->count = n;
    ps->kappa = in->kappa;
    ps->ids = NULL;
    for (size_t s = 0; s < n; ++s) {
        size_t i = src[s];
        memcpy(ps->pos + 3 * s, in->pos + 3 * i, 3 * sizeof(double));
        ps->radius[s] = in->radius[i];
        ps->sigma[s] = in->sigma[i];
        memcpy(ps->rgb + 3 * s, in->rgb + 3 * i, 3 * sizeof(double));
        r->scratch_id[s] = by_id ? in->ids[i] : (int64_t)s;
    }
    return INSITU_OK;
}

static void swap_slots(insitu__renderer *r, bool by_id)
{
    insitu__particle_set ts = r->slots; r->slots = r->scratch_set; r->scratch_set = ts;
    size_t tc = r->slots_cap; r->slots_cap = r->scratch_cap; r->scratch_cap = tc;
    uint32_t *tsrc = r->slot_src; r->slot_src = r->scratch_src; r->scratch_src = tsrc;
    int64_t *tid = r->slot_id; r->slot_id = r->scratch_id; r->scratch_id = tid;
    r->slots_valid = true;
    r->slots_by_id = by_id;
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
    return gl_check("growing a particle buffer", m);
}

/* Linear RGB in [0, 1] (clamped; NaN as 0) as 10-bit unorms, rounded to nearest. */
static uint32_t pack_rgb10(const double rgb[3])
{
    uint32_t c = 0;
    for (int a = 0; a < 3; ++a) {
        double v = rgb[a] > 0.0 ? (rgb[a] < 1.0 ? rgb[a] : 1.0) : 0.0;
        c |= (uint32_t)(v * 1023.0 + 0.5) << (10 * a);
    }
    return c;
}

/* Point data, 24 bytes a particle: centre and radius relative to the root cube as vec4
 * (binding 2); colour as three 10-bit unorms plus sigma's float bits as uvec2 (binding 3;
 * the shader's Colors block says why). */
static void point_words(const insitu__renderer *r, const insitu__particle_set *ps, size_t s, float pt[4],
                        uint32_t col[2])
{
    double inv = 1.0 / r->root_size;
    for (int a = 0; a < 3; ++a)
        pt[a] = (float)((ps->pos[3 * s + a] - r->root_min[a]) * inv);
    pt[3] = (float)(ps->radius[s] * inv);
    col[0] = pack_rgb10(&ps->rgb[3 * s]);
    float sg = (float)(ps->sigma[s] * r->root_size);
    memcpy(&col[1], &sg, sizeof sg);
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

/* Uploads the point words `what` (PT_CENTRE: binding 2, 16 bytes a slot; PT_COLOUR: binding
 * 3, 8 bytes) of the changed slots that have them, in runs of consecutive slots; returns the
 * bytes. Scattered slots are thousands of runs a step: written into one mapping of the span
 * they cover, each run flushed on its own (as upload_ranges, through the same target, for the
 * same reasons); unmappable: a glNamedBufferSubData per run. */
static size_t upload_slot_runs(insitu__renderer *r, const insitu__particle_set *next, unsigned what)
{
    const uint32_t *sl = r->pt_changed;
    const uint8_t *wh = r->pt_what;
    size_t n = r->pt_changed_n, i0 = 0, i1 = n;
    while (i0 < n && !(wh[i0] & what))
        i0++;
    while (i1 > i0 && !(wh[i1 - 1] & what))
        i1--;
    if (i0 == i1)
        return 0;
    const size_t words = what == PT_CENTRE ? 4 : 2, elem = 4 * words;
    GLuint buf = r->ssbo[what == PT_CENTRE ? 2 : 3];
    size_t lo = sl[i0], hi = sl[i1 - 1] + 1, bytes = 0;
    glBindBuffer(GL_COPY_WRITE_BUFFER, buf);
    uint32_t *map = glMapBufferRange(GL_COPY_WRITE_BUFFER, (GLintptr)(lo * elem),
                                     (GLsizeiptr)((hi - lo) * elem),
                                     GL_MAP_WRITE_BIT | (r->software ? 0 : GL_MAP_FLUSH_EXPLICIT_BIT));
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
            float pt[4];
            uint32_t col[2];
            point_words(r, next, first + k, pt, col);
            if (what == PT_CENTRE)
                memcpy(d + 4 * k, pt, sizeof pt);
            else
                memcpy(d + 2 * k, col, sizeof col);
            ++i;
            ++k;
        }
        if (map) {
            if (!r->software)   /* (software: as upload_ranges) */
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

/* The incremental path: the tree updated in place, only the changed ranges uploaded.
 * *done false: the tree wants a rebuild (delta's reason in r->last.why). */
static insitu_result update_particles(insitu__renderer *r, const insitu__particle_set *next, bool *done,
                                      insitu__msg *m)
{
    *done = false;
    insitu__octree_set_holes(r->tree, r->holes);
    insitu__octree_delta d;
    insitu_result res = insitu__octree_update_listed(r->tree, &r->slots, next, r->moved_slots,
                                                     r->moved_n, &d, m);
    if (res != INSITU_OK) {
        insitu__octree_free(&r->tree);   /* unusable after a failed update */
        r->has_particles = false;
        r->last.why = "the update failed; rebuilt";
        return INSITU_OK;
    }
    if (!d.updated) {
        r->last.why = d.reason;
        return INSITU_OK;
    }
    *done = true;
    r->last.changed = d.changed;
    r->last.moved = d.moved;
    size_t bytes = 0;
    while (glGetError() != GL_NO_ERROR)
        ;
    size_t nw, ew;
    insitu__octree_gpu_sizes(r->tree, &nw, &ew);
    /* Entries that outgrew their buffer are closed up instead (octree.c, COMPACTION), then
     * uploaded whole with the nodes: at 1,000,000 particles ~20 ms of memmove and upload, where
     * regrowing the buffer (below, still taken when the closed-up entries do not fit) took
     * 0.6-0.8 s on llvmpipe and kept twice the memory. */
    bool compacted = false;
    if (r->ssbo[1] && ew * 4 > r->ssbo_bytes[1] && insitu__octree_compact(r->tree)) {
        compacted = true;
        insitu__octree_gpu_sizes(r->tree, &nw, &ew);
    }
    size_t old_nw = 0, old_ew = 0;  /* what the buffers hold today is at least their used part */
    old_nw = r->ssbo_bytes[0];
    old_ew = r->ssbo_bytes[1];
    if ((res = reserve_ssbo(r, 0, nw * 4, old_nw, m)) != INSITU_OK ||
        (res = reserve_ssbo(r, 1, ew * 4, old_ew, m)) != INSITU_OK ||
        (res = reserve_ssbo(r, 2, next->count * 16, r->ssbo_bytes[2], m)) != INSITU_OK ||
        (res = reserve_ssbo(r, 3, next->count * 8, r->ssbo_bytes[3], m)) != INSITU_OK)
        return res;
    if (compacted) {
        const insitu__word_range all[2] = {{0, nw}, {0, ew}};
        bytes += upload_ranges(r->tree, r->ssbo[0], &all[0], nw > 0, true, !r->software);
        bytes += upload_ranges(r->tree, r->ssbo[1], &all[1], ew > 0, false, !r->software);
    } else {
        bytes += upload_ranges(r->tree, r->ssbo[0], d.node_ranges, d.node_range_count, true, !r->software);
        bytes += upload_ranges(r->tree, r->ssbo[1], d.entry_ranges, d.entry_range_count, false, !r->software);
    }
    r->last.compacted = compacted;
    /* Point data: the slots whose centre or radius changed (binding 2) and those whose
     * colour or sigma changed (binding 3; found by set_particles, ascending), each in runs of
     * consecutive slots: a particle that only moved sends its 16 bytes, not 24. */
    bytes += upload_slot_runs(r, next, PT_CENTRE);
    bytes += upload_slot_runs(r, next, PT_COLOUR);
    r->last.bytes = bytes;
    r->last.holes = r->holes;
    return gl_check("uploading the changed particle ranges", m);
}

static insitu_result rebuild_particles(insitu__renderer *r, const insitu__particle_set *ps,
                                       const insitu__render_settings *rs, insitu__msg *m);

/* Running cost estimate (ms per particle): an average of the recent samples, each first held
 * within a factor 2 of the estimate, so one step slowed by another process on a shared machine
 * cannot flip the next choice. */
static double running_estimate(double est, double sample)
{
    if (!(est > 0))
        return sample;
    if (sample > 2 * est)
        sample = 2 * est;
    if (sample < 0.5 * est)
        sample = 0.5 * est;
    return 0.75 * est + 0.25 * sample;
}

/* Changed centres or radii (what the update's cost grows with; moved_slots, when given, gets
 * them, deaths included) and the slots whose point data changed (pt_changed: centre, radius,
 * colour or sigma, births included; all that update_particles uploads of the point buffers),
 * in one pass. False when out of memory. */
/* Slots s0 .. s1 - 1 of find_changes: their changed slots into pt_changed / pt_what from
 * min(s0, n) and their moved slots into moved_slots from s0 (a piece never writes past its own
 * slots there); *np, *moved: how many. */
static void scan_changes(insitu__renderer *r, const insitu__particle_set *next, size_t s0,
                         size_t s1, size_t *np_out, size_t *moved_out)
{
    size_t n = next->count, nold = r->slots.count, changed = 0, np = 0;
    const insitu__particle_set *o = &r->slots;
    size_t p0 = s0 < n ? s0 : n;
    uint32_t *mv = r->moved_slots + s0, *pc = r->pt_changed + p0;
    uint8_t *pw = r->pt_what + p0;
    for (size_t s = s0; s < s1; ++s) {
        if (s >= n || s >= nold) {
            mv[changed++] = (uint32_t)s;
            if (s < n) {
                pw[np] = PT_CENTRE | PT_COLOUR;
                pc[np++] = (uint32_t)s;
            }
            continue;
        }
        const double *a = o->pos + 3 * s, *b = next->pos + 3 * s;
        bool moved = (a[0] != b[0]) | (a[1] != b[1]) | (a[2] != b[2]) | (o->radius[s] != next->radius[s]);
        mv[changed] = (uint32_t)s;   /* (kept only when moved: the count advances) */
        changed += moved;
        bool col = o->sigma[s] != next->sigma[s] || o->rgb[3 * s] != next->rgb[3 * s] ||
                   o->rgb[3 * s + 1] != next->rgb[3 * s + 1] || o->rgb[3 * s + 2] != next->rgb[3 * s + 2];
        if (moved || col) {
            pw[np] = (uint8_t)((moved ? PT_CENTRE : 0) | (col ? PT_COLOUR : 0));
            pc[np++] = (uint32_t)s;
        }
    }
    *np_out = np;
    *moved_out = changed;
}

/* find_changes reads every slot's old and new words (64 bytes each a particle, at memory
 * speed): on the tree's threads, in pieces, when there are FIND_MIN slots or more (tests:
 * insitu__renderer_set_find_min; two threads
 * took it from 7.4 to 4.0 ms for 128 MB here). The pieces' lists are then closed up, in
 * order, so they are the one pass's. */
#define FIND_MIN 65536
#define FIND_PIECES 16
static _Atomic size_t find_min = FIND_MIN;

void insitu__renderer_set_find_min(size_t slots)
{
    find_min = slots ? slots : FIND_MIN;
}

typedef struct find_pass {
    insitu__renderer *r;
    const insitu__particle_set *next;
    size_t nmax;
    size_t np[FIND_PIECES], moved[FIND_PIECES];
} find_pass;

static void find_piece(void *ctx, size_t k)
{
    find_pass *fp = ctx;
    scan_changes(fp->r, fp->next, fp->nmax * k / FIND_PIECES, fp->nmax * (k + 1) / FIND_PIECES,
                 &fp->np[k], &fp->moved[k]);
}

/* The slots whose particle changed since r->slots (ascending): pt_changed (with pt_what) for
 * the point data, moved_slots (centre or radius changed, born or died) for the tree. */
static bool find_changes(insitu__renderer *r, const insitu__particle_set *next, size_t *changed_out)
{
    size_t n = next->count, nold = r->slots.count, nmax = n > nold ? n : nold;
    if (!grow_u32(&r->pt_changed, &r->pt_changed_cap, n) ||
        !grow_u32(&r->moved_slots, &r->moved_cap, nmax))
        return false;
    if (n > r->pt_what_cap) {
        uint8_t *w = insitu__big_realloc(r->pt_what, n);
        if (!w)
            return false;
        r->pt_what = w;
        r->pt_what_cap = n;
    }
    int threads = r->tree ? insitu__octree_threads(r->tree) : 1;
    size_t np = 0, changed = 0;
    if (threads < 2 || nmax < find_min) {
        scan_changes(r, next, 0, nmax, &np, &changed);
    } else {
        find_pass fp = {r, next, nmax, {0}, {0}};
        insitu__run_pieces(threads, FIND_PIECES, find_piece, &fp);
        for (size_t k = 0; k < FIND_PIECES; ++k) {
            size_t s0 = nmax * k / FIND_PIECES, p0 = s0 < n ? s0 : n;
            if (p0 != np) {
                memmove(r->pt_changed + np, r->pt_changed + p0, fp.np[k] * sizeof *r->pt_changed);
                memmove(r->pt_what + np, r->pt_what + p0, fp.np[k]);
            }
            if (s0 != changed)
                memmove(r->moved_slots + changed, r->moved_slots + s0,
                        fp.moved[k] * sizeof *r->moved_slots);
            np += fp.np[k];
            changed += fp.moved[k];
        }
    }
    r->pt_changed_n = np;
    r->moved_n = changed;
    *changed_out = changed;
    return true;
}

/* REBUILD RE-PROBE. The rebuild's estimate is refreshed only by rebuilds, and the first is the
 * first set's build, cold (new GPU buffers, fresh pages: 0.9 s at 1,000,000 particles against
 * 130-160 ms for the rebuilds after it). So at 10% of 1,000,000 moved a step the automatic
 * choice updated, 255-270 ms a step, for good, where a rebuild took 130-160. Now, where the
 * estimate picks the update but puts a rebuild within 4 times it (the estimate need only be 4x
 * too high for the choice to flip), after rebuild_reprobe_after such steps in a row (4, then
 * doubling up to 1024 each time the re-measured rebuild still loses) the step rebuilds
 * instead, and its time replaces the estimate. Far cheaper updates (1% moved: a fifth of a
 * cold estimate) never pay for one. True when this step is to be that rebuild. */
static bool rebuild_reprobe_due(insitu__renderer *r, double est_update, double est_rebuild)
{
    if (r->policy != INSITU__POLICY_AUTO || !(est_rebuild > 0) || est_update > est_rebuild ||
        4.0 * est_update <= est_rebuild) {
        r->updates_by_estimate = 0;
        return false;
    }
    if (r->rebuild_reprobe_after < 4)
        r->rebuild_reprobe_after = 4;
    if (++r->updates_by_estimate < r->rebuild_reprobe_after)
        return false;
    r->updates_by_estimate = 0;
    return true;
}

/* The update's bookkeeping once update_particles has done it (ms: its time). */
static void updated(insitu__renderer *r, const insitu__particle_set *next, double ms, bool probe)
{
    if (r->last.changed > 0) {
        double per = ms / (double)r->last.changed;
        /* a re-measuring step (see set_particles) replaces the estimate it was made to check */
        r->ms_per_moved = probe ? per : running_estimate(r->ms_per_moved, per);
    }
    r->last.kind = r->last.changed > 0 || r->last.bytes > 0 ? INSITU__UPDATE_INCREMENTAL
                                                            : INSITU__UPDATE_NONE;
    r->last.why = r->last.kind == INSITU__UPDATE_NONE ? "nothing changed"
                  : r->policy == INSITU__POLICY_UPDATE ? "update asked for"
                                                       : "estimated cheaper to update";
    r->kappa = next->kappa;
    r->particle_count = next->count;
}

/* The update of particles matched by index when the coincidence table is current (see
 * set_particles): `in` is used as it is (slot = index), and afterwards only the changed slots
 * are copied into r->slots. Returns 0 when it updated, -1 when the caller must go the usual
 * way (*skip_merge: the coincidence table is already current for `in` and found none). */
static int update_by_index(insitu__renderer *r, const insitu__particle_set *in, bool *skip_merge,
                           insitu__msg *m)
{
    size_t n = in->count, nold = r->slots.count, changed = 0;
    if (!find_changes(r, in, &changed))
        return -1;
    bool coincident = false;
    if (!coin_update(r, &r->slots, in, r->moved_slots, r->moved_n, &coincident) || coincident) {
        r->coin_valid = false;   /* merge_coincident makes it anew */
        return -1;
    }
    *skip_merge = true;
    double est_rebuild = r->ms_per_particle > 0 ? r->ms_per_particle * (double)n : 0.0;
    double per = r->ms_per_moved > 0 ? r->ms_per_moved : 4.0 * r->ms_per_particle;
    r->last.est_update_ms = per * (double)changed;
    r->last.est_rebuild_ms = est_rebuild;
    r->last.changed = changed;
    if (r->policy == INSITU__POLICY_AUTO && est_rebuild > 0 && r->last.est_update_ms > est_rebuild)
        return -1;
    if (rebuild_reprobe_due(r, r->last.est_update_ms, est_rebuild)) {
        r->probe_rebuild = true;   /* the usual way, to that rebuild */
        return -1;
    }
    /* Room for the births first: once the GPU holds the new step the slots must follow. */
    if (!grow_set(&r->slots, &r->slots_cap, &r->slot_src, &r->slot_id, n))
        return -1;
    r->particle_generation++;      /* far-field splats re-read the point buffer */
    double t1 = insitu__now_ms();
    bool done = false;
    insitu_result res = update_particles(r, in, &done, m);
    if (res != INSITU_OK) {
        free_particles(r);
        r->last.why = "upload failed";
        return -1;
    }
    if (!done)
        return -1;
    updated(r, in, insitu__now_ms() - t1, false);
    r->rebuilds_by_estimate = 0;
    r->reprobe_after = 16;
    insitu__particle_set *o = &r->slots;
    for (size_t i = 0; i < r->pt_changed_n; ++i) {
        size_t s = r->pt_changed[i];
        memcpy(o->pos + 3 * s, in->pos + 3 * s, 3 * sizeof(double));
        o->radius[s] = in->radius[s];
        o->sigma[s] = in->sigma[s];
        memcpy(o->rgb + 3 * s, in->rgb + 3 * s, 3 * sizeof(double));
        if (s >= nold) {
            r->slot_src[s] = (uint32_t)s;
            r->slot_id[s] = (int64_t)s;
        }
    }
    o->count = n;
    o->kappa = in->kappa;
    return 0;
}

insitu_result insitu__renderer_set_particles(insitu__renderer *r, const insitu__particle_set *in,
                                             const insitu__render_settings *rs, insitu__msg *m)
{
    double t0 = insitu__now_ms();
    insitu__particle_update last = {0};
    last.particles = in ? in->count : 0;
    last.est_update_ms = last.est_rebuild_ms = 0;
    r->last = last;
    if (!in || in->count == 0) {
        r->has_particles = false;
        r->slots_valid = false;
        r->last.why = "no particles";
        return INSITU_OK;
    }
    insitu__particle_set merged_set;
    bool merged = false;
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
    if (!in->ids && r->slots_valid && !r->slots_by_id && r->coin_valid && r->has_particles &&
        r->tree && r->policy != INSITU__POLICY_REBUILD && rs->leaf_threshold == r->tree_asked &&
        rs->max_depth == r->tree_depth &&
        (rs->leaf_threshold != 0 || (in->count <= 2 * r->auto_count && 2 * in->count >= r->auto_count))) {
        if (update_by_index(r, in, &skip_merge, m) == 0) {
            r->last.ms = insitu__now_ms() - t0;
            return INSITU_OK;
        }
    }
    if (!skip_merge) {
        /* The table is written over (with ids it is only the merge's memory, kept for the
         * next): not valid until the merge has made it. */
        r->coin_valid = false;
        res = merge_coincident(in, &merged_set, &merged, &r->coin_table, &r->coin_cap, m);
        if (res != INSITU_OK)
            return res;
        r->coin_valid = !merged && !in->ids;
    }
    r->particle_generation++;      /* far-field splats re-read the point buffer */
    if (merged) {
        /* Merged kernels have no ids to follow: a plain rebuild, and no slots to match next time. */
        r->slots_valid = false;
        res = rebuild_particles(r, &merged_set, rs, m);
        free_set(&merged_set);
        r->last.kind = INSITU__UPDATE_REBUILD;
        r->last.why = "coincident particles merged";
        r->last.changed = r->last.moved = in->count;
        r->last.ms = insitu__now_ms() - t0;
        return res;
    }
    bool matched = false;
    if ((res = assign_slots(r, in, &matched, m)) != INSITU_OK)
        return res;
    const insitu__particle_set *next = &r->scratch_set;
    bool by_id = in->ids != NULL;
    size_t n = next->count;
    double est_rebuild = r->ms_per_particle > 0 ? r->ms_per_particle * (double)n : 0.0;
    bool try_update = matched && r->has_particles && r->tree && r->policy != INSITU__POLICY_REBUILD;
    const char *why = !matched ? (r->slots_valid ? "ids appeared or vanished" : "first set")
                      : r->policy == INSITU__POLICY_REBUILD ? "rebuild asked for" : "no tree";
    bool probe_rebuild = false;   /* (REBUILD RE-PROBE) */
    if (try_update) {
        size_t changed = 0;
        if (!find_changes(r, next, &changed)) {
            try_update = false;
            why = "out of memory";
        }
        if (rs->leaf_threshold != r->tree_asked || rs->max_depth != r->tree_depth) {
            try_update = false;
            why = "leaf_threshold or max_depth changed";
        } else if (rs->leaf_threshold == 0 && (n > 2 * r->auto_count || 2 * n < r->auto_count)) {
            try_update = false;
            why = "leaf_threshold auto: the particle count changed 2x since its pick";
        } else {
            double per = r->ms_per_moved > 0 ? r->ms_per_moved : 4.0 * r->ms_per_particle;
            double est_update = per * (double)changed;
            r->last.est_update_ms = est_update;
            if (r->policy == INSITU__POLICY_AUTO && est_rebuild > 0 && est_update > est_rebuild) {
                /* After 16 such steps in a row the update is measured again: the estimate is
                 * only refreshed by updates, and one slow update (a busy machine, a small
                 * set's fixed costs spread over few particles) would otherwise rule them out
                 * for good. A re-measured update that loses doubles the wait (up to 1024
                 * steps): one every 16 steps that loses by 4x costs a fifth more a step. */
                if (r->reprobe_after < 16)
                    r->reprobe_after = 16;
                /* Not when the estimate is 8 times a rebuild: no stale estimate is that far
                 * off (each sample is held within 2x of it), and with every particle moving
                 * an update can cost 30 rebuilds (6 s at 1,000,000): a stall to measure what
                 * is known. Fewer moved particles lower the estimate with them. */
                if (++r->rebuilds_by_estimate >= r->reprobe_after && est_update <= 8.0 * est_rebuild) {
                    r->rebuilds_by_estimate = 0;
                    if (r->reprobe_after < 1024)
                        r->reprobe_after *= 2;
                    why = "update re-measured (after steps in a row estimated cheaper to rebuild)";
                } else {
                    try_update = false;
                    why = "estimated cheaper to rebuild";
                }
            } else if (r->probe_rebuild || rebuild_reprobe_due(r, est_update, est_rebuild)) {
                probe_rebuild = true;
                try_update = false;
                why = "rebuild re-measured (after steps in a row estimated cheaper to update)";
            }
        }
        r->last.changed = changed;
    }
    r->probe_rebuild = false;
    r->last.est_rebuild_ms = est_rebuild;
    if (try_update) {
        double t1 = insitu__now_ms();
        bool done;
        if ((res = update_particles(r, next, &done, m)) != INSITU_OK) {
            /* The buffers may be half written: drop them, rebuild below. */
            free_particles(r);
            r->last.why = "upload failed";
            done = false;
        }
        if (done) {
            bool probe = r->policy == INSITU__POLICY_AUTO && est_rebuild > 0 &&
                         r->last.est_update_ms > est_rebuild;
            double ums = insitu__now_ms() - t1;
            updated(r, next, ums, probe);
            if (!probe || ums <= est_rebuild)
                r->reprobe_after = 16;   /* the update is (again) the cheaper one */
            if (probe)
                r->last.why = why;   /* the re-measuring step says so */
            r->rebuilds_by_estimate = 0;
            swap_slots(r, by_id);
            r->last.ms = insitu__now_ms() - t0;
            return INSITU_OK;
        }
        why = r->last.why;
    }
    double t1 = insitu__now_ms();
    res = rebuild_particles(r, next, rs, m);
    double ms = insitu__now_ms() - t1;
    if (res == INSITU_OK) {
        double sample = ms / (double)(n ? n : 1);
        /* a re-measuring rebuild replaces the estimate it was made to check */
        r->ms_per_particle = probe_rebuild ? sample : running_estimate(r->ms_per_particle, sample);
        if (probe_rebuild) {
            if (ms >= r->last.est_update_ms && r->rebuild_reprobe_after < 1024)
                r->rebuild_reprobe_after *= 2;   /* the update still wins: wait longer */
            else if (ms < r->last.est_update_ms)
                r->rebuild_reprobe_after = 4;
        }
        swap_slots(r, by_id);
    } else {
        r->slots_valid = false;
    }
    r->last.kind = INSITU__UPDATE_REBUILD;
    r->last.why = why;
    if (!matched)
        r->last.changed = n;
    r->last.moved = r->last.changed;
    r->last.ms = insitu__now_ms() - t0;
    return res;
}

/* leaf_threshold = auto's budget for the octree and the point data (POINT_BYTES a particle):
 * particle_memory bytes a particle, and at least AUTO_MIN_BYTES in all: below a few MiB the
 * tree is small next to what every frame holds anyway (four RGBA32F ray-state images, 13 MB
 * at 1280x720), so a few or large particles get the faster small leaves. */
#define POINT_BYTES 24
#define AUTO_MIN_BYTES ((size_t)4 << 20)
static size_t auto_budget(const insitu__render_settings *rs, size_t n)
{
    double b = rs->particle_memory * (double)n;
    if (!(b > (double)AUTO_MIN_BYTES))
        return AUTO_MIN_BYTES;
    return b < 1e18 ? (size_t)b : (size_t)1e18;
}

/* REBUILT POINTS. A rebuild's point words (24 bytes a particle, point_words) were written
 * into a buffer of their own and then copied into GL's: at 1,000,000 particles 24 MB of fresh
 * pages and a copy each step, 11-12 ms of a rebuild on one thread. They are now written into
 * the mapped buffers (GL_MAP_INVALIDATE_RANGE_BIT: nothing to keep) in pieces on the tree's
 * threads; the same words either way. A buffer that cannot be made or mapped falls back to
 * the copy (fill_points into memory of our own, then upload_ssbo). */
#define POINT_PIECE 65536

typedef struct points_pass {
    const insitu__renderer *r;
    const insitu__particle_set *ps;
    float *pts;
    uint32_t *cols;
} points_pass;

static void points_piece(void *ctx, size_t k)
{
    points_pass *pp = ctx;
    size_t n = pp->ps->count, i1 = (k + 1) * POINT_PIECE < n ? (k + 1) * POINT_PIECE : n;
    for (size_t i = k * POINT_PIECE; i < i1; ++i)
        point_words(pp->r, pp->ps, i, pp->pts + 4 * i, pp->cols + 2 * i);
}

static void fill_points(const insitu__renderer *r, const insitu__particle_set *ps, float *pts,
                        uint32_t *cols, int threads)
{
    points_pass pp = {r, ps, pts, cols};
    size_t pieces = (ps->count + POINT_PIECE - 1) / POINT_PIECE;
    if (threads < 2 || pieces < 2)
        for (size_t k = 0; k < pieces; ++k)
            points_piece(&pp, k);
    else
        insitu__run_pieces(threads, pieces, points_piece, &pp);
}

/* Buffers 2 and 3 sized for ps (made anew only when too small, as upload_ssbo) and filled
 * through their mappings; false (buffers as they were, or made and empty) where that could not
 * be done without a GL error. */
static bool map_points(insitu__renderer *r, const insitu__particle_set *ps, int threads)
{
    const size_t bytes[2] = {ps->count * 4 * sizeof(float), ps->count * 2 * sizeof(uint32_t)};
    void *p[2] = {NULL, NULL};
    for (int k = 0; k < 2; ++k) {
        int i = 2 + k;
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
        fill_points(r, ps, p[0], p[1], threads);
    for (int k = 0; k < 2; ++k)
        if (p[k] && glUnmapNamedBuffer(r->ssbo[2 + k]) != GL_TRUE)
            ok = false;   /* the contents were lost (GL_FALSE): written again by the copy */
    bool clean = glGetError() == GL_NO_ERROR;
    if (!clean) {
        /* a buffer whose storage could not be made is not the size we think (upload_ssbo) */
        for (int k = 0; k < 2; ++k)
            if (r->ssbo[2 + k]) {
                glDeleteBuffers(1, &r->ssbo[2 + k]);
                NAMES_GONE(r, 1);
                r->ssbo[2 + k] = 0;
                r->ssbo_bytes[2 + k] = 0;
            }
    }
    return ok && clean;
}

static insitu_result rebuild_particles(insitu__renderer *r, const insitu__particle_set *ps,
                                       const insitu__render_settings *rs, insitu__msg *m)
{
    insitu__octree *tree = NULL;
    insitu_result res;
    int threshold = rs->leaf_threshold;
    bool pick = false;
    if (threshold == 0) {
        /* auto: picked at the first build and again when the count has changed 2x (or the
         * settings changed), else kept, so that steps between picks can update the tree */
        pick = !(r->tree && r->tree_asked == 0 && r->tree_depth == rs->max_depth &&
                 ps->count <= 2 * r->auto_count && 2 * ps->count >= r->auto_count);
        threshold = r->tree_threshold;
    }
    /* A tree that may be updated gets room in its leaves (octree.c, LEAF SLACK). */
    unsigned flags = r->policy != INSITU__POLICY_REBUILD ? INSITU__BUILD_SLACK : 0;
    if (pick) {
        size_t budget = auto_budget(rs, ps->count), tree_bytes = 0;
        size_t points = POINT_BYTES * ps->count;   /* nothing fits when the points do not: 64 */
        res = insitu__octree_build_auto(ps, rs->max_depth, budget > points ? budget - points : 0,
                                        rs->build_threads, flags, &tree, &tree_bytes, m);
        r->last.threshold_picked = true;
        r->last.memory_budget = budget;
        r->auto_count = ps->count;
    } else {
        /* In the old tree's memory (octree.c, BUILD REUSE): it is replaced anyway. Once the
         * build has it, a failure leaves no tree (as a failed update does): the next step
         * builds one; the buffers keep the last particles for the frames until then. */
        insitu__octree *old = r->fresh_builds ? NULL : r->tree;
        if (old)
            r->tree = NULL;
        res = insitu__octree_build_reuse(ps, threshold, rs->max_depth, rs->build_threads, flags,
                                         &old, &tree, m);
        if (old)
            r->tree = old;   /* still there when the particles failed validation */
        r->last.reused = tree && insitu__octree_reused(tree);
    }
    if (res != INSITU_OK)
        return res;
    /* The node words encoded here, the entries uploaded from the tree itself (an encode
     * would copy them: 20 entries a particle in a dense scene). */
    size_t node_words, entry_count;
    insitu__octree_gpu_sizes(tree, &node_words, &entry_count);
    const uint32_t *entries = insitu__octree_entries(tree, NULL);
    size_t pbytes;   /* point data: 24 bytes a particle (point_words) */
    if ((res = insitu__octree_check_encodable(tree, m)) != INSITU_OK ||
        !insitu__mul_size(ps->count, 6 * sizeof(float), &pbytes)) {
        insitu__octree_free(&tree);
        return res != INSITU_OK ? res : insitu__fail(m, INSITU_ERR_OVERFLOW, "too many particles");
    }
    uint32_t *nodes = malloc((node_words ? node_words : 1) * sizeof *nodes);
    if (!nodes) {
        insitu__octree_free(&tree);
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory for %zu particles", ps->count);
    }
    insitu__octree_encode_nodes(tree, 0, node_words, nodes);
    insitu__octree_root(tree, r->root_min, &r->root_size);
    while (glGetError() != GL_NO_ERROR)
        ;
    /* The point words straight into the buffers' mappings; else through memory of our own. */
    float *pts = NULL;
    uint32_t *cols = NULL;
    bool mapped = !r->copy_points && map_points(r, ps, insitu__octree_threads(tree));
    if (!mapped) {
        if (!(pts = malloc(pbytes))) {
            free(nodes);
            insitu__octree_free(&tree);
            return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory for %zu particles", ps->count);
        }
        cols = (uint32_t *)(pts + 4 * ps->count);
        fill_points(r, ps, pts, cols, insitu__octree_threads(tree));
    }
    /* A tree that may be updated: room in the node and entry buffers for the updates to grow
     * into (splits, lists that outgrow their reservation), where growing one copied it into a
     * buffer twice its size (reserve_ssbo). */
    size_t nb = node_words * sizeof(uint32_t), eb = entry_count * sizeof(uint32_t);
    bool room = insitu__octree_slack(tree);
    res = upload_ssbo(r, 0, nodes, nb, room ? insitu__update_room(nb) : 0, m);
    if (res == INSITU_OK)
        res = upload_ssbo(r, 1, entries, eb, room ? insitu__update_room(eb) : 0, m);
    if (res == INSITU_OK && !mapped)
        res = upload_ssbo(r, 2, pts, ps->count * 4 * sizeof(float), 0, m);
    if (res == INSITU_OK && !mapped)
        res = upload_ssbo(r, 3, cols, ps->count * 2 * sizeof(uint32_t), 0, m);
    r->last.bytes = (node_words + entry_count + 6 * ps->count) * sizeof(uint32_t);
    free(pts);
    free(nodes);
    insitu__octree_free(&r->tree);
    r->tree = tree;
    r->tree_threshold = insitu__octree_threshold(tree);
    r->tree_asked = rs->leaf_threshold;
    r->tree_depth = rs->max_depth;
    r->kappa = ps->kappa;
    r->has_particles = res == INSITU_OK;
    r->particle_count = r->has_particles ? ps->count : 0;
    return res;
}

/* ------------------------------------------------------------------ drawing */

static insitu_result ensure_targets(insitu__renderer *r, int w, int h, unsigned layers, insitu__msg *m)
{
    if (r->fbo && r->fb_w == w && r->fb_h == h && r->fb_layers == layers)
        return INSITU_OK;
    free_targets(r);
    glCreateFramebuffers(1, &r->fbo);
    NAMES_NEW(r, 1);
    glNamedFramebufferParameteri(r->fbo, GL_FRAMEBUFFER_DEFAULT_WIDTH, w);
    glNamedFramebufferParameteri(r->fbo, GL_FRAMEBUFFER_DEFAULT_HEIGHT, h);
    int n = (layers & (INSITU__LAYER_GRID | INSITU__LAYER_POINTS)) ? 4 : 2;
    for (int i = 0; i < n; ++i) {
        glCreateTextures(GL_TEXTURE_2D, 1, &r->targets[i]);
        NAMES_NEW(r, 1);
        glTextureStorage2D(r->targets[i], 1, GL_RGBA32F, w, h);
    }
    glCreateBuffers(1, &r->counters);
    NAMES_NEW(r, 1);
    glNamedBufferStorage(r->counters, 2 * sizeof(GLuint), NULL, GL_DYNAMIC_STORAGE_BIT);
    GLenum st = glCheckNamedFramebufferStatus(r->fbo, GL_FRAMEBUFFER);
    insitu_result res = gl_check("creating the ray state images", m);
    if (res == INSITU_OK && st != GL_FRAMEBUFFER_COMPLETE)
        res = insitu__fail(m, INSITU_ERR_GL, "framebuffer of %dx%d incomplete (0x%04x)", w, h, (unsigned)st);
    if (res != INSITU_OK) {
        free_targets(r);
        return res;
    }
    r->fb_w = w;
    r->fb_h = h;
    r->fb_layers = layers;
    return INSITU_OK;
}

/* The hybrid mode (splat_gl.c): with [render] far_field_distance finite, classify this
 * view's particles, and if any are far, draw them as splats first and have the raycast
 * composite that layer (HAS_SPLATS) while it walks an octree of the near particles only
 * (splat_gl.c binds it in place of the full one); with no near particle left, the raycast
 * holds no particle code at all. Nothing runs and no code is compiled when none is far. */
static insitu_result far_field_pass(insitu__renderer *r, const insitu__view *v, const insitu__render_settings *rs,
                                    unsigned *key, insitu__msg *m)
{
    r->last_splats = 0;
    if (!r->has_particles || !(rs->far_field_distance < INFINITY) || r->particle_count == 0)
        return INSITU_OK;
    insitu_result res = INSITU_OK;
    if (!r->splat && (res = insitu__splat_create(&r->splat, m)) != INSITU_OK)
        return res;
    insitu__splat_scene sc;
    memset(&sc, 0, sizeof sc);
    sc.count = r->particle_count;
    sc.generation = r->particle_generation;
    sc.points_buffer = r->ssbo[2];
    sc.colors_buffer = r->ssbo[3];
    sc.vao = r->vao;
    for (int a = 0; a < 3; ++a)
        sc.eye[a] = (v->eye[a] - r->root_min[a]) / r->root_size;
    sc.scale = r->root_size;
    sc.kappa = r->kappa;
    sc.far_distance = rs->far_field_distance;
    sc.leaf_threshold = r->tree_threshold;   /* the near octree's: auto's pick too */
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
    *key |= F_SPLATS;
    if (insitu__splat_near_count(r->splat) == 0)
        *key &= ~(F_PARTICLES | F_SORT | (3u << F_MODE_SHIFT));
    return INSITU_OK;
}

size_t insitu__renderer_last_splats(const insitu__renderer *r)
{
    return r->last_splats;
}

double insitu__renderer_last_far_field_ms(const insitu__renderer *r)
{
    return r->last_splats ? insitu__splat_build_ms(r->splat) : 0.0;
}

static void uniform3(GLuint p, const char *name, const double v[3])
{
    glProgramUniform3f(p, glGetUniformLocation(p, name), (float)v[0], (float)v[1], (float)v[2]);
}

static void uniform1(GLuint p, const char *name, double v)
{
    glProgramUniform1f(p, glGetUniformLocation(p, name), (float)v);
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
        key |= F_GRID;
        if (r->grid_invalid) key |= F_GRID_INVALID;
    }
    if (rs->exact_filter) key |= F_EXACT;
    r->grid_want_half = !rs->exact_filter;
    if (r->has_grid && !r->grid_invalid && r->grid_half != r->grid_want_half) {
        while (glGetError() != GL_NO_ERROR)
            ;
        grid_texture(r, r->gdims, 1, r->grid_want_half, true);
        insitu_result gr = gl_check("uploading the grid", m);
        if (gr != INSITU_OK)
            return gr;
        r->grid_half = r->grid_want_half;
        r->grid_bytes = (size_t)(r->gdims[0] * r->gdims[1] * r->gdims[2]) * (r->grid_half ? 2 : 4);
    }
    if (r->has_particles) {
        key |= F_PARTICLES | ((unsigned)rs->point_mode << F_MODE_SHIFT);
        if (rs->sort) key |= F_SORT;
    }
    if (layers & (INSITU__LAYER_GRID | INSITU__LAYER_POINTS)) key |= F_LAYERS;
    if (layers & INSITU__LAYER_Z) key |= F_DEPTH;
    GLuint prog = 0;
    while (glGetError() != GL_NO_ERROR)
        ;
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
        memcpy(origin, r->root_min, sizeof origin);
        scale = r->root_size;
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
    uniform3(prog, "u_eye", eye);
    uniform3(prog, "u_right", v->right);
    uniform3(prog, "u_up", v->up);
    uniform3(prog, "u_forward", v->forward);
    uniform1(prog, "u_tan_half_fov", v->tan_half_fov);
    uniform1(prog, "u_aspect", v->aspect);
    uniform1(prog, "u_termination", rs->termination);
    uniform1(prog, "u_world_scale", scale);
    uniform3(prog, "u_scene_lo", lo);
    uniform3(prog, "u_scene_hi", hi);
    double step;
    if (rs->step_world > 0) {
        step = rs->step_world;
    } else if (r->has_grid) {
        step = rs->step_voxels * fmin(r->gspacing[0], fmin(r->gspacing[1], r->gspacing[2]));
    } else {
        step = scale; /* no grid: steps come from the particles alone */
    }
    uniform1(prog, "u_step", step * inv);
    if (r->has_grid) {
        double glo[3], ghi[3], gor[3], gis[3], gd[3];
        for (int a = 0; a < 3; ++a) {
            glo[a] = (r->glo[a] - origin[a]) * inv;
            ghi[a] = (r->ghi[a] - origin[a]) * inv;
            gor[a] = (r->gorigin[a] - origin[a]) * inv;
            gis[a] = scale / r->gspacing[a];
            gd[a] = (double)r->gdims[a];
        }
        uniform3(prog, "u_grid_lo", glo);
        uniform3(prog, "u_grid_hi", ghi);
        uniform3(prog, "u_grid_origin", gor);
        uniform3(prog, "u_grid_inv_spacing", gis);
        uniform3(prog, "u_grid_dims", gd);
        uniform1(prog, "u_tf_size", TF_SIZE);
        glBindTextureUnit(0, r->grid_tex);
        glBindTextureUnit(1, r->tf_tex);
        glProgramUniform1i(prog, glGetUniformLocation(prog, "u_grid"), 0);
        glProgramUniform1i(prog, glGetUniformLocation(prog, "u_tf"), 1);
    }
    if (r->has_particles) {
        double zero[3] = {0, 0, 0};
        uniform3(prog, "u_oct_min", zero);
        uniform1(prog, "u_oct_size", 1.0);
        uniform1(prog, "u_kappa", r->kappa);
        uniform1(prog, "u_particle_step", rs->particle_step);
    }
    if (key & F_SPLATS)
        insitu__splat_bind(r->splat, prog, 2, 3);
    if (r->has_particles) {
        /* attached every draw: the buffers are replaced when they grow, and the splats swap
         * in their near octree */
        static const GLenum formats[4] = {GL_RG32UI, GL_R32UI, GL_RGBA32F, GL_RG32UI};
        static const char *const names[4] = {"u_tb_nodes", "u_tb_entries", "u_tb_points", "u_tb_colors"};
        GLuint src[4] = {r->ssbo[0], r->ssbo[1], r->ssbo[2], r->ssbo[3]};
        if (key & F_SPLATS)
            insitu__splat_near_buffers(r->splat, &src[0], &src[1]);
        for (int i = 0; i < 4; ++i) {
            if (!r->tbo[i]) {
                glCreateTextures(GL_TEXTURE_BUFFER, 1, &r->tbo[i]);
                NAMES_NEW(r, 1);
            }
            glTextureBuffer(r->tbo[i], formats[i], src[i]);
            glBindTextureUnit((GLuint)(4 + i), r->tbo[i]);
            glProgramUniform1i(prog, glGetUniformLocation(prog, names[i]), 4 + i);
        }
    }
    int nimg = (key & F_LAYERS) ? 4 : 2;
    for (int i = 0; i < nimg; ++i)
        glBindImageTexture((GLuint)i, r->targets[i], 0, GL_FALSE, 0, GL_READ_WRITE, GL_RGBA32F);
    glBindBufferBase(GL_ATOMIC_COUNTER_BUFFER, 0, r->counters);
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
    res = gl_check("raycasting", m);
    if (res != INSITU_OK)
        return res;
    if (counts[1] > 0)
        return insitu__fail(m, INSITU_ERR_GL,
                            "%u rays need more than %d shader loop iterations in one step (an octree leaf "
                            "with about that many overlapping particles); this driver cannot run that",
                            counts[1], r->budget);
    if (counts[0] > 0)
        return insitu__fail(m, INSITU_ERR_GL, "%u rays unfinished after %d passes", counts[0], pass + 1);
    size_t px = (size_t)v->width * (size_t)v->height;
    float *tmp = malloc(px * 4 * sizeof(float) * 2);
    if (!tmp)
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory reading back %dx%d", v->width, v->height);
    float *st1 = tmp + px * 4;
    GLsizei bytes = (GLsizei)(px * 4 * sizeof(float));
    glPixelStorei(GL_PACK_ALIGNMENT, 4);
    glGetTextureImage(r->targets[0], 0, GL_RGBA, GL_FLOAT, bytes, tmp);
    glGetTextureImage(r->targets[1], 0, GL_RGBA, GL_FLOAT, bytes, st1);
    int w = v->width, h = v->height;
    double samples = 0.0;
    for (size_t i = 0; i < px; ++i)
        samples += floor(0.5 * st1[4 * i + 3]);   /* w = 2 * samples + splat done */
    r->last_samples = samples / (double)px;
    for (int y = 0; y < h; ++y) { /* GL rows go bottom up; frames top down */
        const float *src = tmp + (size_t)(h - 1 - y) * (size_t)w * 4;
        const float *s1 = st1 + (size_t)(h - 1 - y) * (size_t)w * 4;
        float *dst = frame->rgba + (size_t)y * (size_t)w * 4;
        for (int x = 0; x < w; ++x) {
            dst[4 * x] = src[4 * x];
            dst[4 * x + 1] = src[4 * x + 1];
            dst[4 * x + 2] = src[4 * x + 2];
            dst[4 * x + 3] = 1.0f - src[4 * x + 3];
            if (key & F_DEPTH)
                frame->depth[(size_t)y * (size_t)w + (size_t)x] = s1[4 * x + 2];
        }
    }
    if (key & F_LAYERS) {
        float *outs[2] = {frame->grid_rgba, frame->points_rgba};
        for (int k = 0; k < 2; ++k) {
            if (!outs[k])
                continue;
            glGetTextureImage(r->targets[2 + k], 0, GL_RGBA, GL_FLOAT, bytes, tmp);
            for (int y = 0; y < h; ++y)
                memcpy(outs[k] + (size_t)y * (size_t)w * 4, tmp + (size_t)(h - 1 - y) * (size_t)w * 4,
                       (size_t)w * 4 * sizeof(float));
        }
    }
    free(tmp);
    return gl_check("reading the frame back", m);
}

int insitu__renderer_last_passes(const insitu__renderer *r)
{
    return r->last_passes;
}

/* How updates edit the leaf lists (octree.c, HOLES and DENSE LISTS). Dense lists are edited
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
    r->budget = !r->software ? 4000000 : r->holes ? 65535 / 20 - 64 : 65535 / 16 - 64;
}

bool insitu__renderer_list_holes(const insitu__renderer *r)
{
    return r && r->holes;
}

void insitu__renderer_set_budget(insitu__renderer *r, int budget)
{
    if (r && budget >= 1024)
        r->budget = budget;
}

long insitu__renderer_gl_objects(const insitu__renderer *r)
{
    return r ? r->gl_names : 0;
}

double insitu__renderer_last_samples(const insitu__renderer *r)
{
    return r->last_samples;
}

size_t insitu__renderer_gpu_bytes(const insitu__renderer *r)
{
    size_t b = r->has_grid ? r->grid_bytes + TF_SIZE * 16 : 0;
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
    return r->has_particles ? r->tree : NULL;
}

const uint32_t *insitu__renderer_slots(const insitu__renderer *r, size_t *count)
{
    if (count)
        *count = r->has_particles && r->slots_valid ? r->slots.count : 0;
    return r->has_particles && r->slots_valid ? r->slot_src : NULL;
}

void insitu__renderer_last_update(const insitu__renderer *r, insitu__particle_update *out)
{
    if (out) {
        *out = r->last;
        out->leaf_threshold = r->tree ? r->tree_threshold : 0;
    }
}

void insitu__renderer_set_update_policy(insitu__renderer *r, insitu__update_policy p)
{
    r->policy = p;
}

/* Reads the octree buffers back from GL, for the test that decodes them. */
insitu_result insitu__renderer_shuffle_lists(insitu__renderer *r, uint64_t seed, insitu__msg *m)
{
    if (!r->has_particles)
        return insitu__fail(m, INSITU_ERR_CALL_ORDER, "no particles uploaded");
    insitu__octree_shuffle_lists(r->tree, seed);
    size_t ne = 0;
    const uint32_t *e = insitu__octree_entries(r->tree, &ne);
    if (ne > 0)
        glNamedBufferSubData(r->ssbo[1], 0, (GLsizeiptr)(ne * sizeof *e), e);
    return gl_check("uploading the shuffled lists", m);
}

void insitu__renderer_set_copy_points(insitu__renderer *r, bool on)
{
    r->copy_points = on;
}

void insitu__renderer_set_fresh_builds(insitu__renderer *r, bool on)
{
    r->fresh_builds = on;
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
    glGetNamedBufferSubData(r->ssbo[2], 0, (GLsizeiptr)(n * 4 * sizeof *p), p);
    glGetNamedBufferSubData(r->ssbo[3], 0, (GLsizeiptr)(n * 2 * sizeof *c), c);
    insitu_result res = gl_check("reading point buffers back", m);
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
    insitu_result res = insitu__octree_encode(r->tree, &gpu, m);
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
    glGetNamedBufferSubData(r->ssbo[0], 0, (GLsizeiptr)(nw * sizeof *n), n);
    glGetNamedBufferSubData(r->ssbo[1], 0, (GLsizeiptr)(ne * sizeof *e), e);
    res = gl_check("reading octree buffers back", m);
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
