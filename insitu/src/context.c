/* context.c -- the public API: create/destroy, borrowed views of the simulation's arrays,
 * step scheduling, frames, errors and logging. */
#define _POSIX_C_SOURCE 200809L
#include "internal.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>

struct insitu_context {
    insitu__config cfg;
    insitu__gl *gl;
    insitu__renderer *renderer;
    insitu_log_fn log;
    void *log_user;
    int log_level;
    bool disabled;
    char error[sizeof(((insitu__msg *)0)->text)];
    /* borrowed until the next insitu_step */
    bool grid_set;
    insitu_grid grid;
    bool particles_set;
    insitu_particles particles;
    insitu_attribute *attributes;
    size_t attributes_cap;
    /* owned per-step data */
    insitu__particle_set pset;
    size_t pset_cap;
    insitu_step_stats stats;
};

static _Thread_local char create_error[sizeof(((insitu__msg *)0)->text)];

static void log_msg(insitu_context *ctx, insitu_log_level level, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

static void log_msg(insitu_context *ctx, insitu_log_level level, const char *fmt, ...)
{
    if (!ctx->log || (int)level > ctx->log_level)
        return;
    char buf[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    ctx->log(ctx->log_user, level, buf);
}

/* Records an error on the context (and logs it). */
static insitu_result set_error(insitu_context *ctx, insitu_result r, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

static insitu_result set_error(insitu_context *ctx, insitu_result r, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(ctx->error, sizeof ctx->error, fmt, ap);
    va_end(ap);
    log_msg(ctx, INSITU_LOG_ERROR, "%s", ctx->error);
    return r;
}

const char *insitu_result_string(insitu_result r)
{
    switch (r) {
    case INSITU_OK: return "INSITU_OK: success";
    case INSITU_ERR_INVALID_ARGUMENT: return "INSITU_ERR_INVALID_ARGUMENT: invalid argument";
    case INSITU_ERR_OUT_OF_MEMORY: return "INSITU_ERR_OUT_OF_MEMORY: out of host memory";
    case INSITU_ERR_PARAMS: return "INSITU_ERR_PARAMS: bad params";
    case INSITU_ERR_IO: return "INSITU_ERR_IO: input/output error";
    case INSITU_ERR_NO_DISPLAY: return "INSITU_ERR_NO_DISPLAY: no headless OpenGL 4.5 display";
    case INSITU_ERR_GL: return "INSITU_ERR_GL: OpenGL error";
    case INSITU_ERR_CALL_ORDER: return "INSITU_ERR_CALL_ORDER: call out of order";
    case INSITU_ERR_EXR: return "INSITU_ERR_EXR: OpenEXR error";
    case INSITU_ERR_COLORMAP: return "INSITU_ERR_COLORMAP: bad colormap";
    case INSITU_ERR_DISABLED: return "INSITU_ERR_DISABLED: context disabled by an earlier error";
    case INSITU_ERR_OVERFLOW: return "INSITU_ERR_OVERFLOW: size overflow";
    case INSITU_ERR_INTERNAL: return "INSITU_ERR_INTERNAL: internal error";
    }
    return "unknown insitu_result";
}

const char *insitu_version(void)
{
    return INSITU_VERSION_STRING;
}

void insitu_version_numbers(int *major, int *minor, int *patch)
{
    if (major) *major = INSITU_VERSION_MAJOR;
    if (minor) *minor = INSITU_VERSION_MINOR;
    if (patch) *patch = INSITU_VERSION_PATCH;
}

const char *insitu_last_error(const insitu_context *ctx)
{
    return ctx ? ctx->error : create_error;
}

/* mkdir -p; errors are reported when a frame is written. */
static void make_dirs(const char *path)
{
    char buf[4096];
    size_t n = strlen(path);
    if (n == 0 || n >= sizeof buf)
        return;
    memcpy(buf, path, n + 1);
    for (size_t i = 1; i <= n; ++i) {
        if (buf[i] == '/' || buf[i] == '\0') {
            char c = buf[i];
            buf[i] = '\0';
            mkdir(buf, 0777);
            buf[i] = c;
        }
    }
}

static insitu_result create_fail(insitu_context *ctx, insitu_result r, const char *text)
{
    snprintf(create_error, sizeof create_error, "%s", text);
    if (ctx->log)
        ctx->log(ctx->log_user, INSITU_LOG_ERROR, create_error);
    insitu_destroy(&ctx);
    return r;
}

insitu_result insitu_create(const insitu_desc *desc, insitu_context **out)
{
    create_error[0] = '\0';
    if (!out) {
        snprintf(create_error, sizeof create_error, "insitu_create: out is NULL");
        return INSITU_ERR_INVALID_ARGUMENT;
    }
    *out = NULL;
    if (!desc) {
        snprintf(create_error, sizeof create_error, "insitu_create: desc is NULL");
        return INSITU_ERR_INVALID_ARGUMENT;
    }
    if (!!desc->params_path == !!desc->params_text) {
        snprintf(create_error, sizeof create_error,
                 "insitu_create: set exactly one of desc.params_path and desc.params_text");
        return INSITU_ERR_INVALID_ARGUMENT;
    }
    if ((int)desc->log_level < 0 || desc->log_level > INSITU_LOG_DEBUG) {
        snprintf(create_error, sizeof create_error, "insitu_create: desc.log_level %d is not an insitu_log_level",
                 (int)desc->log_level);
        return INSITU_ERR_INVALID_ARGUMENT;
    }
    insitu_context *ctx = calloc(1, sizeof *ctx);
    if (!ctx) {
        snprintf(create_error, sizeof create_error, "insitu_create: out of memory");
        return INSITU_ERR_OUT_OF_MEMORY;
    }
    ctx->log = desc->log;
    ctx->log_user = desc->log_user;
    ctx->log_level = desc->log_level ? (int)desc->log_level : INSITU_LOG_INFO;
    ctx->stats.step = -1;
    insitu__msg m = {{0}};
    char *text = NULL;
    char base[4096] = "";
    const char *name = desc->params_name ? desc->params_name : "<params>";
    if (desc->params_path) {
        insitu_result r = insitu__read_file(desc->params_path, &text, NULL, &m);
        if (r != INSITU_OK)
            return create_fail(ctx, r, m.text);
        name = desc->params_path;
        const char *slash = strrchr(desc->params_path, '/');
        if (slash) {
            size_t n = (size_t)(slash - desc->params_path);
            if (n >= sizeof base)
                n = sizeof base - 1;
            memcpy(base, desc->params_path, n);
            base[n] = '\0';
            if (n == 0)
                strcpy(base, "/");
        }
    }
    insitu_result r = insitu__config_parse(text ? text : desc->params_text, name, base, &ctx->cfg, &m);
    free(text);
    if (r != INSITU_OK)
        return create_fail(ctx, r, m.text);
    if (ctx->cfg.log_level >= 0)
        ctx->log_level = ctx->cfg.log_level;
    make_dirs(ctx->cfg.directory);
    if (ctx->cfg.render.quality != INSITU__QUALITY_REFERENCE) {
        insitu__gl_saved saved;
        insitu__gl_save(&saved);
        r = insitu__gl_open(ctx->cfg.egl_device, &ctx->gl, &m);
        if (r == INSITU_OK)
            r = insitu__renderer_create(&ctx->renderer, &m);
        insitu__gl_end(ctx->gl, &saved);
        if (r != INSITU_OK)
            return create_fail(ctx, r, m.text);
        log_msg(ctx, INSITU_LOG_INFO, "insitu %s: OpenGL on EGL %s platform: %s", INSITU_VERSION_STRING,
                insitu__gl_platform(ctx->gl), insitu__gl_renderer(ctx->gl));
    } else {
        log_msg(ctx, INSITU_LOG_INFO, "insitu %s: quality = reference, CPU reference renderer",
                INSITU_VERSION_STRING);
    }
    *out = ctx;
    return INSITU_OK;
}

void insitu_destroy(insitu_context **pctx)
{
    if (!pctx || !*pctx)
        return;
    insitu_context *ctx = *pctx;
    if (ctx->gl) {
        insitu__gl_saved saved;
        if (insitu__gl_begin(ctx->gl, &saved, NULL) == INSITU_OK) {
            insitu__renderer_destroy(&ctx->renderer);
            insitu__gl_end(ctx->gl, &saved);
        }
    }
    insitu__gl_close(&ctx->gl);
    insitu__config_free(&ctx->cfg);
    free(ctx->attributes);
    free(ctx->pset.pos);
    free(ctx->pset.radius);
    free(ctx->pset.sigma);
    free(ctx->pset.rgb);
    free(ctx);
    *pctx = NULL;
}

static insitu_result check_ctx(insitu_context *ctx)
{
    if (!ctx)
        return INSITU_ERR_INVALID_ARGUMENT;
    if (ctx->disabled)
        return INSITU_ERR_DISABLED;
    return INSITU_OK;
}

static bool finite3(const double v[3])
{
    return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]);
}

static size_t dtype_size(insitu_dtype t)
{
    return t == INSITU_FLOAT64 ? 8 : t == INSITU_FLOAT32 ? 4 : 0;
}

insitu_result insitu_set_grid(insitu_context *ctx, const insitu_grid *g)
{
    insitu_result r = check_ctx(ctx);
    if (r != INSITU_OK)
        return r;
    ctx->grid_set = false;
    if (!g)
        return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "insitu_set_grid: grid is NULL");
    size_t n = 1;
    for (int a = 0; a < 3; ++a) {
        if (g->dims[a] <= 0)
            return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "insitu_set_grid: dims[%d] = %lld, must be > 0",
                             a, (long long)g->dims[a]);
        if ((uint64_t)g->dims[a] > SIZE_MAX || !insitu__mul_size(n, (size_t)g->dims[a], &n))
            return set_error(ctx, INSITU_ERR_OVERFLOW,
                             "insitu_set_grid: dims %lld x %lld x %lld overflow size_t", (long long)g->dims[0],
                             (long long)g->dims[1], (long long)g->dims[2]);
        if (!(g->spacing[a] > 0) || !isfinite(g->spacing[a]))
            return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                             "insitu_set_grid: spacing[%d] = %g, must be finite and > 0", a, g->spacing[a]);
    }
    if (!finite3(g->origin))
        return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "insitu_set_grid: origin is not finite");
    size_t es = dtype_size(g->dtype), bytes;
    if (!es)
        return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                         "insitu_set_grid: dtype %d is neither INSITU_FLOAT32 nor INSITU_FLOAT64", (int)g->dtype);
    if (!insitu__mul_size(n, es, &bytes))
        return set_error(ctx, INSITU_ERR_OVERFLOW, "insitu_set_grid: %zu values of %zu bytes overflow size_t", n, es);
    if (!g->values)
        return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "insitu_set_grid: values is NULL");
    if (g->name && ctx->cfg.grid_field[0] && strcmp(g->name, ctx->cfg.grid_field) != 0)
        return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                         "insitu_set_grid: field '%s' handed over, the params' [grid] field is '%s'", g->name,
                         ctx->cfg.grid_field);
    if (!ctx->cfg.grid_enabled)
        log_msg(ctx, INSITU_LOG_DEBUG, "insitu_set_grid: no [grid] section, the grid is not rendered");
    ctx->grid = *g;
    ctx->grid_set = true;
    return INSITU_OK;
}

