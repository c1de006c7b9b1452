/* test_reference.c -- the CPU reference renderer against closed forms and itself. */
#include "util.h"
#include "colormap.h"
#include "transfer.h"
#include "camera.h"
#include "scene.h"
#include "reference.h"
#include "check.h"

#include <stdint.h>

static double now_ms(void) { return insitu__now_ms(); }

/* A transfer with a 2-point colormap (sRGB-encoded ends c0, c1), range [0, 1], linear scale,
 * and an opacity curve of n points. */
static void make_tf(insitu__transfer *tf, const double c0[3], const double c1[3], int n,
                    const double *ct, const double *cxi)
{
    memset(tf, 0, sizeof *tf);
    tf->cmap.count = 2;
    tf->cmap.x = malloc(2 * sizeof(double));
    tf->cmap.rgb = malloc(6 * sizeof(double));
    tf->cmap.x[0] = 0.0;
    tf->cmap.x[1] = 1.0;
    for (int k = 0; k < 3; ++k) {
        tf->cmap.rgb[k] = c0[k];
        tf->cmap.rgb[3 + k] = c1[k];
    }
    tf->range[0] = 0.0;
    tf->range[1] = 1.0;
    tf->curve_count = n;
    for (int i = 0; i < n; ++i) {
        tf->curve_t[i] = ct[i];
        tf->curve_xi[i] = cxi[i];
    }
    tf->opacity_scale = 1.0;
}

static void free_tf(insitu__transfer *tf) { insitu__colormap_free(&tf->cmap); }

static void normalize(double v[3])
{
    double l = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    v[0] /= l; v[1] /= l; v[2] /= l;
}

static bool all_finite(const float *p, size_t n)
{
    for (size_t i = 0; i < n; ++i)
        if (!isfinite(p[i]))
            return false;
    return true;
}

/* A particle set of n particles, all arrays malloc'd. */
typedef struct pbuf {
    insitu__particle_set ps;
} pbuf;

static void pbuf_init(pbuf *b, size_t n, double kappa)
{
    memset(b, 0, sizeof *b);
    b->ps.count = n;
    b->ps.pos = calloc(3 * n, sizeof(double));
    b->ps.radius = calloc(n, sizeof(double));
    b->ps.sigma = calloc(n, sizeof(double));
    b->ps.rgb = calloc(3 * n, sizeof(double));
    b->ps.kappa = kappa;
}

static void pbuf_set(pbuf *b, size_t i, const double c[3], double r, double sigma, const double rgb[3])
{
    for (int k = 0; k < 3; ++k) {
        b->ps.pos[3 * i + k] = c[k];
        b->ps.rgb[3 * i + k] = rgb[k];
    }
    b->ps.radius[i] = r;
    b->ps.sigma[i] = sigma;
}

static void pbuf_free(pbuf *b)
{
    free(b->ps.pos);
    free(b->ps.radius);
    free(b->ps.sigma);
    free(b->ps.rgb);
}

/* Closed form of DESIGN.md: the whole chord at impact distance d. */
static double tau_closed(double sigma, double r, double kappa, double d)
{
    if (d >= r)
        return 0.0;
    return sigma * exp(-kappa * d * d / (r * r)) * r * sqrt(INSITU__PI / kappa) *
           erf(sqrt(kappa * (1.0 - d * d / (r * r))));
}

/* A pinhole view looking from eye at target. */
static void make_view(insitu__view *v, const double eye[3], const double target[3], double fov,
                      int w, int h)
{
    insitu__camera c;
    memset(&c, 0, sizeof c);
    memcpy(c.position, eye, sizeof c.position);
    memcpy(c.look_at, target, sizeof c.look_at);
    c.up[1] = 1.0;
    c.fov_deg = fov;
    c.width = w;
    c.height = h;
    insitu__camera_view(&c, 0, v);
}

/* ------------------------------------------------------------------ constant_cube */

