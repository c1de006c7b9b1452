/* scene_util.h -- shared by the render tests: a GL renderer, hand-made transfer functions,
 * image metrics against the reference renderer. */
#ifndef INSITU_TEST_SCENE_UTIL_H
#define INSITU_TEST_SCENE_UTIL_H

#include "check.h"
#include "util.h"
#include "transfer.h"
#include "camera.h"
#include "params.h"
#include "scene.h"
#include "gl/egl_context.h"
#include "gl/renderer.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static insitu__gl *su_gl = NULL;

/* A renderer on whatever EGL offers (llvmpipe on CI). Never skips: no display is a failure. */
static insitu__renderer *su_renderer(void)
{
    insitu__msg m = {{0}};
    insitu_result r = insitu__gl_open(-1, &su_gl, &m);
    if (r != INSITU_OK) {
        fprintf(stderr, "no GL: %s\n", m.text);
        exit(1);
    }
    printf("GL: %s (%s platform)\n", insitu__gl_renderer(su_gl), insitu__gl_platform(su_gl));
    insitu__renderer *ren = NULL;
    r = insitu__renderer_create(&ren, &m);
    if (r != INSITU_OK) {
        fprintf(stderr, "renderer: %s\n", m.text);
        exit(1);
    }
    return ren;
}

static void su_done(insitu__renderer **ren)
{
    insitu__renderer_destroy(ren);
    insitu__gl_close(&su_gl);
}

/* A transfer function with a two-point colormap (sRGB a -> b), fixed range, given curve. */
static void su_transfer(insitu__transfer *tf, const double a[3], const double b[3], double lo, double hi,
                        int n, const double *t, const double *xi)
{
    memset(tf, 0, sizeof *tf);
    tf->cmap.count = 2;
    tf->cmap.x = malloc(2 * sizeof(double));
    tf->cmap.rgb = malloc(6 * sizeof(double));
    tf->cmap.x[0] = 0;
    tf->cmap.x[1] = 1;
    memcpy(tf->cmap.rgb, a, 3 * sizeof(double));
    memcpy(tf->cmap.rgb + 3, b, 3 * sizeof(double));
    tf->range[0] = lo;
    tf->range[1] = hi;
    tf->curve_count = n;
    for (int i = 0; i < n; ++i) {
        tf->curve_t[i] = t[i];
        tf->curve_xi[i] = xi[i];
    }
    tf->opacity_scale = 1.0;
}

static void su_camera(insitu__camera *c, double px, double py, double pz, double lx, double ly, double lz,
                      double fov, int w, int h)
{
    memset(c, 0, sizeof *c);
    strcpy(c->name, "test");
    c->position[0] = px; c->position[1] = py; c->position[2] = pz;
    c->look_at[0] = lx; c->look_at[1] = ly; c->look_at[2] = lz;
    c->up[1] = 1.0;
    c->fov_deg = fov;
    c->width = w;
    c->height = h;
}

/* A grid covering [0,1]^3 with n^3 cells, values from f. */
static double *su_grid(insitu__grid_view *g, int nx, int ny, int nz, double (*f)(double, double, double))
{
    double *v = malloc(sizeof(double) * (size_t)nx * ny * nz);
    g->dims[0] = nx; g->dims[1] = ny; g->dims[2] = nz;
    int dims[3] = {nx, ny, nz};
    for (int a = 0; a < 3; ++a) {
        g->spacing[a] = 1.0 / dims[a];
        g->origin[a] = 0.5 / dims[a];
    }
    for (int k = 0; k < nz; ++k)
        for (int j = 0; j < ny; ++j)
            for (int i = 0; i < nx; ++i)
                v[i + (size_t)nx * (j + (size_t)ny * k)] =
                    f(g->origin[0] + i * g->spacing[0], g->origin[1] + j * g->spacing[1], g->origin[2] + k * g->spacing[2]);
    g->dtype = INSITU_FLOAT64;
    g->values = v;
    return v;
}

