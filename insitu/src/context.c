/* context.c -- the public API's context: create/destroy, errors and logging, and step
 * scheduling (which steps are due, the step's scene handed to the renderer, one frame per
 * camera). What the simulation hands over is checked in scene.c, frames are made in frame.c. */
#define _POSIX_C_SOURCE 200809L
#include "context_int.h"
#include "exr_writer.h"
#include "frame.h"
#include "host.h"
#include "testing.h"
#include "params.h"
#include "scene.h"
#include "util.h"
#include "writer.h"
#include "gl/egl_context.h"
#include "gl/renderer.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <unistd.h>

/* A dead writer's temporary file younger than this is left alone (exr_writer.h says why). */
#define INSITU__STALE_MIN_AGE_S 120.0

static _Thread_local char create_error[sizeof(((insitu__msg *)0)->text)];

void insitu__log(insitu_context *ctx, insitu_log_level level, const char *fmt, ...)
{
    if (!ctx->log || (int)level > ctx->log_level)
        return;
    char buf[2048];
    insitu__locale_saved ls;
    insitu__locale_begin(&ls);
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    insitu__locale_end(&ls);
    ctx->log(ctx->log_user, level, buf);
}

insitu_result insitu__set_error(insitu_context *ctx, insitu_result r, const char *fmt, ...)
{
    insitu__locale_saved ls;
    insitu__locale_begin(&ls);
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(ctx->error, sizeof ctx->error, fmt, ap);
    va_end(ap);
    insitu__locale_end(&ls);
    insitu__log(ctx, INSITU_LOG_ERROR, "%s", ctx->error);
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
    case INSITU_ERR_LIMIT: return "INSITU_ERR_LIMIT: beyond a documented limit";
    case INSITU_ERR_FORKED: return "INSITU_ERR_FORKED: context used in a forked process";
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

/* Whether the largest frame of the config fits in what the host still allows. At create the
 * whole cost counts; at a step (`at_step`) the renderer's render targets, kept between steps,
 * are in use already and so counted by the budget itself. Frames are made one at a time, so
 * the largest camera decides. Small frames skip the look (the budget costs a few file reads). */
static insitu_result check_frame_memory(insitu_context *ctx, bool at_step, const char *what, insitu__msg *m)
{
    const insitu__config *c = &ctx->cfg;
    bool gl = ctx->gl != NULL;
    size_t bpp = insitu__frame_host_bytes_per_pixel(c, gl, gl && !at_step && ctx->software_gl);
    int big = 0;
    uint64_t most = 0;
    for (int i = 0; i < c->camera_count; ++i) {
        uint64_t px = (uint64_t)c->cameras[i].width * (uint64_t)c->cameras[i].height;
        if (px > most) {
            most = px;
            big = i;
        }
    }
    uint64_t need = most * bpp;
    uint64_t readback = gl ? insitu__renderer_readback_bytes(c->cameras[big].width, c->cameras[big].height) : 0;
    need += readback;
    /* write = background: the writer may hold `queue` frames besides the one being made. At a
     * step the frames it holds are allocated already, so the budget has them in use. */
    uint64_t queued = c->background_write && !at_step
                          ? (uint64_t)c->write_queue * most * insitu__frame_host_bytes_per_pixel(c, false, false)
                          : 0;
    need += queued;
    if (at_step && need < ((uint64_t)64 << 20) && !insitu__memory_budget_override())
        return INSITU_OK;
    insitu__memory_budget b;
    insitu__memory_budget_get(&b);
    if (!b.known || need <= b.bytes)
        return INSITU_OK;
    const insitu__camera *cam = &c->cameras[big];
    char rb[160] = "";
    if (gl)
        snprintf(rb, sizeof rb, ", and %.1f MiB for the GL readback", (double)readback / 1048576.0);
    if (queued)
        snprintf(rb + strlen(rb), sizeof rb - strlen(rb),
                 ", and %.1f MiB for the %d frame(s) [output] queue lets the background writer hold",
                 (double)queued / 1048576.0, c->write_queue);
    return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                        "%s[camera %s]: a %dx%d frame needs about %.1f MiB of host memory (%zu bytes a pixel: "
                        "the frame%s%s), more than the %.1f MiB this "
                        "process may still take (%s); lower width and height, drop [output] layers%s, or "
                        "give the job more memory",
                        what, cam->name, cam->width, cam->height, (double)need / 1048576.0, bpp,
                        gl && !at_step && ctx->software_gl ? " and the software rasteriser's render targets" : "",
                        rb, (double)b.bytes / 1048576.0, b.source, queued ? ", lower [output] queue" : "");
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
    ctx->pid = getpid();
    insitu__msg m = {{0}};
    char *text = NULL;
    size_t text_len = 0;
    char base[4096] = "";
    const char *name = desc->params_name ? desc->params_name : "<params>";
    if (!desc->params_path && desc->params_dir)
        snprintf(base, sizeof base, "%s", desc->params_dir);
    if (desc->params_path) {
        insitu_result r = insitu__read_params_file(desc->params_path, &text, &text_len, &m);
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
    insitu_result r = text ? insitu__config_parse_n(text, text_len, name, base, &ctx->cfg, &m)
                           : insitu__config_parse(desc->params_text, name, base, &ctx->cfg, &m);
    free(text);
    if (r != INSITU_OK)
        return create_fail(ctx, r, m.text);
    if (ctx->cfg.log_level >= 0)
        ctx->log_level = ctx->cfg.log_level;
    make_dirs(ctx->cfg.directory);
    {
        const char *cams[INSITU__MAX_CAMERAS];
        for (int i = 0; i < ctx->cfg.camera_count; ++i)
            cams[i] = ctx->cfg.cameras[i].name;
        insitu__stale_report rep;
        insitu__exr_remove_stale(ctx->cfg.directory, ctx->cfg.pattern, cams, ctx->cfg.camera_count,
                                 INSITU__STALE_MIN_AGE_S, &rep);
        if (rep.removed)
            insitu__log(ctx, INSITU_LOG_INFO,
                        "removed %d stale temporary frame file(s) of dead processes from '%s' (%.1f MiB; "
                        "first '%s')", rep.removed, ctx->cfg.directory, (double)rep.bytes / 1048576.0, rep.first);
        if (rep.kept_recent)
            insitu__log(ctx, INSITU_LOG_INFO,
                        "kept %d temporary frame file(s) in '%s' whose process is not alive here but which "
                        "changed within %d s (perhaps another machine's writer); a later run removes them",
                        rep.kept_recent, ctx->cfg.directory, (int)INSITU__STALE_MIN_AGE_S);
    }
    if (ctx->cfg.render.quality != INSITU__QUALITY_REFERENCE) {
        insitu__gl_saved saved;
        insitu__gl_save(&saved);
        r = insitu__gl_open(ctx->cfg.egl_device, &ctx->gl, &m);
        if (r == INSITU_OK)
            r = insitu__renderer_create(&ctx->renderer, &m);
        insitu__gl_end(ctx->gl, &saved);
        if (r != INSITU_OK)
            return create_fail(ctx, r, m.text);
        insitu__log(ctx, INSITU_LOG_INFO, "insitu %s: OpenGL on EGL %s platform: %s", INSITU_VERSION_STRING,
                    insitu__gl_platform(ctx->gl), insitu__gl_renderer(ctx->gl));
        const char *rs = insitu__gl_renderer(ctx->gl);
        ctx->software_gl = rs && (strstr(rs, "llvmpipe") || strstr(rs, "softpipe") || strstr(rs, "swrast"));
    } else {
        insitu__log(ctx, INSITU_LOG_INFO, "insitu %s: quality = reference, CPU reference renderer",
                    INSITU_VERSION_STRING);
    }
    if ((r = check_frame_memory(ctx, false, "", &m)) != INSITU_OK) {
        insitu__msg full;
        insitu__fail(&full, r, "%s: %s", name, m.text);
        return create_fail(ctx, r, full.text);
    }
    if (ctx->cfg.background_write) {
        if ((r = insitu__writer_start(ctx->cfg.write_queue, &ctx->writer, &m)) != INSITU_OK)
            return create_fail(ctx, r, m.text);
        insitu__log(ctx, INSITU_LOG_INFO, "frames are encoded and written by a background writer thread "
                    "(write = background, queue = %d)", ctx->cfg.write_queue);
    }
    *out = ctx;
    return INSITU_OK;
}

static insitu_result take_writer_errors(insitu_context *ctx, bool in_call);

void insitu_destroy(insitu_context **pctx)
{
    if (!pctx || !*pctx)
        return;
    insitu_context *ctx = *pctx;
    bool forked = ctx->pid != getpid();
    /* The writer finishes its queue: those frames are the run's output, and a destroy that
     * waits for at most `queue` frames costs less than frames lost. In a fork child the
     * writer thread is not there (its lock may be held by it in the parent): left alone. */
    if (ctx->writer && !forked) {
        insitu__writer_drain(ctx->writer);
        take_writer_errors(ctx, false);
        insitu__writer_finish(&ctx->writer);
    }
    if (ctx->gl && !forked) {
        insitu__gl_saved saved;
        if (insitu__gl_begin(ctx->gl, &saved, NULL) == INSITU_OK) {
            insitu__renderer_destroy(&ctx->renderer);
            insitu__gl_end(ctx->gl, &saved);
        }
    }
    if (!forked)
        insitu__gl_close(&ctx->gl); /* in a fork child the driver's state is the parent's: left alone */
    insitu__config_free(&ctx->cfg);
    free(ctx->attributes);
    free(ctx->pset.pos);
    free(ctx->pset.radius);
    free(ctx->pset.sigma);
    free(ctx->pset.rgb);
    free(ctx->ids_copy);
    free(ctx);
    *pctx = NULL;
}

/* Frames the background writer failed to write since the last call: each is logged here, on
 * the caller's thread, and the first becomes this call's error (and disables the context
 * with on_error = disable). `in_call`: false from insitu_destroy, which only logs. */
static insitu_result take_writer_errors(insitu_context *ctx, bool in_call)
{
    insitu_result first = INSITU_OK;
    insitu__msg fm, lm;
    int n = ctx->writer ? insitu__writer_take_errors(ctx->writer, &first, &fm, &lm) : 0;
    if (n == 0)
        return INSITU_OK;
    char more[2300] = "";
    if (n > 1)
        snprintf(more, sizeof more, "; %d frame(s) failed in all since the last call, the last: %.2000s", n, lm.text);
    if (!in_call) {
        insitu__log(ctx, INSITU_LOG_ERROR, "insitu_destroy: %s%s", fm.text, more);
        return first;
    }
    insitu__set_error(ctx, first, "%s%s (reported by this call, which did nothing else)", fm.text, more);
    if (ctx->cfg.on_error == INSITU__ON_ERROR_DISABLE) {
        ctx->disabled = true;
        insitu__log(ctx, INSITU_LOG_ERROR, "insitu disabled (on_error = disable); the simulation goes on");
    }
    return first;
}

insitu_result insitu__check_context(insitu_context *ctx)
{
    if (!ctx)
        return INSITU_ERR_INVALID_ARGUMENT;
    /* A forked child has a copy of the context but not the driver's threads and GPU state
     * behind it: an EGL call there hangs. Refuse instead. */
    if (ctx->pid != getpid())
        return insitu__set_error(ctx, INSITU_ERR_FORKED,
                                 "this context was created by process %ld and is used in process %ld (a fork() "
                                 "child): create a new context in the child; insitu_destroy there frees only "
                                 "its host memory", (long)ctx->pid, (long)getpid());
    if (ctx->disabled)
        return INSITU_ERR_DISABLED;
    ctx->error[0] = '\0'; /* the message is the last call's, not an old one */
    if (ctx->writer) {
        insitu_result r = take_writer_errors(ctx, true);
        if (r != INSITU_OK)
            return r;
    }
    return INSITU_OK;
}

insitu_result insitu_get_step_stats(const insitu_context *ctx, insitu_step_stats *out)
{
    if (!ctx || !out)
        return INSITU_ERR_INVALID_ARGUMENT;
    *out = ctx->stats;
    return INSITU_OK;
}

static insitu_result render_step(insitu_context *ctx, int64_t step, double time);

static insitu_result step_failed(insitu_context *ctx, insitu_result r)
{
    ctx->grid_set = false;
    ctx->particles_set = false;
    if (ctx->cfg.on_error == INSITU__ON_ERROR_DISABLE) {
        ctx->disabled = true;
        insitu__log(ctx, INSITU_LOG_ERROR, "insitu disabled (on_error = disable); the simulation goes on");
    }
    return r;
}

insitu_result insitu_step(insitu_context *ctx, int64_t step, double time)
{
    insitu_result r = insitu__check_context(ctx);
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
        return step_failed(ctx, insitu__set_error(ctx, INSITU_ERR_CALL_ORDER,
                                                  "insitu_step(%lld): the params have a [grid] section but no grid was "
                                                  "handed over (insitu_set_grid) since the last step", (long long)step));
    if (c->particles_enabled && !ctx->particles_set)
        return step_failed(ctx, insitu__set_error(ctx, INSITU_ERR_CALL_ORDER,
                "insitu_step(%lld): the params have a [particles] section but no particles "
                "were handed over (insitu_set_particles, count 0 for none) since the last step",
                (long long)step));
    insitu__msg m = {{0}};
    insitu__gl_saved saved;
    if (ctx->gl && (r = insitu__gl_begin(ctx->gl, &saved, &m)) != INSITU_OK)
        return step_failed(ctx, insitu__set_error(ctx, r, "step %lld: %s", (long long)step, m.text));
    r = render_step(ctx, step, time);
    if (ctx->gl)
        insitu__gl_end(ctx->gl, &saved);
    return r;
}

/* The samples a ray needs to cross the scene (its box's diagonal over the ray step) must stay
 * under INSITU__MAX_RAY_SAMPLES, so a tiny step fails the step at once instead of stalling the
 * simulation for hours. The reference renderer does not step. */
static insitu_result check_ray_work(insitu_context *ctx, const insitu__grid_view *gv, insitu__msg *m)
{
    const insitu__render_settings *rs = &ctx->cfg.render;
    if (rs->quality == INSITU__QUALITY_REFERENCE)
        return INSITU_OK;
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    if (gv) {
        for (int a = 0; a < 3; ++a) {
            lo[a] = gv->origin[a] - 0.5 * gv->spacing[a];
            hi[a] = gv->origin[a] + ((double)gv->dims[a] - 0.5) * gv->spacing[a];
        }
    } else if (rs->step_world > 0) {
        const insitu__particle_set *ps = &ctx->pset;
        for (size_t i = 0; i < ps->count; ++i)
            for (int a = 0; a < 3; ++a) {
                lo[a] = fmin(lo[a], ps->pos[3 * i + a] - ps->radius[i]);
                hi[a] = fmax(hi[a], ps->pos[3 * i + a] + ps->radius[i]);
            }
    }
    if (!(hi[0] >= lo[0]))
        return INSITU_OK; /* particles alone: their steps come from the particles */
    double d = 0;
    for (int a = 0; a < 3; ++a)
        d += (hi[a] - lo[a]) * (hi[a] - lo[a]);
    d = sqrt(d);
    double step = rs->step_world > 0 ? rs->step_world
                                     : rs->step_voxels * fmin(gv->spacing[0], fmin(gv->spacing[1], gv->spacing[2]));
    double samples = d / step;
    if (samples <= INSITU__MAX_RAY_SAMPLES)
        return INSITU_OK;
    if (rs->step_world > 0)
        return insitu__fail(m, INSITU_ERR_LIMIT,
                            "[render] step_world = %g needs %.3g samples a ray to cross the %s (diagonal %g), "
                            "more than the limit of %.0f a ray: raise step_world", rs->step_world, samples,
                            gv ? "grid" : "particles", d, INSITU__MAX_RAY_SAMPLES);
    return insitu__fail(m, INSITU_ERR_LIMIT,
                        "[render] step = %g voxels (%g world units) needs %.3g samples a ray to cross the grid "
                        "(%lld x %lld x %lld cells), more than the limit of %.0f a ray: raise step",
                        rs->step_voxels, step, samples, (long long)gv->dims[0], (long long)gv->dims[1],
                        (long long)gv->dims[2], INSITU__MAX_RAY_SAMPLES);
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
        insitu__scene_grid(ctx, step, &gv, &st);
        gvp = &gv;
        if (ctx->renderer && (r = insitu__renderer_set_grid(ctx->renderer, gvp, &ctx->cfg.grid_tf, NULL, &m)) != INSITU_OK)
            return step_failed(ctx, insitu__set_error(ctx, r, "step %lld: grid: %s", (long long)step, m.text));
    }
    if (c->particles_enabled) {
        if ((r = insitu__scene_particles(ctx, step)) != INSITU_OK)
            return step_failed(ctx, r);
        if (ctx->renderer && (r = insitu__renderer_set_particles(ctx->renderer, &ctx->pset, &c->render, &m)) != INSITU_OK)
            return step_failed(ctx, insitu__set_error(ctx, r, "step %lld: particles: %s", (long long)step, m.text));
    }
    st.upload_ms = insitu__now_ms() - t0;
    if ((r = check_ray_work(ctx, gvp, &m)) != INSITU_OK)
        return step_failed(ctx, insitu__set_error(ctx, r, "step %lld: %s", (long long)step, m.text));
    if ((r = check_frame_memory(ctx, true, "", &m)) != INSITU_OK)
        return step_failed(ctx, insitu__set_error(ctx, r, "step %lld: %s", (long long)step, m.text));
    ctx->stats = st;
    insitu_result first = INSITU_OK;
    for (int ci = 0; ci < c->camera_count; ++ci) {
        r = insitu__frame_render(ctx, ci, step, time, gvp, &ctx->stats.render_ms, &ctx->stats.write_ms);
        if (r != INSITU_OK && first == INSITU_OK)
            first = r; /* the other cameras still get their frames */
    }
    if (st.grid_invalid)
        insitu__log(ctx, INSITU_LOG_WARNING, "step %lld: %llu NaN/Inf grid values rendered transparent",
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
        char picked[192] = "";
        if (u.threshold_picked)
            snprintf(picked, sizeof picked, "; leaf_threshold auto picked %d (within %zu bytes)",
                     u.leaf_threshold, u.memory_budget);
        if (u.far_out > 0)   /* points/outliers.c */
            snprintf(picked + strlen(picked), sizeof picked - strlen(picked),
                     "; %zu particles far out of the rest, drawn as splats", u.far_out);
        insitu__log(ctx, INSITU_LOG_INFO,
                    "step %lld: %d frame(s), %zu particles, octree %s (%s): %s, %.1f ms, %zu bytes "
                    "uploaded (estimates: update %.1f ms, rebuild %.1f ms); upload %.1f ms, render "
                    "%.1f ms, write %.1f ms%s",
                    (long long)step, ctx->stats.frames_written, ctx->pset.count,
                    kinds[u.kind <= INSITU__UPDATE_REBUILD ? u.kind : 0], u.why ? u.why : "", moved,
                    u.ms, u.bytes, u.est_update_ms, u.est_rebuild_ms, ctx->stats.upload_ms,
                    ctx->stats.render_ms, ctx->stats.write_ms, picked);
    } else {
        insitu__log(ctx, INSITU_LOG_INFO,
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