static void constant_cube(void)
{
    /* 8^3 cells of 0.25: the box is [-1, 1]^3. */
    enum { N = 8 };
    static double vals[N * N * N];
    static float valsf[N * N * 2];
    for (int i = 0; i < N * N * N; ++i)
        vals[i] = 0.5;
    for (int i = 0; i < N * N * 2; ++i)
        valsf[i] = 0.5f;
    insitu__grid_view g = {{N, N, N}, {-0.875, -0.875, -0.875}, {0.25, 0.25, 0.25},
                           INSITU_FLOAT64, vals};
    const double c0[3] = {0.1, 0.5, 0.9}, c1[3] = {0.9, 0.7, 0.2};
    const double sigmas[] = {0.0, 0.01, 0.5, 3.0, 20.0, 1e8};
    for (size_t si = 0; si < sizeof sigmas / sizeof sigmas[0]; ++si) {
        double sigma = sigmas[si], t0 = 0.0;
        insitu__transfer tf;
        make_tf(&tf, c0, c1, 1, &t0, &sigma);
        double col[3], xi;
        insitu__transfer_eval(&tf, 0.5, col, &xi);
        insitu__ref_scene sc = {&g, &tf, NULL, 1e-10};

        /* straight through the middle, from outside and from inside the box */
        const double eyes[2][3] = {{0, 0, -5}, {0.1, -0.2, 0.0}};
        const double Ls[2] = {2.0, 1.0}, s_in[2] = {4.0, 0.0};
        for (int e = 0; e < 2; ++e) {
            double d[3] = {0, 0, 1}, rgba[4], grgba[4], z;
            insitu__reference_ray(&sc, eyes[e], d, rgba, grgba, &z);
            double a = -expm1(-sigma * Ls[e]);
            CHECK_NEAR(rgba[3], a, 1e-9);
            for (int k = 0; k < 3; ++k) {
                CHECK_NEAR(rgba[k], col[k] * a, 1e-9);
                CHECK_NEAR(grgba[k], rgba[k], 1e-12);
            }
            CHECK_NEAR(grgba[3], rgba[3], 1e-9);
            if (sigma * Ls[e] > log(2.0) * 1.0001)
                CHECK_NEAR(z, s_in[e] + log(2.0) / sigma, 1e-9 * (1 + s_in[e]));
            else
                CHECK(isinf(z));
            if (si == 3)
                printf("constant_cube sigma=%g eye %d: alpha %.15f want %.15f\n", sigma, e,
                       rgba[3], a);
        }

        /* a small perspective view: every ray crosses the front face z = -1 and the back
         * face z = +1, path length 2 / d_z */
        insitu__view v;
        const double eye[3] = {0, 0, -5}, at[3] = {0, 0, 0};
        make_view(&v, eye, at, 15.0, 16, 12);
        float rgba[16 * 12 * 4], grgba[16 * 12 * 4], depth[16 * 12];
        insitu__msg m = {{0}};
        CHECK_EQ_INT(insitu__reference_render(&sc, &v, 2, rgba, grgba, depth, &m), INSITU_OK);
        double worst = 0.0;
        for (int j = 0; j < 12; ++j)
            for (int i = 0; i < 16; ++i) {
                double d[3];
                insitu__view_ray(&v, i + 0.5, j + 0.5, d);
                double L = 2.0 / d[2], a = -expm1(-sigma * L);
                const float *p = rgba + 4 * (j * 16 + i);
                worst = fmax(worst, fabs(p[3] - a));
                for (int k = 0; k < 3; ++k)
                    worst = fmax(worst, fabs(p[k] - col[k] * a));
            }
        CHECK_LE(worst, 1e-6);
        CHECK(all_finite(rgba, sizeof rgba / sizeof rgba[0]));
        CHECK(all_finite(grgba, sizeof grgba / sizeof grgba[0]));

        /* float32 slab with dims 1 along z: box z in [-0.125, 0.125], L = 0.25 */
        insitu__grid_view gs = {{N, N, 1}, {-0.875, -0.875, 0.0}, {0.25, 0.25, 0.25},
                                INSITU_FLOAT32, valsf};
        insitu__ref_scene ss = {&gs, &tf, NULL, 1e-10};
        double d[3] = {0, 0, 1}, o[3] = {0.3, 0.3, -3}, out[4];
        insitu__reference_ray(&ss, o, d, out, NULL, NULL);
        CHECK_NEAR(out[3], -expm1(-sigma * 0.25), 1e-9);
        free_tf(&tf);
    }
}

/* ------------------------------------------------------------------ single particle */

