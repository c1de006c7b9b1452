/* extinction.c -- how much each layer absorbs: particles normalised to the field the
 * simulation means ([particles] normalize_by), and an exposure picked from the data at the
 * first step ([particles] sigma = auto, [grid] opacity_scale = auto).
 *
 * Normalised kernels. A particle's extinction is sigma_p exp(-kappa |x-c|^2 / r^2) inside its
 * radius r. Over the ball it integrates to sigma_p r^3 I(kappa), with
 *
 *     I(kappa) = 4 pi Int_0^1 s^2 exp(-kappa s^2) ds
 *              = pi^(3/2) erf(sqrt(kappa)) / kappa^(3/2) - 2 pi exp(-kappa) / kappa
 *
 * (4 pi / 3 as kappa -> 0; 0.66401 at the default kappa = 4). With normalize_by = ATTRIBUTE
 *
 *     sigma_p = sigma q_p / (r_p^3 I(kappa)),    q_p the particle's value of the attribute,
 *
 * so each kernel carries exactly sigma q_p: overlapping kernels of any size add up to sigma
 * times the density of q (with q = mass, the SPH density as yt's SPH renderer normalises it),
 * and a ray's optical depth is sigma times the column density of q. `number` takes q_p = 1.
 * sigma is then an extinction per unit length per unit of q's density (per mass / length^3).
 *
 * Auto exposure. sigma = auto picks sigma at the first step that has particles with any
 * extinction, from the optical depths of axis-aligned rays through the box of the particles'
 * centres (their 0.5 to 99.5 percentiles, widened by the geometric mean radius) that meet a
 * particle: each sampled kernel's integral sigma_p r_p^3 I(kappa) is spread evenly over the
 * cells of a 2D grid (cell about the geometric mean radius, at most 256 a side) whose centres
 * its disc covers, for the three axis projections. The picked sigma brings the median of those
 * optical depths to 1, or their 90th percentile down to 3 (alpha 0.95) where that is lower:
 * the median ray shows, and at most about a tenth of them saturate. The estimate costs O(N log N)
 * once (particles subsampled to 200,000), reads no camera and is invariant under a change of
 * units. The grid's opacity_scale = auto does the same with the columns of its extinction
 * (transfer function at each voxel, on at most 128 samples an axis). The value
 * picked is logged at INFO and kept for the rest of the run. */
#include "extinction.h"
#include "context_int.h"
#include "transfer.h"
#include "util.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define AUTO_TAU_MEDIAN 1.0 /* the median ray's optical depth */
#define AUTO_TAU_P90 3.0    /* at most, at the 90th percentile (alpha 0.95) */
#define AUTO_MAX_SAMPLES 200000
#define AUTO_MAX_CELLS 256
#define AUTO_GRID_SAMPLES 128

double insitu__kernel_integral(double kappa)
{
    if (kappa < 1e-4) /* the closed form cancels: its series, 4 pi (1/3 - kappa/5 + kappa^2/14) */
        return 4.0 * INSITU__PI * (1.0 / 3.0 - kappa / 5.0 + kappa * kappa / 14.0);
    return pow(INSITU__PI / kappa, 1.5) * erf(sqrt(kappa)) - 2.0 * INSITU__PI * exp(-kappa) / kappa;
}

