/* scene.c -- what the simulation hands over each step: insitu_set_grid and
 * insitu_set_particles check and borrow the arrays (until the next insitu_step); a due step
 * turns them into the grid view and the particle set the renderers take (scene.h). */
#include "scene.h"
#include "context_int.h"
#include "extinction.h"
#include "transfer.h"
#include "util.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static bool finite3(const double v[3])
{
    return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]);
}

static double value_at(insitu_dtype t, const void *base, size_t stride, size_t i);

static size_t dtype_size(insitu_dtype t)
{
    return t == INSITU_FLOAT64 ? 8 : t == INSITU_FLOAT32 ? 4 : 0;
}

/* The size of one id of type t (0 meaning INSITU_INT64), 0 for a type ids cannot have. */
static size_t id_size(insitu_dtype t)
{
    return t == 0 || t == INSITU_INT64 || t == INSITU_UINT64 ? 8 : t == INSITU_INT32 || t == INSITU_UINT32 ? 4 : 0;
}

insitu_result insitu_set_grid(insitu_context *ctx, const insitu_grid *g)
{
    insitu_result r = insitu__check_context(ctx);
    if (r != INSITU_OK)
        return r;
    ctx->grid_set = false;
    if (!g)
        return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "insitu_set_grid: grid is NULL");
    size_t n = 1;
    for (int a = 0; a < 3; ++a) {
        if (g->dims[a] <= 0)
            return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "insitu_set_grid: dims[%d] = %lld, must be > 0",
                                     a, (long long)g->dims[a]);
        if ((uint64_t)g->dims[a] > SIZE_MAX || !insitu__mul_size(n, (size_t)g->dims[a], &n))
            return insitu__set_error(ctx, INSITU_ERR_OVERFLOW,
                                     "insitu_set_grid: dims %lld x %lld x %lld overflow size_t", (long long)g->dims[0],
                                     (long long)g->dims[1], (long long)g->dims[2]);
        if (!(g->spacing[a] > 0) || !isfinite(g->spacing[a]))
            return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                                     "insitu_set_grid: spacing[%d] = %g, must be finite and > 0", a, g->spacing[a]);
    }
    if (!finite3(g->origin))
        return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "insitu_set_grid: origin is not finite");
    for (int a = 0; a < 3; ++a) {
        double lo = g->origin[a] - 0.5 * g->spacing[a], hi = g->origin[a] + ((double)g->dims[a] - 0.5) * g->spacing[a];
        if (!(fabs(lo) <= INSITU__MAX_COORD && fabs(hi) <= INSITU__MAX_COORD))
            return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                                     "insitu_set_grid: the grid spans %g to %g along axis %d (origin[%d] = %g, "
                                     "spacing[%d] = %g, dims[%d] = %lld): world coordinates must stay within "
                                     "+-1e30 (the GPU computes in float)",
                                     lo, hi, a, a, g->origin[a], a, g->spacing[a], a, (long long)g->dims[a]);
    }
    size_t es = dtype_size(g->dtype), bytes;
    if (!es)
        return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                                 "insitu_set_grid: dtype %d is neither INSITU_FLOAT32 nor INSITU_FLOAT64", (int)g->dtype);
    if (!insitu__mul_size(n, es, &bytes))
        return insitu__set_error(ctx, INSITU_ERR_OVERFLOW,
                                 "insitu_set_grid: %zu values of %zu bytes overflow size_t", n, es);
    if (!g->values)
        return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "insitu_set_grid: values is NULL");
    if (ctx->cfg.grid_field[0] && (!g->name || strcmp(g->name, ctx->cfg.grid_field) != 0))
        return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                                 "insitu_set_grid: field '%s' handed over, the params' [grid] field is '%s'",
                                 g->name ? g->name : "(no name)", ctx->cfg.grid_field);
    if (!ctx->cfg.grid_enabled)
        insitu__log(ctx, INSITU_LOG_DEBUG, "insitu_set_grid: no [grid] section, the grid is not rendered");
    ctx->grid = *g;
    ctx->grid_set = true;
    return INSITU_OK;
}