typedef struct su_metrics {
    double rmse;      /* over all RGBA components; +inf when any component is not finite */
    double rel_rmse;  /* rmse / rms of the reference; +inf likewise */
    double max_abs;   /* +inf likewise */
    int nonfinite;    /* components where either image holds a NaN or an Inf */
} su_metrics;

/* The metric over the finite components only; `nonfinite` counts the others. Never called
 * directly by a test: su_compare (non-finite fails) or su_compare_nonfinite_ok (a test that
 * expects them, by name) wrap it. */
static inline su_metrics su_compare_finite_(const float *got, const float *ref, size_t n, size_t *first_bad)
{
    su_metrics m = {0, 0, 0, 0};
    double se = 0, sr = 0;
    *first_bad = (size_t)-1;
    for (size_t i = 0; i < n; ++i) {
        if (!isfinite(got[i]) || !isfinite(ref[i])) {
            if (m.nonfinite == 0)
                *first_bad = i;
            m.nonfinite++;
            continue;
        }
        double d = (double)got[i] - ref[i];
        se += d * d;
        sr += (double)ref[i] * ref[i];
        if (fabs(d) > m.max_abs)
            m.max_abs = fabs(d);
    }
    m.rmse = sqrt(se / (double)n);
    m.rel_rmse = sr > 0 ? sqrt(se / sr) : m.rmse;
    return m;
}

/* RMSE, relative RMSE and max |got - ref| over n floats (RGBA components). A NaN or an Inf in
 * either image is a failure of the test (counted in check_failures, the first one named) and
 * makes rmse, rel_rmse and max_abs +inf, so no bound on them can pass either: an image that is
 * NaN where it should be a colour is as wrong as an image can be. */
static su_metrics su_compare(const float *got, const float *ref, size_t n)
{
    size_t first = 0;
    su_metrics m = su_compare_finite_(got, ref, n, &first);
    if (m.nonfinite) {
        fprintf(stderr, "su_compare: %d of %zu components not finite (first at component %zu: got %g, reference %g)\n",
                m.nonfinite, n, first, (double)got[first], (double)ref[first]);
        check_failures++;
        m.rmse = m.rel_rmse = m.max_abs = INFINITY;
    }
    return m;
}

/* The same metric over the finite components alone, for a test that expects non-finite
 * values and says why (`why` is printed when there are any); it checks `nonfinite` itself. */
static inline su_metrics su_compare_nonfinite_ok(const float *got, const float *ref, size_t n, const char *why)
{
    size_t first = 0;
    su_metrics m = su_compare_finite_(got, ref, n, &first);
    if (m.nonfinite)
        printf("su_compare_nonfinite_ok: %d non-finite components skipped (%s)\n", m.nonfinite, why);
    return m;
}

static void su_settings(insitu__render_settings *rs, insitu__quality q)
{
    memset(rs, 0, sizeof *rs);
    insitu__render_preset(q, rs);
}

/* Particle sets for tests: arrays for n particles (at least one of each), set one by one,
 * freed. */
static inline void pset_alloc(insitu__particle_set *ps, size_t n, double kappa)
{
    memset(ps, 0, sizeof *ps);
    ps->count = n;
    ps->pos = calloc(3 * (n ? n : 1), sizeof(double));
    ps->radius = calloc(n ? n : 1, sizeof(double));
    ps->sigma = calloc(n ? n : 1, sizeof(double));
    ps->rgb = calloc(3 * (n ? n : 1), sizeof(double));
    ps->kappa = kappa;
}

static inline void pset_free(insitu__particle_set *ps)
{
    free(ps->pos);
    free(ps->radius);
    free(ps->sigma);
    free(ps->rgb);
    memset(ps, 0, sizeof *ps);
}

static inline void pset_set(insitu__particle_set *ps, size_t i, double x, double y, double z, double r,
                            double sigma, double cr, double cg, double cb)
{
    ps->pos[3 * i] = x; ps->pos[3 * i + 1] = y; ps->pos[3 * i + 2] = z;
    ps->radius[i] = r;
    ps->sigma[i] = sigma;
    ps->rgb[3 * i] = cr; ps->rgb[3 * i + 1] = cg; ps->rgb[3 * i + 2] = cb;
}

#endif
