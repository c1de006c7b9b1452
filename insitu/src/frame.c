/* frame.c -- one camera's frame of a due step: the backend (the GL renderer, or the CPU
 * reference renderer for quality = reference) draws it, its buffers become EXR channels
 * (R G B A, the grid.* and points.* layers, Z), and insitu__exr_write writes the file. */
#include "frame.h"
#include "camera.h"
#include "context_int.h"
#include "exr_writer.h"
#include "params.h"
#include "reference.h"
#include "testing.h"
#include "gl/renderer.h"
#include "util.h"
#include "writer.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Host bytes a pixel of one frame, by whom (README "Reliability" has the measurement):
 * the frame's own buffers here (interleaved RGBA, the grid and points layers, Z; the EXR
 * writer reads the interleaved buffers in place, a chunk at a time) and the GL renderer's
 * render targets (two or four RGBA32F images, kept between steps), which live in host memory
 * on a software rasteriser (llvmpipe) and on the GPU otherwise. The GL readback's bands are
 * not per pixel: insitu__renderer_readback_bytes. */
size_t insitu__frame_host_bytes_per_pixel(const insitu__config *c, bool gl, bool software_gl)
{
    unsigned layers = c->layers;
    if (!c->grid_enabled || !c->particles_enabled)
        layers &= ~(unsigned)(INSITU__LAYER_GRID | INSITU__LAYER_POINTS);
    bool split = layers & (INSITU__LAYER_GRID | INSITU__LAYER_POINTS);
    size_t b = 16 + (split ? 32 : 0) + ((layers & INSITU__LAYER_Z) ? 4 : 0);
    if (gl && software_gl)
        b += split ? 64 : 32;
    return b;
}

/* The first pixel of a frame's colour buffers that is not finite, or SIZE_MAX. */
static size_t first_nonfinite(const float *v, size_t n)
{
    for (size_t i = 0; i < n; ++i)
        if (!isfinite(v[i]))
            return i;
    return SIZE_MAX;
}

insitu_result insitu__frame_render(insitu_context *ctx, int ci, int64_t step, double time,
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
    size_t floats = px * 4 + (want_split ? 8 * px : 0) + ((layers & INSITU__LAYER_Z) ? px : 0);
    float *mem = calloc(floats, sizeof(float));
    if (!mem)
        return insitu__set_error(ctx, INSITU_ERR_OUT_OF_MEMORY, "step %lld, camera %s: out of memory for a %dx%d frame",
                                 (long long)step, cam->name, cam->width, cam->height);
    insitu__frame fr = {cam->width, cam->height, mem, NULL, NULL, NULL};
    float *next = mem + 4 * px;
    if (want_split) {
        fr.grid_rgba = next;
        next += 4 * px;
        fr.points_rgba = next;
        next += 4 * px;
    }
    if (layers & INSITU__LAYER_Z)
        fr.depth = next;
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
        return insitu__set_error(ctx, r, "step %lld, camera %s: %s", (long long)step, cam->name, m.text);
    }
    if (insitu__fault_now() == INSITU__FAULT_NAN_PIXEL)
        fr.rgba[4 * (px / 2) + 1] = NAN;
    /* The safety net under the input checks: a frame with NaN or Inf is no frame. */
    const float *checked[4] = {fr.rgba, fr.grid_rgba, fr.points_rgba, fr.depth};
    static const char *const checked_names[4] = {"RGBA", "grid.RGBA", "points.RGBA", "Z"};
    for (int s = 0; s < 4; ++s) {
        size_t per = s == 3 ? 1 : 4;
        size_t bad = checked[s] ? first_nonfinite(checked[s], per * px) : SIZE_MAX;
        if (bad != SIZE_MAX) {
            free(mem);
            size_t pix = bad / per;
            return insitu__set_error(ctx, INSITU_ERR_LIMIT,
                                     "step %lld, camera %s: the rendered %s holds NaN or Inf (first at pixel "
                                     "%zu, %zu): an input beyond float's range (opacity, sigma, grid spacing or "
                                     "values); no frame written", (long long)step, cam->name, checked_names[s],
                                     pix % (size_t)cam->width, pix / (size_t)cam->width);
        }
    }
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
    for (int s = 0; s < 3; ++s) {
        if (s == 1 && !(layers & INSITU__LAYER_GRID)) continue;
        if (s == 2 && !(layers & INSITU__LAYER_POINTS)) continue;
        /* interleaved: the writer reads every fourth float, no planar copy */
        for (int k = 0; k < 4; ++k) {
            img.channels[img.channel_count].name = names[s][k];
            img.channels[img.channel_count].data = src[s] + k;
            img.channels[img.channel_count].stride = 4;
            img.channel_count++;
        }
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
        free(mem);
        return insitu__set_error(ctx, INSITU_ERR_IO,
                                 "step %lld, camera %s: frame path too long", (long long)step, cam->name);
    }
    if (ctx->writer) {
        /* The frame's buffers go to the writer as they are: no copy, and the step is done
         * with them. */
        insitu__write_job job;
        job.img = img;
        job.pixels = mem;
        job.bytes = floats * sizeof(float);
        memcpy(job.path, path, sizeof job.path);
        snprintf(job.camera, sizeof job.camera, "%s", cam->name);
        job.step = step;
        double waited = 0;
        r = insitu__writer_submit(ctx->writer, &job, &waited, &m);
        *write_ms += insitu__now_ms() - t1;
        if (r != INSITU_OK)
            return insitu__set_error(ctx, r, "step %lld, camera %s: %s", (long long)step, cam->name, m.text);
        if (waited > 0)
            insitu__log(ctx, INSITU_LOG_INFO,
                        "step %lld, camera %s: the background writer holds [output] queue = %d frames: the "
                        "step waited %.1f ms for room", (long long)step, cam->name, c->write_queue, waited);
        ctx->stats.frames_written++;
        return INSITU_OK;
    }
    r = insitu__exr_write(path, &img, &m);
    *write_ms += insitu__now_ms() - t1;
    free(mem);
    if (r != INSITU_OK)
        return insitu__set_error(ctx, r, "step %lld, camera %s: %s", (long long)step, cam->name, m.text);
    ctx->stats.frames_written++;
    return INSITU_OK;
}