static void check_particle_rays(const insitu__ref_scene *sc, const double c[3], double r,
                                double sigma, double kappa, const double rgb[3], const double u[3],
                                double back, double rel_tol, const char *label)
{
    /* p: unit vector perpendicular to u */
    double p[3] = {u[1], -u[0], 0.0};
    if (fabs(u[2]) > 0.9) { p[0] = 0; p[1] = u[2]; p[2] = -u[1]; }
    normalize(p);
    double worst = 0.0;
    for (int k = 0; k <= 24; ++k) {
        double d = r * (k <= 20 ? k / 20.0 : 1.0 + (k - 20) * 0.25);
        double o[3], rgba[4], grgba[4], z;
        for (int a = 0; a < 3; ++a)
            o[a] = c[a] - back * u[a] + d * p[a];
        insitu__reference_ray(sc, o, u, rgba, grgba, &z);
        double want = -expm1(-tau_closed(sigma, r, kappa, d));
        if (k > 20) {
            CHECK(rgba[3] == 0.0 && rgba[0] == 0.0 && isinf(z));
            continue;
        }
        double rel = want > 0 ? fabs(rgba[3] - want) / want : fabs(rgba[3]);
        worst = fmax(worst, rel);
        CHECK_MSG(rel <= rel_tol, "%s d/r=%g: alpha got %.15g want %.15g rel %.3g", label,
                  d / r, rgba[3], want, rel);
        for (int q = 0; q < 3; ++q) {
            CHECK_NEAR(rgba[q], rgb[q] * rgba[3], 1e-9);
            CHECK(grgba[q] == 0.0);
        }
        CHECK(grgba[3] == 0.0);
    }
    printf("%s: sigma=%g r=%g kappa=%g worst relative alpha error %.3g\n", label, sigma, r,
           kappa, worst);
}

static void single_particle_closed_form(void)
{
    const double kappas[] = {0.5, 2.0, 10.0};
    const double rgb[3] = {0.8, 0.3, 0.1};
    for (int ki = 0; ki < 3; ++ki) {
        double kappa = kappas[ki];
        pbuf b;
        pbuf_init(&b, 1, kappa);
        const double c[3] = {0.3, -0.2, 0.5};
        pbuf_set(&b, 0, c, 0.7, 2.0, rgb);
        insitu__ref_scene sc = {NULL, NULL, &b.ps, 1e-10};
        double u1[3] = {0, 0, 1}, u2[3] = {0.3, -0.5, 0.8};
        normalize(u2);
        check_particle_rays(&sc, c, 0.7, 2.0, kappa, rgb, u1, 5.0, 1e-9, "axis ray");
        check_particle_rays(&sc, c, 0.7, 2.0, kappa, rgb, u2, 3.0, 1e-9, "oblique ray");
        pbuf_free(&b);
    }

    /* far from the origin with a tiny radius: coordinates chosen exactly representable
     * (1e9 is an integer, d a multiple of 2^-14), so the closed form is exact */
    {
        pbuf b;
        pbuf_init(&b, 1, 2.0);
        const double c[3] = {1e9, 1e9, 1e9}, u[3] = {0, 0, 1};
        double r = 1e-3, sigma = 1000.0;
        pbuf_set(&b, 0, c, r, sigma, rgb);
        insitu__ref_scene sc = {NULL, NULL, &b.ps, 1e-10};
        double worst = 0.0;
        for (int j = 0; j <= 16; ++j) {
            double d = j * 0x1p-14, o[3] = {c[0] + d, c[1], c[2] - 1.0}, rgba[4];
            insitu__reference_ray(&sc, o, u, rgba, NULL, NULL);
            double want = -expm1(-tau_closed(sigma, r, 2.0, d));
            worst = fmax(worst, fabs(rgba[3] - want) / want);
        }
        printf("offset 1e9, r 1e-3: worst relative alpha error %.3g\n", worst);
        CHECK_LE(worst, 1e-9);
        pbuf_free(&b);
    }

    /* radii from 1e-7 to 1 and kappa from 0.1 to 1000 */
    {
        const double rs[] = {1e-7, 1e-3, 1.0, 1e-7, 1.0};
        const double ks[] = {1000.0, 0.1, 1000.0, 0.1, 0.1};
        for (int t = 0; t < 5; ++t) {
            pbuf b;
            pbuf_init(&b, 1, ks[t]);
            /* centred at the origin with the eye a few radii away, so that the rays'
             * own rounding (relative to the coordinates) stays far below r */
            const double c[3] = {0.0, 0.0, 0.0};
            double sigma = 1.5 / (rs[t] * sqrt(INSITU__PI / ks[t]));
            pbuf_set(&b, 0, c, rs[t], sigma, rgb);
            insitu__ref_scene sc = {NULL, NULL, &b.ps, 1e-10};
            double u[3] = {0.1, 0.2, 1.0};
            normalize(u);
            char label[64];
            snprintf(label, sizeof label, "r=%g kappa=%g", rs[t], ks[t]);
            check_particle_rays(&sc, c, rs[t], sigma, ks[t], rgb, u, 3.0 * rs[t], 1e-9, label);
            pbuf_free(&b);
        }
    }

    /* opaque: sigma 1e8 gives alpha 1, colour = rgb, no NaN; depth just inside the sphere */
    {
        pbuf b;
        pbuf_init(&b, 1, 2.0);
        const double c[3] = {0, 0, 0}, o[3] = {0.1, 0, -3}, u[3] = {0, 0, 1};
        pbuf_set(&b, 0, c, 0.5, 1e8, rgb);
        insitu__ref_scene sc = {NULL, NULL, &b.ps, 1e-8};
        double rgba[4], z;
        insitu__reference_ray(&sc, o, u, rgba, NULL, &z);
        double s_in = 3.0 - sqrt(0.25 - 0.01);
        CHECK_NEAR(rgba[3], 1.0, 1e-11);
        for (int q = 0; q < 3; ++q)
            CHECK_NEAR(rgba[q], rgb[q], 1e-7);
        CHECK_NEAR(z, s_in, 1e-6);
        CHECK(z >= s_in);
        pbuf_free(&b);
    }

    /* 100,000 coincident particles equal one with their summed sigma; the sweep stays fast */
    {
        enum { M = 100000 };
        pbuf b, one;
        pbuf_init(&b, M, 3.0);
        pbuf_init(&one, 1, 3.0);
        const double c[3] = {0.1, 0.2, 0.3};
        for (size_t i = 0; i < M; ++i)
            pbuf_set(&b, i, c, 0.4, 2.0 / M, rgb);
        pbuf_set(&one, 0, c, 0.4, 2.0, rgb);
        insitu__ref_scene sm = {NULL, NULL, &b.ps, 1e-8}, s1 = {NULL, NULL, &one.ps, 1e-8};
        double o[3] = {0.15, 0.1, -4}, u[3] = {0, 0, 1}, x[4], y[4];
        double t0 = now_ms();
        insitu__reference_ray(&sm, o, u, x, NULL, NULL);
        double t1 = now_ms();
        insitu__reference_ray(&s1, o, u, y, NULL, NULL);
        for (int q = 0; q < 4; ++q)
            CHECK_NEAR(x[q], y[q], 1e-9);
        insitu__view v;
        const double eye[3] = {0, 0, -3};
        make_view(&v, eye, c, 20.0, 32, 32);
        float *ra = malloc(32 * 32 * 4 * sizeof(float)), *rb = malloc(32 * 32 * 4 * sizeof(float));
        insitu__msg m = {{0}};
        double t2 = now_ms();
        CHECK_EQ_INT(insitu__reference_render(&sm, &v, 0, ra, NULL, NULL, &m), INSITU_OK);
        double t3 = now_ms();
        CHECK_EQ_INT(insitu__reference_render(&s1, &v, 0, rb, NULL, NULL, &m), INSITU_OK);
        double worst = 0.0;
        for (int i = 0; i < 32 * 32 * 4; ++i)
            worst = fmax(worst, fabs(ra[i] - rb[i]));
        CHECK_LE(worst, 1e-6);
        printf("100000 coincident particles: one ray %.1f ms, 32x32 view %.1f ms, max diff vs "
               "one particle %.3g\n", t1 - t0, t3 - t2, worst);
        CHECK_LE(t3 - t2, 20000.0);
        free(ra);
        free(rb);
        pbuf_free(&b);
        pbuf_free(&one);
    }
}