insitu_result insitu_set_particles(insitu_context *ctx, const insitu_particles *p)
{
    insitu_result r = check_ctx(ctx);
    if (r != INSITU_OK)
        return r;
    ctx->particles_set = false;
    if (!p)
        return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "insitu_set_particles: particles is NULL");
    if (p->count > 0) {
        size_t es = dtype_size(p->position_dtype), tmp;
        if (!es)
            return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                             "insitu_set_particles: position_dtype %d is neither INSITU_FLOAT32 nor INSITU_FLOAT64",
                             (int)p->position_dtype);
        bool separate = p->x || p->y || p->z;
        if (separate == (p->xyz != NULL))
            return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                             "insitu_set_particles: set either x, y, z or xyz (exactly one layout)");
        if (separate && !(p->x && p->y && p->z))
            return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "insitu_set_particles: one of x, y, z is NULL");
        size_t stride = p->xyz ? (p->stride ? p->stride : 3 * es) : es;
        if (p->xyz && stride < 3 * es)
            return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                             "insitu_set_particles: stride %zu is smaller than 3 values (%zu bytes)", stride, 3 * es);
        if (!insitu__mul_size(p->count, stride, &tmp))
            return set_error(ctx, INSITU_ERR_OVERFLOW, "insitu_set_particles: count %zu times stride %zu overflows size_t",
                             p->count, stride);
        if (p->radius) {
            size_t rs = dtype_size(p->radius_dtype);
            if (!rs)
                return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                                 "insitu_set_particles: radius_dtype %d is neither INSITU_FLOAT32 nor INSITU_FLOAT64",
                                 (int)p->radius_dtype);
            if (!insitu__mul_size(p->count, p->radius_stride ? p->radius_stride : rs, &tmp))
                return set_error(ctx, INSITU_ERR_OVERFLOW, "insitu_set_particles: count times radius_stride overflows");
        } else if (!(p->constant_radius > 0) || !isfinite(p->constant_radius)) {
            return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                             "insitu_set_particles: constant_radius = %g, must be finite and > 0 when radius is NULL",
                             p->constant_radius);
        }
    }
    if (p->attribute_count && !p->attributes)
        return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "insitu_set_particles: attributes is NULL");
    for (size_t i = 0; i < p->attribute_count; ++i) {
        const insitu_attribute *a = &p->attributes[i];
        if (!a->name || !a->name[0])
            return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "insitu_set_particles: attributes[%zu] has no name", i);
        if (!dtype_size(a->dtype))
            return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "insitu_set_particles: attribute '%s' has a bad dtype",
                             a->name);
        if (p->count && !a->values)
            return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "insitu_set_particles: attribute '%s' values is NULL",
                             a->name);
        size_t tmp;
        if (!insitu__mul_size(p->count, a->stride ? a->stride : dtype_size(a->dtype), &tmp))
            return set_error(ctx, INSITU_ERR_OVERFLOW, "insitu_set_particles: attribute '%s' count times stride overflows",
                             a->name);
        for (size_t j = 0; j < i; ++j)
            if (!strcmp(p->attributes[j].name, a->name))
                return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "insitu_set_particles: attribute '%s' given twice",
                                 a->name);
    }
    if (p->attribute_count > ctx->attributes_cap) {
        insitu_attribute *na = realloc(ctx->attributes, p->attribute_count * sizeof *na);
        if (!na)
            return set_error(ctx, INSITU_ERR_OUT_OF_MEMORY, "insitu_set_particles: out of memory");
        ctx->attributes = na;
        ctx->attributes_cap = p->attribute_count;
    }
    if (p->attribute_count)
        memcpy(ctx->attributes, p->attributes, p->attribute_count * sizeof *ctx->attributes);
    ctx->particles = *p;
    ctx->particles.attributes = ctx->attributes;
    ctx->particles_set = true;
    if (!ctx->cfg.particles_enabled)
        log_msg(ctx, INSITU_LOG_DEBUG, "insitu_set_particles: no [particles] section, particles are not rendered");
    return INSITU_OK;
}