insitu_result insitu_set_particles(insitu_context *ctx, const insitu_particles *p)
{
    insitu_result r = insitu__check_context(ctx);
    if (r != INSITU_OK)
        return r;
    ctx->particles_set = false;
    if (!p)
        return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "insitu_set_particles: particles is NULL");
    if (p->count > 0) {
        size_t es = dtype_size(p->position_dtype), tmp;
        if (!es)
            return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                    "insitu_set_particles: position_dtype %d is neither INSITU_FLOAT32 nor INSITU_FLOAT64",
                    (int)p->position_dtype);
        bool separate = p->x || p->y || p->z;
        if (separate == (p->xyz != NULL))
            return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                                     "insitu_set_particles: set either x, y, z or xyz (exactly one layout)");
        if (separate && !(p->x && p->y && p->z))
            return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "insitu_set_particles: one of x, y, z is NULL");
        size_t stride = p->xyz ? (p->stride ? p->stride : 3 * es) : es;
        if (p->xyz && stride < 3 * es)
            return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                    "insitu_set_particles: stride %zu is smaller than 3 values (%zu bytes)", stride, 3 * es);
        if (!insitu__mul_size(p->count, stride, &tmp))
            return insitu__set_error(ctx, INSITU_ERR_OVERFLOW,
                                     "insitu_set_particles: count %zu times stride %zu overflows size_t",
                                     p->count, stride);
        if (p->radius) {
            size_t rs = dtype_size(p->radius_dtype);
            if (!rs)
                return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                        "insitu_set_particles: radius_dtype %d is neither INSITU_FLOAT32 nor INSITU_FLOAT64",
                        (int)p->radius_dtype);
            size_t rstride = p->radius_stride ? p->radius_stride : rs;
            if (!insitu__mul_size(p->count, rstride, &tmp))
                return insitu__set_error(ctx, INSITU_ERR_OVERFLOW,
                                         "insitu_set_particles: count times radius_stride overflows");
            /* as the header promises: every radius checked here, not at the step */
            for (size_t i = 0; i < p->count; ++i) {
                double r = value_at(p->radius_dtype, p->radius, rstride, i);
                double scaled = r * ctx->cfg.radius_scale;
                if (!(r > 0) || !isfinite(scaled) || !(scaled > 0))
                    return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                                             "insitu_set_particles: radius[%zu] = %g%s: radii must be > 0 and, times "
                                             "[particles] radius_scale (%g), finite and > 0", i, r,
                                             isfinite(r) ? "" : " (not finite)", ctx->cfg.radius_scale);
            }
        } else if (!(p->constant_radius > 0) || !isfinite(p->constant_radius * ctx->cfg.radius_scale)) {
            return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                    "insitu_set_particles: constant_radius = %g, must be > 0 and, times [particles] radius_scale, "
                    "finite when radius is NULL", p->constant_radius);
        }
    }
    if (p->ids) {
        size_t is = id_size(p->ids_dtype), tmp;
        if (!is)
            return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                    "insitu_set_particles: ids_dtype %d is none of INSITU_INT64, INSITU_UINT64, INSITU_INT32, "
                    "INSITU_UINT32", (int)p->ids_dtype);
        if (p->ids_stride && p->ids_stride < is)
            return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                    "insitu_set_particles: ids_stride %zu is smaller than one id (%zu bytes)", p->ids_stride, is);
        if (!insitu__mul_size(p->count, p->ids_stride ? p->ids_stride : is, &tmp))
            return insitu__set_error(ctx, INSITU_ERR_OVERFLOW,
                                     "insitu_set_particles: count %zu times ids_stride %zu overflows size_t",
                                     p->count, p->ids_stride);
    }
    if (p->attribute_count && !p->attributes)
        return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT, "insitu_set_particles: attributes is NULL");
    for (size_t i = 0; i < p->attribute_count; ++i) {
        const insitu_attribute *a = &p->attributes[i];
        if (!a->name || !a->name[0])
            return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                                     "insitu_set_particles: attributes[%zu] has no name", i);
        if (!dtype_size(a->dtype))
            return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                                     "insitu_set_particles: attribute '%s' has a bad dtype",
                                     a->name);
        if (p->count && !a->values)
            return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                                     "insitu_set_particles: attribute '%s' values is NULL",
                                     a->name);
        size_t tmp;
        if (!insitu__mul_size(p->count, a->stride ? a->stride : dtype_size(a->dtype), &tmp))
            return insitu__set_error(ctx, INSITU_ERR_OVERFLOW,
                                     "insitu_set_particles: attribute '%s' count times stride overflows",
                                     a->name);
        for (size_t j = 0; j < i; ++j)
            if (!strcmp(p->attributes[j].name, a->name))
                return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                                         "insitu_set_particles: attribute '%s' given twice",
                                         a->name);
    }
    if (p->attribute_count > ctx->attributes_cap) {
        insitu_attribute *na = realloc(ctx->attributes, p->attribute_count * sizeof *na);
        if (!na)
            return insitu__set_error(ctx, INSITU_ERR_OUT_OF_MEMORY, "insitu_set_particles: out of memory");
        ctx->attributes = na;
        ctx->attributes_cap = p->attribute_count;
    }
    if (p->attribute_count)
        memcpy(ctx->attributes, p->attributes, p->attribute_count * sizeof *ctx->attributes);
    ctx->particles = *p;
    ctx->particles.attributes = ctx->attributes;
    ctx->particles_set = true;
    if (!ctx->cfg.particles_enabled)
        insitu__log(ctx, INSITU_LOG_DEBUG, "insitu_set_particles: no [particles] section, particles are not rendered");
    return INSITU_OK;
}

/* ------------------------------------------------------------------ one rendered step */

/* The step's view of the grid insitu_set_grid was handed. [grid] range = auto sets the grid
 * transfer's range from the data here; NaN/Inf values are counted into st. */