/* ------------------------------------------------------------------ partial chord */

static void particle_partial_chord(void)
{
    const double kappas[] = {0.5, 3.0, 12.0};
    const double rgb[3] = {0.2, 0.9, 0.4};
    const double c[3] = {1.0, 2.0, 3.0};
    double r = 0.8, sigma = 1.7;
    for (int ki = 0; ki < 3; ++ki) {
        double kappa = kappas[ki];
        pbuf b;
        pbuf_init(&b, 1, kappa);
        pbuf_set(&b, 0, c, r, sigma, rgb);
        insitu__ref_scene sc = {NULL, NULL, &b.ps, 1e-10};
        double worst = 0.0;
        const double offs[][3] = {{0, 0, 0}, {0.3, 0, 0}, {-0.2, 0.4, 0.1}, {0.5, -0.5, 0.3},
                                  {0.01, 0.02, -0.78}};
        const double dirs[][3] = {{0, 0, 1}, {1, 0, 0}, {-0.3, 0.8, 0.1}, {0.5, 0.5, -0.7}};
        for (size_t e = 0; e < sizeof offs / sizeof offs[0]; ++e)
            for (size_t di = 0; di < sizeof dirs / sizeof dirs[0]; ++di) {
                double o[3], u[3] = {dirs[di][0], dirs[di][1], dirs[di][2]};
                normalize(u);
                for (int a = 0; a < 3; ++a)
                    o[a] = c[a] + offs[e][a];
                /* the test's own geometry: w = c - o = -off */
                double w[3] = {-offs[e][0], -offs[e][1], -offs[e][2]};
                double sc_ = w[0] * u[0] + w[1] * u[1] + w[2] * u[2];
                double d2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2] - sc_ * sc_;
                if (d2 < 0) d2 = 0;
                double h = sqrt(r * r - d2), sk = sqrt(kappa);
                double tau = sigma * exp(-kappa * d2 / (r * r)) * 0.5 * r * sqrt(INSITU__PI / kappa) *
                             (erf(sk * h / r) + erf(sk * sc_ / r));
                double want = -expm1(-tau), rgba[4], z;
                insitu__reference_ray(&sc, o, u, rgba, NULL, &z);
                double rel = fabs(rgba[3] - want) / want;
                worst = fmax(worst, rel);
                CHECK_MSG(rel <= 1e-9, "kappa %g eye %zu dir %zu: got %.15g want %.15g", kappa,
                          e, di, rgba[3], want);
                for (int q = 0; q < 3; ++q)
                    CHECK_NEAR(rgba[q], rgb[q] * rgba[3], 1e-9);
                if (want > 0.5 * 1.000001)
                    CHECK(isfinite(z) && z >= 0.0 && z <= sc_ + h);
                else if (want < 0.5 * 0.999999)
                    CHECK(isinf(z));
            }
        printf("eye inside the particle, kappa=%g: worst relative alpha error %.3g\n", kappa,
               worst);
        pbuf_free(&b);
    }
}