static size_t dsize(insitu_dtype t)
{
    return t == INSITU_FLOAT64 ? 8 : 4;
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

insitu_result insitu__normalize_particles(insitu_context *ctx)
{
    const insitu__config *c = &ctx->cfg;
    insitu__particle_set *ps = &ctx->pset;
    const insitu_particles *p = &ctx->particles;
    size_t n = p->count;
    if (c->normalize == INSITU__NORMALIZE_NONE || n == 0)
        return INSITU_OK;
    const insitu_attribute *a = NULL;
    if (c->normalize == INSITU__NORMALIZE_ATTRIBUTE) {
        for (size_t i = 0; i < p->attribute_count && !a; ++i)
            if (!strcmp(p->attributes[i].name, c->normalize_by))
                a = &p->attributes[i];
        if (!a)
            return insitu__set_error(ctx, INSITU_ERR_INVALID_ARGUMENT,
                                     "[particles] normalize_by = %s, but no attribute of that name was handed over",
                                     c->normalize_by);
    }
    double inv_i = 1.0 / insitu__kernel_integral(ps->kappa);
    size_t st = a ? (a->stride ? a->stride : dsize(a->dtype)) : 0;
    for (size_t i = 0; i < n; ++i) {
        double q = a ? value_at(a->dtype, a->values, st, i) : 1.0;
        if (!(q >= 0) || !isfinite(q))
            q = 0.0; /* a NaN or negative amount carries nothing: transparent, like a NaN colour */
        double r = ps->radius[i];
        double s = ps->sigma[i] * inv_i * (q / r) / r / r; /* r^3 alone under- or overflows sooner */
        ps->sigma[i] = isfinite(s) ? s : 0.0;
    }
    return INSITU_OK;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* The p-quantile (0..1) of n sorted values. */
static double quantile(const double *v, size_t n, double p)
{
    return n ? v[(size_t)(p * (double)(n - 1) + 0.5)] : 0.0;
}

/* Sorts the n positive optical depths and returns the factor that brings their median to
 * AUTO_TAU_MEDIAN, or their 90th percentile down to AUTO_TAU_P90 where that is smaller;
 * 0 for none. */
static double exposure_factor(double *tau, size_t n)
{
    if (n == 0)
        return 0.0;
    qsort(tau, n, sizeof *tau, cmp_double);
    double med = quantile(tau, n, 0.5), p90 = quantile(tau, n, 0.9);
    return fmin(AUTO_TAU_MEDIAN / med, AUTO_TAU_P90 / p90);
}

/* The exposure factor of the particles' optical depths over axis-aligned rays through the
 * box of their centres' 0.5 to 99.5 percentiles (outliers would add sparse area) widened by
 * their geometric mean radius, over the rays that meet a particle (see the top of the file);
 * 0 when nothing absorbs; -1 when out of memory. */
static double particle_exposure(const insitu__particle_set *ps)
{
    double logr = 0;
    size_t used = 0;
    for (size_t i = 0; i < ps->count; ++i)
        if (ps->sigma[i] > 0) {
            logr += log(ps->radius[i]);
            used++;
        }
    if (used == 0)
        return 0.0;
    double cell = exp(logr / (double)used);
    size_t every = used > AUTO_MAX_SAMPLES ? (used + AUTO_MAX_SAMPLES - 1) / AUTO_MAX_SAMPLES : 1;
    size_t ns = (used + every - 1) / every;
    double *col = calloc((size_t)3 * AUTO_MAX_CELLS * AUTO_MAX_CELLS + ns, sizeof *col);
    if (!col)
        return -1.0;
    double lo[3], hi[3], *c = col + (size_t)3 * AUTO_MAX_CELLS * AUTO_MAX_CELLS;
    for (int k = 0; k < 3; ++k) {
        size_t m = 0, seen = 0;
        for (size_t i = 0; i < ps->count; ++i)
            if (ps->sigma[i] > 0 && seen++ % every == 0 && m < ns)
                c[m++] = ps->pos[3 * i + k];
        qsort(c, m, sizeof *c, cmp_double);
        lo[k] = quantile(c, m, 0.005) - cell;
        hi[k] = quantile(c, m, 0.995) + cell;
    }
    double kint = insitu__kernel_integral(ps->kappa);
    size_t nonzero = 0;
    for (int axis = 0; axis < 3; ++axis) {
        int u = (axis + 1) % 3, v = (axis + 2) % 3;
        double ext[2] = {hi[u] - lo[u], hi[v] - lo[v]};
        int nc[2];
        for (int k = 0; k < 2; ++k) {
            double want = ceil(ext[k] / cell);
            nc[k] = want < 1 ? 1 : want > AUTO_MAX_CELLS ? AUTO_MAX_CELLS : (int)want;
        }
        double du = ext[0] / nc[0], dv = ext[1] / nc[1];
        double *g = col + nonzero;
        memset(g, 0, (size_t)nc[0] * (size_t)nc[1] * sizeof *g);
        size_t seen = 0;
        for (size_t i = 0; i < ps->count; ++i) {
            if (!(ps->sigma[i] > 0) || seen++ % every)
                continue;
            double r = ps->radius[i];
            double w = (double)every * ps->sigma[i] * r * r * r * kint;
            double cu = (ps->pos[3 * i + u] - lo[u]) / du, cv = (ps->pos[3 * i + v] - lo[v]) / dv;
            double ru = r / du, rv = r / dv;
            if (cu + ru < 0 || cv + rv < 0 || cu - ru > nc[0] || cv - rv > nc[1])
                continue; /* outside the box */
            int i0 = (int)fmax(0, ceil(cu - ru - 0.5)), i1 = (int)fmin(nc[0] - 1, floor(cu + ru - 0.5));
            int j0 = (int)fmax(0, ceil(cv - rv - 0.5)), j1 = (int)fmin(nc[1] - 1, floor(cv + rv - 0.5));
            size_t cover = 0;
            for (int j = j0; j <= j1; ++j)
                for (int ii = i0; ii <= i1; ++ii) {
                    double x = (ii + 0.5 - cu) * du, y = (j + 0.5 - cv) * dv;
                    cover += x * x + y * y <= r * r;
                }
            if (cover == 0) { /* smaller than a cell: all of it in the one holding its centre */
                int ci = (int)fmin(nc[0] - 1, fmax(0, floor(cu))), cj = (int)fmin(nc[1] - 1, fmax(0, floor(cv)));
                g[(size_t)cj * (size_t)nc[0] + (size_t)ci] += w / (du * dv);
                continue;
            }
            double add = w / ((double)cover * du * dv);
            for (int j = j0; j <= j1; ++j)
                for (int ii = i0; ii <= i1; ++ii) {
                    double x = (ii + 0.5 - cu) * du, y = (j + 0.5 - cv) * dv;
                    if (x * x + y * y <= r * r)
                        g[(size_t)j * (size_t)nc[0] + (size_t)ii] += add;
                }
        }
        size_t m = 0, cells = (size_t)nc[0] * (size_t)nc[1];
        for (size_t k = 0; k < cells; ++k)
            if (g[k] > 0 && isfinite(g[k]))
                g[m++] = g[k];
        nonzero += m;
    }
    double f = exposure_factor(col, nonzero);
    free(col);
    return f;
}

insitu_result insitu__auto_sigma(insitu_context *ctx, int64_t step)
{
    insitu__config *c = &ctx->cfg;
    insitu__particle_set *ps = &ctx->pset;
    if (!c->sigma_auto || ps->count == 0)
        return INSITU_OK;
    double f = particle_exposure(ps);
    if (f < 0)
        return insitu__set_error(ctx, INSITU_ERR_OUT_OF_MEMORY, "step %lld: sigma = auto: out of memory",
                                 (long long)step);
    double picked = c->sigma * f;
    if (!(f > 0) || !isfinite(f) || !(picked > 0) || !isfinite(picked)) {
        insitu__log(ctx, INSITU_LOG_DEBUG, "step %lld: [particles] sigma = auto: no particle absorbs yet, "
                    "sigma is picked at a later step", (long long)step);
        return INSITU_OK;
    }
    for (size_t i = 0; i < ps->count; ++i)
        ps->sigma[i] *= f;
    c->sigma = picked;
    c->sigma_auto = false;
    insitu__log(ctx, INSITU_LOG_INFO,
                "step %lld: [particles] sigma = auto picked sigma = %.6g (axis rays through the %zu particles: "
                "median optical depth %g, or %g at the 90th percentile); kept for the rest of the run; write "
                "sigma = %.6g to pin it", (long long)step, picked, ps->count, AUTO_TAU_MEDIAN, AUTO_TAU_P90,
                picked);
    return INSITU_OK;
}

void insitu__auto_grid_opacity(insitu_context *ctx, int64_t step, const insitu__grid_view *gv)
{
    insitu__config *c = &ctx->cfg;
    insitu__transfer *tf = &c->grid_tf;
    if (!c->grid_opacity_auto)
        return;
    int64_t s[3], m[3];
    for (int k = 0; k < 3; ++k) {
        s[k] = (gv->dims[k] + AUTO_GRID_SAMPLES - 1) / AUTO_GRID_SAMPLES;
        m[k] = (gv->dims[k] + s[k] - 1) / s[k];
    }
    /* column sums along x (indexed y,z), y (x,z) and z (x,y) */
    size_t nx = (size_t)m[0], ny = (size_t)m[1], nz = (size_t)m[2];
    size_t total = ny * nz + nx * nz + nx * ny;
    double *col = calloc(total, sizeof *col);
    if (!col) {
        insitu__log(ctx, INSITU_LOG_WARNING, "step %lld: [grid] opacity_scale = auto: out of memory, tried "
                    "again next step", (long long)step);
        return;
    }
    double *cx = col, *cy = col + ny * nz, *cz = cy + nx * nz;
    size_t es = dsize(gv->dtype);
    for (size_t k = 0; k < nz; ++k)
        for (size_t j = 0; j < ny; ++j)
            for (size_t i = 0; i < nx; ++i) {
                size_t gi = i * (size_t)s[0], gj = j * (size_t)s[1], gk = k * (size_t)s[2];
                size_t idx = gi + (size_t)gv->dims[0] * (gj + (size_t)gv->dims[1] * gk);
                double t, rgb[3], xi = 0;
                if (insitu__transfer_scale(tf, value_at(gv->dtype, gv->values, es, idx), &t))
                    insitu__transfer_eval(tf, t, rgb, &xi);
                cx[j + ny * k] += xi * (double)s[0] * gv->spacing[0];
                cy[i + nx * k] += xi * (double)s[1] * gv->spacing[1];
                cz[i + nx * j] += xi * (double)s[2] * gv->spacing[2];
            }
    size_t n = 0;
    for (size_t i = 0; i < total; ++i)
        if (col[i] > 0 && isfinite(col[i]))
            col[n++] = col[i];
    double f = exposure_factor(col, n);
    free(col);
    double picked = tf->opacity_scale * f;
    if (!(f > 0) || !isfinite(f) || !(picked > 0) || !isfinite(picked)) {
        insitu__log(ctx, INSITU_LOG_DEBUG, "step %lld: [grid] opacity_scale = auto: the grid absorbs nowhere "
                    "yet, picked at a later step", (long long)step);
        return;
    }
    tf->opacity_scale = picked;
    c->grid_opacity_auto = false;
    insitu__log(ctx, INSITU_LOG_INFO,
                "step %lld: [grid] opacity_scale = auto picked opacity_scale = %.6g (axis rays through the "
                "grid: median optical depth %g, or %g at the 90th percentile); kept for the rest of the run; "
                "write opacity_scale = %.6g to pin it", (long long)step, picked, AUTO_TAU_MEDIAN, AUTO_TAU_P90,
                picked);
}