insitu_result insitu_get_step_stats(const insitu_context *ctx, insitu_step_stats *out)
{
    if (!ctx || !out)
        return INSITU_ERR_INVALID_ARGUMENT;
    *out = ctx->stats;
    return INSITU_OK;
}

/* ------------------------------------------------------------------ one rendered step */

static double value_at(insitu_dtype t, const void *base, size_t stride, size_t i)
{
    const char *p = (const char *)base + i * stride;
    if (t == INSITU_FLOAT64) {
        double v;
        memcpy(&v, p, sizeof v);
        return v;
    }
    float f;
    memcpy(&f, p, sizeof f);
    return f;
}

static const insitu_attribute *find_attr(const insitu_particles *p, const char *name)
{
    for (size_t i = 0; i < p->attribute_count; ++i)
        if (!strcmp(p->attributes[i].name, name))
            return &p->attributes[i];
    return NULL;
}

static bool grow(void **p, size_t n, size_t elem)
{
    void *q = realloc(*p, n * elem);
    if (!q)
        return false;
    *p = q;
    return true;
}

/* Resolves the borrowed particle arrays into ctx->pset (double, world, colours, sigma). */
static insitu_result resolve_particles(insitu_context *ctx)
{
    const insitu_particles *p = &ctx->particles;
    const insitu__config *c = &ctx->cfg;
    insitu__particle_set *ps = &ctx->pset;
    size_t n = p->count;
    ps->count = 0;
    ps->kappa = c->kappa;
    ps->ids = NULL;
    if (n == 0)
        return INSITU_OK;
    if (n > ctx->pset_cap) {
        if (n > SIZE_MAX / (3 * sizeof(double)) || !grow((void **)&ps->pos, 3 * n, sizeof(double)) ||
            !grow((void **)&ps->radius, n, sizeof(double)) || !grow((void **)&ps->sigma, n, sizeof(double)) ||
            !grow((void **)&ps->rgb, 3 * n, sizeof(double)))
            return set_error(ctx, INSITU_ERR_OUT_OF_MEMORY, "out of memory for %zu particles", n);
        ctx->pset_cap = n;
    }
    size_t es = dtype_size(p->position_dtype);
    for (size_t i = 0; i < n; ++i) {
        if (p->xyz) {
            size_t stride = p->stride ? p->stride : 3 * es;
            const char *b = (const char *)p->xyz + i * stride;
            for (int a = 0; a < 3; ++a)
                ps->pos[3 * i + a] = value_at(p->position_dtype, b, es, (size_t)a);
        } else {
            ps->pos[3 * i + 0] = value_at(p->position_dtype, p->x, es, i);
            ps->pos[3 * i + 1] = value_at(p->position_dtype, p->y, es, i);
            ps->pos[3 * i + 2] = value_at(p->position_dtype, p->z, es, i);
        }
        double r = p->radius ? value_at(p->radius_dtype, p->radius,
                                        p->radius_stride ? p->radius_stride : dtype_size(p->radius_dtype), i)
                             : p->constant_radius;
        r *= c->radius_scale;
        if (!finite3(&ps->pos[3 * i]))
            return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "particle %zu: position (%g, %g, %g) is not finite", i,
                             ps->pos[3 * i], ps->pos[3 * i + 1], ps->pos[3 * i + 2]);
        if (!(r > 0) || !isfinite(r))
            return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "particle %zu: radius %g must be finite and > 0", i, r);
        ps->radius[i] = r;
        ps->sigma[i] = c->sigma;
    }
    if (c->color_by[0]) {
        const insitu_attribute *a = find_attr(p, c->color_by);
        if (!a)
            return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                             "[particles] color_by = %s, but no attribute of that name was handed over", c->color_by);
        size_t st = a->stride ? a->stride : dtype_size(a->dtype);
        insitu__transfer tf = c->particle_tf;
        if (tf.range_auto)
            insitu__data_range(a->dtype, a->values, n, st, tf.log_scale, tf.range, NULL);
        for (size_t i = 0; i < n; ++i) {
            double t, rgb[3];
            bool ok = insitu__transfer_scale(&tf, value_at(a->dtype, a->values, st, i), &t);
            insitu__transfer_eval(&tf, t, rgb, NULL);
            for (int k = 0; k < 3; ++k)
                ps->rgb[3 * i + k] = rgb[k];
            if (!ok)
                ps->sigma[i] = 0.0; /* NaN attribute: transparent, like the grid */
        }
    } else {
        for (size_t i = 0; i < n; ++i)
            memcpy(&ps->rgb[3 * i], c->color, sizeof c->color);
    }
    if (c->opacity_by[0]) {
        const insitu_attribute *a = find_attr(p, c->opacity_by);
        if (!a)
            return set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                             "[particles] opacity_by = %s, but no attribute of that name was handed over",
                             c->opacity_by);
        size_t st = a->stride ? a->stride : dtype_size(a->dtype);
        insitu__transfer tf = {0};
        tf.log_scale = c->opacity_log;
        memcpy(tf.range, c->opacity_range, sizeof tf.range);
        if (c->opacity_range_auto)
            insitu__data_range(a->dtype, a->values, n, st, tf.log_scale, tf.range, NULL);
        for (size_t i = 0; i < n; ++i) {
            double t;
            bool ok = insitu__transfer_scale(&tf, value_at(a->dtype, a->values, st, i), &t);
            ps->sigma[i] *= ok ? t : 0.0;
        }
    }
    ps->ids = (int64_t *)p->ids;
    ps->count = n;
    return INSITU_OK;
}