/* ------------------------------------------------------------------ ordering */

static void ordering(void)
{
    /* blue grid slab: x, y in [-1, 1], z in [0, 1] */
    static double vals[4 * 4 * 2];
    for (int i = 0; i < 32; ++i)
        vals[i] = 0.5;
    insitu__grid_view g = {{4, 4, 2}, {-0.75, -0.75, 0.25}, {0.5, 0.5, 0.5}, INSITU_FLOAT64, vals};
    const double blue[3] = {0, 0, 1}, red[3] = {1, 0, 0};
    double sig_g = 1.2, t0 = 0.0;
    insitu__transfer tf;
    make_tf(&tf, blue, blue, 1, &t0, &sig_g);
    double kappa = 2.0, r = 0.5, sig_p = 3.0;
    pbuf b;
    pbuf_init(&b, 1, kappa);
    const double c[3] = {0, 0, -1};
    pbuf_set(&b, 0, c, r, sig_p, red);
    insitu__ref_scene sc = {&g, &tf, &b.ps, 1e-9};

    double ag = -expm1(-sig_g * 1.0);
    double ap = -expm1(-tau_closed(sig_p, r, kappa, 0.0));
    /* particle in front (looking +z from z = -5) */
    double o1[3] = {0, 0, -5}, d1[3] = {0, 0, 1}, front[4], fg[4];
    insitu__reference_ray(&sc, o1, d1, front, fg, NULL);
    double want1[4] = {ap * 1.0, 0.0, (1 - ap) * ag, ap + (1 - ap) * ag};
    for (int q = 0; q < 4; ++q)
        CHECK_NEAR(front[q], want1[q], 1e-6);
    CHECK_NEAR(fg[2], (1 - ap) * ag, 1e-6);
    CHECK_NEAR(fg[3], (1 - ap) * ag, 1e-6);
    CHECK_NEAR(fg[0], 0.0, 1e-12);
    /* grid in front (looking -z from z = +5) */
    double o2[3] = {0, 0, 5}, d2[3] = {0, 0, -1}, back[4], bg[4];
    insitu__reference_ray(&sc, o2, d2, back, bg, NULL);
    double want2[4] = {(1 - ag) * ap, 0.0, ag, ag + (1 - ag) * ap};
    for (int q = 0; q < 4; ++q)
        CHECK_NEAR(back[q], want2[q], 1e-6);
    CHECK_NEAR(bg[2], ag, 1e-6);
    CHECK_NEAR(bg[3], ag, 1e-6);
    printf("particle in front: rgba %.9f %.9f %.9f %.9f\n", front[0], front[1], front[2], front[3]);
    printf("grid in front:     rgba %.9f %.9f %.9f %.9f\n", back[0], back[1], back[2], back[3]);
    /* the two orders differ (same total opacity, different colour) */
    CHECK(fabs(front[0] - back[0]) > 0.1);
    CHECK(fabs(front[2] - back[2]) > 0.1);
    CHECK_NEAR(front[3], back[3], 1e-9);

    /* a particle half inside the slab is integrated in one piece with the grid: compare
     * with the same scene at a much tighter tolerance */
    b.ps.pos[2] = 0.1;
    double x[4], y[4];
    insitu__reference_ray(&sc, o1, d1, x, NULL, NULL);
    insitu__ref_scene tight = sc;
    tight.tolerance = 1e-12;
    insitu__reference_ray(&tight, o1, d1, y, NULL, NULL);
    for (int q = 0; q < 4; ++q)
        CHECK_NEAR(x[q], y[q], 1e-9);
    pbuf_free(&b);
    free_tf(&tf);
}