void insitu__scene_grid(insitu_context *ctx, int64_t step, insitu__grid_view *gv, insitu_step_stats *st)
{
    const insitu_grid *g = &ctx->grid;
    memcpy(gv->dims, g->dims, sizeof gv->dims);
    memcpy(gv->origin, g->origin, sizeof gv->origin);
    memcpy(gv->spacing, g->spacing, sizeof gv->spacing);
    gv->dtype = g->dtype;
    gv->values = g->values;
    size_t n = (size_t)g->dims[0] * (size_t)g->dims[1] * (size_t)g->dims[2];
    insitu__transfer *tf = &ctx->cfg.grid_tf;
    if (tf->range_auto) {
        if (!insitu__data_range(g->dtype, g->values, n, 0, tf->log_scale, tf->range, &st->grid_invalid))
            insitu__log(ctx, INSITU_LOG_WARNING, "step %lld: the grid has no finite%s values; range set to [%g, %g]",
                        (long long)step, tf->log_scale ? " positive" : "", tf->range[0], tf->range[1]);
        else if (tf->range[0] == tf->range[1]) {
            /* a constant field: give it a range so it maps to the middle of the colormap */
            double v = tf->range[0], d = v != 0 ? fabs(v) * 1e-6 : 1e-6;
            tf->range[0] = tf->log_scale ? v / (1 + 1e-6) : v - d;
            tf->range[1] = tf->log_scale ? v * (1 + 1e-6) : v + d;
        }
    } else {
        double dummy[2];
        insitu__data_range(g->dtype, g->values, n, 0, false, dummy, &st->grid_invalid);
    }
    st->grid_range[0] = tf->range[0];
    st->grid_range[1] = tf->range[1];
    insitu__auto_grid_opacity(ctx, step, gv);
}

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

/* ctx->pset.ids from the borrowed ids: packed int64 ones in place, any other kind copied.
 * Unsigned 64-bit ids keep their bit pattern, so distinct ids stay distinct. */
static insitu_result resolve_ids(insitu_context *ctx)
{
    const insitu_particles *p = &ctx->particles;
    insitu__particle_set *ps = &ctx->pset;
    insitu_dtype t = p->ids_dtype ? p->ids_dtype : INSITU_INT64;
    size_t n = p->count, is = id_size(t), stride = p->ids_stride ? p->ids_stride : is;
    ps->ids_unsigned = t == INSITU_UINT64;
    if (!p->ids || (t == INSITU_INT64 && stride == sizeof(int64_t))) {
        ps->ids = (int64_t *)p->ids;
        return INSITU_OK;
    }
    if (n > ctx->ids_cap) {
        if (n > SIZE_MAX / sizeof(int64_t) || !grow((void **)&ctx->ids_copy, n, sizeof(int64_t)))
            return insitu__set_error(ctx, INSITU_ERR_OUT_OF_MEMORY, "out of memory for the ids of %zu particles", n);
        ctx->ids_cap = n;
    }
    const char *b = (const char *)p->ids;
    for (size_t i = 0; i < n; ++i, b += stride) {
        if (t == INSITU_INT32) {
            int32_t v;
            memcpy(&v, b, sizeof v);
            ctx->ids_copy[i] = v;
        } else if (t == INSITU_UINT32) {
            uint32_t v;
            memcpy(&v, b, sizeof v);
            ctx->ids_copy[i] = v;
        } else {
            uint64_t v;
            memcpy(&v, b, sizeof v);
            memcpy(&ctx->ids_copy[i], &v, sizeof v);
        }
    }
    ps->ids = ctx->ids_copy;
    return INSITU_OK;
}

/* Resolves the borrowed particle arrays into ctx->pset (double, world, colours, sigma). */
insitu_result insitu__scene_particles(insitu_context *ctx, int64_t step)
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
            return insitu__set_error(ctx, INSITU_ERR_OUT_OF_MEMORY, "out of memory for %zu particles", n);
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
        /* Any finite position and radius: the GPU's float never sees world coordinates (the
         * octree's scene space is relative to the bulk's root box, and particles far out of
         * the rest are drawn apart: points/outliers.c). */
        if (!finite3(&ps->pos[3 * i]))
            return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                                     "particle %zu: position (%g, %g, %g) is not finite", i,
                                     ps->pos[3 * i], ps->pos[3 * i + 1], ps->pos[3 * i + 2]);
        if (!(r > 0) || !isfinite(r))
            return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                                     "particle %zu: radius %g must be finite and > 0", i, r);
        ps->radius[i] = r;
        ps->sigma[i] = c->sigma;
    }
    insitu_result nr = insitu__normalize_particles(ctx);
    if (nr != INSITU_OK)
        return nr;
    if (c->color_by[0]) {
        const insitu_attribute *a = find_attr(p, c->color_by);
        if (!a)
            return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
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
            return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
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
    insitu_result ir = resolve_ids(ctx);
    if (ir != INSITU_OK)
        return ir;
    ps->count = n;
    return insitu__auto_sigma(ctx, step);
}