typedef struct frame_buffers {
    float *rgba, *grid, *points, *depth, *chan[13];
} frame_buffers;

/* Splits interleaved RGBA into planes for EXR. */
static void planes(const float *rgba, size_t px, float *r, float *g, float *b, float *a)
{
    for (size_t i = 0; i < px; ++i) {
        r[i] = rgba[4 * i];
        g[i] = rgba[4 * i + 1];
        b[i] = rgba[4 * i + 2];
        a[i] = rgba[4 * i + 3];
    }
}

static insitu_result render_camera(insitu_context *ctx, int ci, int64_t step, double time,
                                   const insitu__grid_view *gv, double *render_ms, double *write_ms)
{
    const insitu__config *c = &ctx->cfg;
    const insitu__camera *cam = &c->cameras[ci];
    insitu__view view;
    insitu__camera_view(cam, step, &view);
    size_t px = (size_t)cam->width * (size_t)cam->height;
    unsigned layers = c->layers;
    if (!c->grid_enabled || !c->particles_enabled)
        layers &= ~(unsigned)(INSITU__LAYER_GRID | INSITU__LAYER_POINTS);
    bool want_split = layers & (INSITU__LAYER_GRID | INSITU__LAYER_POINTS);
    size_t floats = px * 4 * (want_split ? 3 : 1) + px + (want_split ? 4 * px : 0) + 4 * px;
    float *mem = calloc(floats, sizeof(float));
    if (!mem)
        return set_error(ctx, INSITU_ERR_OUT_OF_MEMORY, "step %lld, camera %s: out of memory for a %dx%d frame",
                         (long long)step, cam->name, cam->width, cam->height);
    insitu__frame fr = {cam->width, cam->height, mem, NULL, NULL, NULL};
    float *next = mem + 4 * px;
    if (want_split) {
        fr.grid_rgba = next;
        next += 4 * px;
        fr.points_rgba = next;
        next += 4 * px;
    }
    if (layers & INSITU__LAYER_Z) {
        fr.depth = next;
    }
    next += px;
    insitu__msg m = {{0}};
    insitu_result r;
    double t0 = insitu__now_ms();
    if (c->render.quality == INSITU__QUALITY_REFERENCE) {
        insitu__ref_scene scene = {gv, &c->grid_tf, c->particles_enabled ? &ctx->pset : NULL,
                                   c->render.reference_tolerance};
        r = insitu__reference_render(&scene, &view, 0, fr.rgba, fr.grid_rgba, fr.depth, &m);
        if (r == INSITU_OK && fr.points_rgba)
            for (size_t i = 0; i < 4 * px; ++i)
                fr.points_rgba[i] = fr.rgba[i] - fr.grid_rgba[i];
        if (r == INSITU_OK && fr.depth) {
            /* the reference gives distance along the ray: convert to depth along the axis */
            for (int y = 0; y < cam->height; ++y)
                for (int x = 0; x < cam->width; ++x) {
                    size_t i = (size_t)y * (size_t)cam->width + (size_t)x;
                    double d[3];
                    insitu__view_ray(&view, x + 0.5, y + 0.5, d);
                    double cz = d[0] * view.forward[0] + d[1] * view.forward[1] + d[2] * view.forward[2];
                    fr.depth[i] = isfinite(fr.depth[i]) ? (float)(fr.depth[i] * cz) : 3.4e38f;
                }
        }
    } else {
        r = insitu__renderer_draw(ctx->renderer, &view, &c->render, layers, &fr, &m);
    }
    double t1 = insitu__now_ms();
    *render_ms += t1 - t0;
    if (r != INSITU_OK) {
        free(mem);
        return set_error(ctx, r, "step %lld, camera %s: %s", (long long)step, cam->name, m.text);
    }
    /* planes for EXR */
    float *pl = next;
    insitu__exr_image img;
    memset(&img, 0, sizeof img);
    img.width = cam->width;
    img.height = cam->height;
    img.half = c->half;
    img.compression = c->compression;
    img.step = step;
    img.time = time;
    img.has_matrices = true;
    insitu__view_matrices(&view, img.world_to_camera, img.world_to_ndc);
    img.params_text = c->params_text;
    img.camera_name = cam->name;
    static const char *const names[3][4] = {{"R", "G", "B", "A"},
                                            {"grid.R", "grid.G", "grid.B", "grid.A"},
                                            {"points.R", "points.G", "points.B", "points.A"}};
    const float *src[3] = {fr.rgba, fr.grid_rgba, fr.points_rgba};
    float *plane_mem = NULL;
    int nsets = 1 + ((layers & INSITU__LAYER_GRID) ? 1 : 0) + ((layers & INSITU__LAYER_POINTS) ? 1 : 0);
    plane_mem = malloc(sizeof(float) * px * 4 * (size_t)nsets);
    if (!plane_mem) {
        free(mem);
        return set_error(ctx, INSITU_ERR_OUT_OF_MEMORY, "step %lld, camera %s: out of memory for the EXR planes",
                         (long long)step, cam->name);
    }
    (void)pl;
    int set = 0;
    for (int s = 0; s < 3; ++s) {
        if (s == 1 && !(layers & INSITU__LAYER_GRID)) continue;
        if (s == 2 && !(layers & INSITU__LAYER_POINTS)) continue;
        float *base = plane_mem + (size_t)set * 4 * px;
        planes(src[s], px, base, base + px, base + 2 * px, base + 3 * px);
        for (int k = 0; k < 4; ++k) {
            img.channels[img.channel_count].name = names[s][k];
            img.channels[img.channel_count].data = base + (size_t)k * px;
            img.channel_count++;
        }
        set++;
    }
    if (fr.depth) {
        img.channels[img.channel_count].name = "Z";
        img.channels[img.channel_count].data = fr.depth;
        img.channels[img.channel_count].force_float = true;
        img.channel_count++;
    }
    char file[512], path[4608];
    if (!insitu__expand_pattern(c->pattern, cam->name, step, c->step_digits, file, sizeof file) ||
        !insitu__join_path(c->directory, file, path, sizeof path)) {
        free(plane_mem);
        free(mem);
        return set_error(ctx, INSITU_ERR_IO, "step %lld, camera %s: frame path too long", (long long)step, cam->name);
    }
    r = insitu__exr_write(path, &img, &m);
    *write_ms += insitu__now_ms() - t1;
    free(plane_mem);
    free(mem);
    if (r != INSITU_OK)
        return set_error(ctx, r, "step %lld, camera %s: %s", (long long)step, cam->name, m.text);
    ctx->stats.frames_written++;
    return INSITU_OK;
}