/* ------------------------------------------------------------------ NaN */

static void nan_transparent(void)
{
    enum { N = 8 };
    static double vals[N * N * N];
    for (int k = 0; k < N; ++k)
        for (int j = 0; j < N; ++j)
            for (int i = 0; i < N; ++i) {
                double v = 0.5 + 0.4 * sin(0.7 * i + 0.3 * j) * cos(0.5 * k);
                if (j <= 3 && k <= 3)
                    v = NAN;
                if (i == 6 && j == 6 && k == 6)
                    v = INFINITY;
                if (i == 1 && j == 6 && k == 2)
                    v = -INFINITY;
                vals[i + N * (j + N * k)] = v;
            }
    insitu__grid_view g = {{N, N, N}, {0, 0, 0}, {1, 1, 1}, INSITU_FLOAT64, vals};
    const double c0[3] = {0.2, 0.3, 0.9}, c1[3] = {1.0, 0.6, 0.1};
    const double ct[2] = {0.0, 1.0}, cx[2] = {0.5, 2.0};
    insitu__transfer tf;
    make_tf(&tf, c0, c1, 2, ct, cx);
    insitu__ref_scene sc = {&g, &tf, NULL, 1e-8};

    /* rays that only see NaN nodes: along x with u_y, u_z < 3, and a slanted one */
    const double eyes[][3] = {{-3, 1.3, 2.1}, {-3, -0.4, 0.0}, {10, 2.9, 2.9}, {-1, 1.5, 0.5}};
    const double dirs[][3] = {{1, 0, 0}, {1, 0, 0}, {-1, 0, 0}, {1, 0, 0.2}};
    for (int e = 0; e < 4; ++e) {
        double u[3] = {dirs[e][0], dirs[e][1], dirs[e][2]}, rgba[4], grgba[4], z;
        normalize(u);
        insitu__reference_ray(&sc, eyes[e], u, rgba, grgba, &z);
        for (int q = 0; q < 4; ++q) {
            CHECK_MSG(rgba[q] == 0.0, "ray %d channel %d: %g", e, q, rgba[q]);
            CHECK(grgba[q] == 0.0);
        }
        CHECK(isinf(z));
    }
    /* partly valid: finite and not transparent */
    double o[3] = {-3, 3.5, 2.0}, u[3] = {1, 0, 0}, rgba[4];
    insitu__reference_ray(&sc, o, u, rgba, NULL, NULL);
    CHECK(rgba[3] > 0.01 && rgba[3] < 1.0);
    for (int q = 0; q < 4; ++q)
        CHECK(isfinite(rgba[q]));

    /* a whole view through the NaN block and the Inf nodes, from outside and inside */
    const double eyes2[2][3] = {{-6, 9, -5}, {3.2, 3.7, 5.1}};
    for (int e = 0; e < 2; ++e) {
        insitu__view v;
        const double at[3] = {3.5, 3.5, 3.5};
        make_view(&v, eyes2[e], at, 60.0, 24, 20);
        float px[24 * 20 * 4], gp[24 * 20 * 4], dp[24 * 20];
        insitu__msg m = {{0}};
        CHECK_EQ_INT(insitu__reference_render(&sc, &v, 2, px, gp, dp, &m), INSITU_OK);
        CHECK(all_finite(px, 24 * 20 * 4));
        CHECK(all_finite(gp, 24 * 20 * 4));
        double amax = 0.0;
        for (int i = 0; i < 24 * 20; ++i) {
            amax = fmax(amax, px[4 * i + 3]);
            CHECK(!isnan(dp[i]));
            CHECK(px[4 * i + 3] >= 0.0f && px[4 * i + 3] <= 1.0f);
        }
        CHECK(amax > 0.1);
    }
    free_tf(&tf);
}

/* ------------------------------------------------------------------ tolerance */

/* An independent integrator for checking: fixed midpoint steps, the medium constant over
 * each step (second order where the integrand is continuous), its own trilinear
 * interpolation and its own 3D particle kernel. */
static void brute_ray(const insitu__grid_view *g, const insitu__transfer *tf,
                      const insitu__particle_set *ps, const double o[3], const double d[3],
                      double s1, long steps, double out[4])
{
    double h = s1 / steps, T = 1.0, C[3] = {0, 0, 0};
    for (long n = 0; n < steps; ++n) {
        double s = (n + 0.5) * h, x[3], xi = 0.0, e[3] = {0, 0, 0};
        for (int a = 0; a < 3; ++a)
            x[a] = o[a] + s * d[a];
        bool inside = true;
        double u[3];
        for (int a = 0; a < 3; ++a) {
            u[a] = (x[a] - g->origin[a]) / g->spacing[a];
            if (u[a] < -0.5 || u[a] > g->dims[a] - 0.5)
                inside = false;
            if (u[a] < 0) u[a] = 0;
            if (u[a] > g->dims[a] - 1) u[a] = (double)(g->dims[a] - 1);
        }
        if (inside) {
            int64_t i0[3];
            double f[3];
            for (int a = 0; a < 3; ++a) {
                i0[a] = (int64_t)floor(u[a]);
                if (i0[a] > g->dims[a] - 2) i0[a] = g->dims[a] - 2;
                if (i0[a] < 0) i0[a] = 0;
                f[a] = u[a] - i0[a];
            }
            double tsum = 0.0;
            for (int c = 0; c < 8; ++c) {
                int64_t ix = i0[0] + (c & 1), iy = i0[1] + ((c >> 1) & 1), iz = i0[2] + ((c >> 2) & 1);
                double w = ((c & 1) ? f[0] : 1 - f[0]) * ((c & 2) ? f[1] : 1 - f[1]) *
                           ((c & 4) ? f[2] : 1 - f[2]);
                double v = ((const float *)g->values)[ix + g->dims[0] * (iy + g->dims[1] * iz)], t;
                insitu__transfer_scale(tf, v, &t);
                tsum += w * t;
            }
            double rgb[3], xg;
            insitu__transfer_eval(tf, tsum, rgb, &xg);
            xi += xg;
            for (int k = 0; k < 3; ++k)
                e[k] += xg * rgb[k];
        }
        for (size_t p = 0; p < ps->count; ++p) {
            double r2 = 0.0, rr = ps->radius[p] * ps->radius[p];
            for (int a = 0; a < 3; ++a)
                r2 += (x[a] - ps->pos[3 * p + a]) * (x[a] - ps->pos[3 * p + a]);
            if (r2 > rr)
                continue;
            double xp = ps->sigma[p] * exp(-ps->kappa * r2 / rr);
            xi += xp;
            for (int k = 0; k < 3; ++k)
                e[k] += xp * ps->rgb[3 * p + k];
        }
        if (xi > 0.0) {
            double a = -expm1(-xi * h);
            for (int k = 0; k < 3; ++k)
                C[k] += T * a * e[k] / xi;
            T *= exp(-xi * h);
        }
    }
    out[0] = C[0]; out[1] = C[1]; out[2] = C[2]; out[3] = 1.0 - T;
}