static insitu_result render_step(insitu_context *ctx, int64_t step, double time);

static insitu_result step_failed(insitu_context *ctx, insitu_result r)
{
    ctx->grid_set = false;
    ctx->particles_set = false;
    if (ctx->cfg.on_error == INSITU__ON_ERROR_DISABLE) {
        ctx->disabled = true;
        log_msg(ctx, INSITU_LOG_ERROR, "insitu disabled (on_error = disable); the simulation goes on");
    }
    return r;
}

insitu_result insitu_step(insitu_context *ctx, int64_t step, double time)
{
    insitu_result r = check_ctx(ctx);
    if (r != INSITU_OK)
        return r;
    const insitu__config *c = &ctx->cfg;
    int64_t phase = step % c->every;
    if (phase != 0) {
        ctx->grid_set = false;
        ctx->particles_set = false;
        return INSITU_OK;
    }
    if (c->grid_enabled && !ctx->grid_set)
        return step_failed(ctx, set_error(ctx, INSITU_ERR_CALL_ORDER,
                                          "insitu_step(%lld): the params have a [grid] section but no grid was "
                                          "handed over (insitu_set_grid) since the last step", (long long)step));
    if (c->particles_enabled && !ctx->particles_set)
        return step_failed(ctx, set_error(ctx, INSITU_ERR_CALL_ORDER,
                                          "insitu_step(%lld): the params have a [particles] section but no particles "
                                          "were handed over (insitu_set_particles, count 0 for none) since the last step",
                                          (long long)step));
    insitu__msg m = {{0}};
    insitu__gl_saved saved;
    if (ctx->gl && (r = insitu__gl_begin(ctx->gl, &saved, &m)) != INSITU_OK)
        return step_failed(ctx, set_error(ctx, r, "step %lld: %s", (long long)step, m.text));
    r = render_step(ctx, step, time);
    if (ctx->gl)
        insitu__gl_end(ctx->gl, &saved);
    return r;
}