static void tolerance_converges(void)
{
    /* coarse cells and steep extinction (T falls by orders of magnitude inside one cell and
     * inside one chord), so the adaptive refinement has work to do */
    enum { N = 6 };
    static float vals[N * N * N];
    for (int k = 0; k < N; ++k)
        for (int j = 0; j < N; ++j)
            for (int i = 0; i < N; ++i) {
                double x = (i - 2.3) / 2.0, y = (j - 2.6) / 1.7, z = (k - 2.4) / 2.2;
                vals[i + N * (j + N * k)] = (float)exp(-(x * x + y * y + z * z));
            }
    insitu__grid_view g = {{N, N, N}, {-0.75, -0.75, -0.75}, {0.3, 0.3, 0.3}, INSITU_FLOAT32, vals};
    const double c0[3] = {0.1, 0.2, 0.6}, c1[3] = {0.95, 0.8, 0.3};
    const double ct[3] = {0.0, 0.5, 1.0}, cx[3] = {0.0, 1.0, 12.0};
    insitu__transfer tf;
    make_tf(&tf, c0, c1, 3, ct, cx);
    pbuf b;
    pbuf_init(&b, 40, 1.5);
    uint32_t seed = 12345;
    for (int i = 0; i < 40; ++i) {
        double p[3], col[3];
        for (int a = 0; a < 3; ++a) {
            seed = seed * 1664525u + 1013904223u;
            p[a] = -0.9 + 1.8 * (seed >> 8) / 16777216.0;
            seed = seed * 1664525u + 1013904223u;
            col[a] = (seed >> 8) / 16777216.0;
        }
        seed = seed * 1664525u + 1013904223u;
        double r = 0.1 + 0.4 * (seed >> 8) / 16777216.0;
        pbuf_set(&b, (size_t)i, p, r, 1.0 + 20.0 * (i % 4), col);
    }
    insitu__view v;
    const double eye[3] = {1.5, 1.0, -3.0}, at[3] = {0, 0, 0};
    make_view(&v, eye, at, 40.0, 32, 24);
    const double tols[3] = {1e-4, 1e-6, 1e-8};
    float *img[3], *gimg[3];
    double ms[3];
    for (int t = 0; t < 3; ++t) {
        img[t] = malloc(32 * 24 * 4 * sizeof(float));
        gimg[t] = malloc(32 * 24 * 4 * sizeof(float));
        insitu__ref_scene sc = {&g, &tf, &b.ps, tols[t]};
        insitu__msg m = {{0}};
        double t0 = now_ms();
        CHECK_EQ_INT(insitu__reference_render(&sc, &v, 0, img[t], gimg[t], NULL, &m), INSITU_OK);
        ms[t] = now_ms() - t0;
        CHECK(all_finite(img[t], 32 * 24 * 4));
    }
    double d[2] = {0, 0}, amax = 0.0;
    for (int t = 0; t < 2; ++t)
        for (int i = 0; i < 32 * 24 * 4; ++i) {
            d[t] = fmax(d[t], fabs(img[t][i] - img[2][i]));
            d[t] = fmax(d[t], fabs(gimg[t][i] - gimg[2][i]));
        }
    for (int i = 0; i < 32 * 24; ++i)
        amax = fmax(amax, img[2][4 * i + 3]);
    printf("tolerance 1e-4 vs 1e-8: max diff %.3g (%.0f ms vs %.0f ms)\n", d[0], ms[0], ms[2]);
    printf("tolerance 1e-6 vs 1e-8: max diff %.3g (%.0f ms)\n", d[1], ms[1]);
    CHECK(amax > 0.3);
    CHECK_LE(d[0], 1e-4);
    CHECK_LE(d[1], 1e-6 + 2e-7); /* + float rounding of the stored images */

    /* in double, single rays: 1e-6 and 1e-8 against 1e-11 */
    double worst6 = 0.0, worst8 = 0.0;
    for (int j = 0; j < 24; j += 3)
        for (int i = 0; i < 32; i += 3) {
            double dir[3], x[3][4], gx[3][4];
            insitu__view_ray(&v, i + 0.5, j + 0.5, dir);
            const double tt[3] = {1e-6, 1e-8, 1e-11};
            for (int t = 0; t < 3; ++t) {
                insitu__ref_scene sc = {&g, &tf, &b.ps, tt[t]};
                insitu__reference_ray(&sc, v.eye, dir, x[t], gx[t], NULL);
            }
            for (int q = 0; q < 4; ++q) {
                worst6 = fmax(worst6, fmax(fabs(x[0][q] - x[2][q]), fabs(gx[0][q] - gx[2][q])));
                worst8 = fmax(worst8, fmax(fabs(x[1][q] - x[2][q]), fabs(gx[1][q] - gx[2][q])));
            }
        }
    printf("single rays in double: 1e-6 vs 1e-11 %.3g, 1e-8 vs 1e-11 %.3g\n", worst6, worst8);
    CHECK_LE(worst6, 1e-6);
    CHECK_LE(worst8, 1e-8);

    /* against the independent integrator, with a sharp kernel (kappa 12) so that its jump
     * at r, which the fixed steps resolve only to first order, is negligible */
    b.ps.kappa = 12.0;
    double worstb = 0.0;
    for (int j = 1; j < 24; j += 5)
        for (int i = 1; i < 32; i += 6) {
            double dir[3], x[4], y[4];
            insitu__view_ray(&v, i + 0.5, j + 0.5, dir);
            insitu__ref_scene sc = {&g, &tf, &b.ps, 1e-9};
            insitu__reference_ray(&sc, v.eye, dir, x, NULL, NULL);
            brute_ray(&g, &tf, &b.ps, v.eye, dir, 7.0, 400000, y);
            for (int q = 0; q < 4; ++q)
                worstb = fmax(worstb, fabs(x[q] - y[q]));
        }
    printf("against a fixed-step integration (400000 steps): max diff %.3g\n", worstb);
    CHECK_LE(worstb, 2e-6);
    for (int t = 0; t < 3; ++t) {
        free(img[t]);
        free(gimg[t]);
    }
    pbuf_free(&b);
    free_tf(&tf);
}

CHECK_MAIN({"constant_cube", constant_cube},
           {"single_particle_closed_form", single_particle_closed_form},
           {"particle_partial_chord", particle_partial_chord},
           {"ordering", ordering},
           {"nan_transparent", nan_transparent},
           {"tolerance_converges", tolerance_converges})