/* A due step with its inputs checked, our GL context current. */
static insitu_result render_step(insitu_context *ctx, int64_t step, double time)
{
    const insitu__config *c = &ctx->cfg;
    insitu__msg m = {{0}};
    insitu_result r;
    insitu_step_stats st = {0};
    st.step = step;
    double t0 = insitu__now_ms();
    insitu__grid_view gv, *gvp = NULL;
    if (c->grid_enabled) {
        const insitu_grid *g = &ctx->grid;
        memcpy(gv.dims, g->dims, sizeof gv.dims);
        memcpy(gv.origin, g->origin, sizeof gv.origin);
        memcpy(gv.spacing, g->spacing, sizeof gv.spacing);
        gv.dtype = g->dtype;
        gv.values = g->values;
        gvp = &gv;
        size_t n = (size_t)g->dims[0] * (size_t)g->dims[1] * (size_t)g->dims[2];
        insitu__transfer *tf = &ctx->cfg.grid_tf;
        if (tf->range_auto) {
            if (!insitu__data_range(g->dtype, g->values, n, 0, tf->log_scale, tf->range, &st.grid_invalid))
                log_msg(ctx, INSITU_LOG_WARNING, "step %lld: the grid has no finite%s values; range set to [%g, %g]",
                        (long long)step, tf->log_scale ? " positive" : "", tf->range[0], tf->range[1]);
            else if (tf->range[0] == tf->range[1]) {
                /* a constant field: give it a range so it maps to the middle of the colormap */
                double v = tf->range[0], d = v != 0 ? fabs(v) * 1e-6 : 1e-6;
                tf->range[0] = tf->log_scale ? v / (1 + 1e-6) : v - d;
                tf->range[1] = tf->log_scale ? v * (1 + 1e-6) : v + d;
            }
        } else {
            double dummy[2];
            insitu__data_range(g->dtype, g->values, n, 0, false, dummy, &st.grid_invalid);
        }
        st.grid_range[0] = tf->range[0];
        st.grid_range[1] = tf->range[1];
        if (ctx->renderer && (r = insitu__renderer_set_grid(ctx->renderer, gvp, tf, NULL, &m)) != INSITU_OK)
            return step_failed(ctx, set_error(ctx, r, "step %lld: grid: %s", (long long)step, m.text));
    }
    if (c->particles_enabled) {
        if ((r = resolve_particles(ctx)) != INSITU_OK)
            return step_failed(ctx, r);
        if (ctx->renderer && (r = insitu__renderer_set_particles(ctx->renderer, &ctx->pset, &c->render, &m)) != INSITU_OK)
            return step_failed(ctx, set_error(ctx, r, "step %lld: particles: %s", (long long)step, m.text));
    }
    st.upload_ms = insitu__now_ms() - t0;
    ctx->stats = st;
    insitu_result first = INSITU_OK;
    for (int ci = 0; ci < c->camera_count; ++ci) {
        r = render_camera(ctx, ci, step, time, gvp, &ctx->stats.render_ms, &ctx->stats.write_ms);
        if (r != INSITU_OK && first == INSITU_OK)
            first = r; /* the other cameras still get their frames */
    }
    if (st.grid_invalid)
        log_msg(ctx, INSITU_LOG_WARNING, "step %lld: %llu NaN/Inf grid values rendered transparent",
                (long long)step, (unsigned long long)st.grid_invalid);
    if (c->particles_enabled && ctx->renderer) {
        /* The octree's part: what was done and why, so a user can see what a step costs. */
        insitu__particle_update u;
        insitu__renderer_last_update(ctx->renderer, &u);
        static const char *const kinds[3] = {"none", "incremental", "rebuild"};
        /* A rebuild does not find out which particles crossed leaves: it says how many changed. */
        char moved[160];
        if (u.kind == INSITU__UPDATE_REBUILD)
            snprintf(moved, sizeof moved, "%zu changed", u.changed);
        else
            snprintf(moved, sizeof moved, "%zu moved across leaves (%zu changed%s%s)", u.moved,
                     u.changed, u.kind == INSITU__UPDATE_INCREMENTAL && u.holes
                                    ? "; lists with holes" : "",
                     u.kind == INSITU__UPDATE_INCREMENTAL && u.compacted
                         ? "; entries compacted, uploaded whole" : "");
        char picked[128] = "";
        if (u.threshold_picked)
            snprintf(picked, sizeof picked, "; leaf_threshold auto picked %d (within %zu bytes)",
                     u.leaf_threshold, u.memory_budget);
        log_msg(ctx, INSITU_LOG_INFO,
                "step %lld: %d frame(s), %zu particles, octree %s (%s): %s, %.1f ms, %zu bytes "
                "uploaded (estimates: update %.1f ms, rebuild %.1f ms); upload %.1f ms, render "
                "%.1f ms, write %.1f ms%s",
                (long long)step, ctx->stats.frames_written, ctx->pset.count,
                kinds[u.kind <= INSITU__UPDATE_REBUILD ? u.kind : 0], u.why ? u.why : "", moved,
                u.ms, u.bytes, u.est_update_ms, u.est_rebuild_ms, ctx->stats.upload_ms,
                ctx->stats.render_ms, ctx->stats.write_ms, picked);
    } else {
        log_msg(ctx, INSITU_LOG_INFO,
                "step %lld: %d frame(s), %zu particles, upload %.1f ms, render %.1f ms, write %.1f ms",
                (long long)step, ctx->stats.frames_written, ctx->pset.count, ctx->stats.upload_ms,
                ctx->stats.render_ms, ctx->stats.write_ms);
    }
    ctx->grid_set = false;
    ctx->particles_set = false;
    if (first != INSITU_OK)
        return step_failed(ctx, first);
    return INSITU_OK;
}

const insitu__renderer *insitu__context_renderer(const insitu_context *ctx)
{
    return ctx ? ctx->renderer : NULL;
}
