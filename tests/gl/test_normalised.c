/* test_normalised.c -- [particles] normalize_by (kernels normalised to the field the simulation
 * means) and the auto exposure ([particles] sigma = auto, [grid] opacity_scale = auto), through
 * the public API on the GL path and the CPU reference renderer (issue 21, items 3 and 4).
 *
 * The lattices: kappa = 9 and r = 3h. Their kernel overlap error, measured by summing the
 * projected kernels of a square lattice at 200 random points (the closed-form chord of
 * DESIGN.md), is a column density within 1.9e-4 (relative) of the uniform one, so a slab of
 * optical depth 1 is within 0.37 * 1.9e-4 = 7e-5 of 1 - exp(-tau) in alpha; at kappa = 4,
 * r = 2h it would be 0.9% (3.3e-3 in alpha), beyond the 1e-3 the slab is held to. */
#define _POSIX_C_SOURCE 200809L
#include "check.h"
#include "util.h"
#include "camera.h"
#include "extinction.h"
#include "params.h"
#include "exr_read.h"
#ifdef INSITU_TEST_HAVE_READERS
#include "readers.h"
#endif

#include <insitu.h>

#include <stdint.h>
#include <sys/stat.h>
#include <unistd.h>

/* ------------------------------------------------------------------ helpers */

typedef struct su_metrics {
    double rmse, max_abs;
    int nonfinite;
} su_metrics;

/* RMSE and largest difference over n values of got against want. */
static su_metrics su_compare(const float *got, const float *want, size_t n)
{
    su_metrics m = {0, 0, 0};
    double se = 0;
    for (size_t i = 0; i < n; ++i) {
        if (!isfinite(got[i]) || !isfinite(want[i])) {
            m.nonfinite++;
            continue;
        }
        double d = (double)got[i] - want[i];
        se += d * d;
        m.max_abs = fmax(m.max_abs, fabs(d));
    }
    m.rmse = sqrt(se / (double)n);
    return m;
}

typedef struct scene {
    size_t n;
    double *pos, *radius, *mass;
} scene;

static void scene_free(scene *s)
{
    free(s->pos);
    free(s->radius);
    free(s->mass);
    memset(s, 0, sizeof *s);
}

static void scene_alloc(scene *s, size_t n)
{
    s->n = n;
    s->pos = calloc(3 * n, sizeof(double));
    s->radius = calloc(n, sizeof(double));
    s->mass = calloc(n, sizeof(double));
    if (!s->pos || !s->radius || !s->mass) {
        fprintf(stderr, "out of memory\n");
        exit(1);
    }
}

/* A cubic lattice nx * nx * nz of spacing h centred on the origin, radius rh * h, mass m. */
static void lattice(scene *s, int nx, int nz, double h, double rh, double m)
{
    scene_alloc(s, (size_t)nx * (size_t)nx * (size_t)nz);
    size_t i = 0;
    for (int k = 0; k < nz; ++k)
        for (int j = 0; j < nx; ++j)
            for (int l = 0; l < nx; ++l, ++i) {
                s->pos[3 * i + 0] = (l - 0.5 * (nx - 1)) * h;
                s->pos[3 * i + 1] = (j - 0.5 * (nx - 1)) * h;
                s->pos[3 * i + 2] = (k - 0.5 * (nz - 1)) * h;
                s->radius[i] = rh * h;
                s->mass[i] = m;
            }
}

typedef struct log_buf {
    char text[32768];
    int picks;       /* "= auto picked" lines */
} log_buf;

static void logger(void *user, insitu_log_level level, const char *msg)
{
    log_buf *b = user;
    (void)level;
    size_t l = strlen(b->text);
    snprintf(b->text + l, sizeof b->text - l, "%s\n", msg);
    if (strstr(msg, "= auto picked"))
        b->picks++;
}

static char dir[512];

static void fresh_dir(const char *name)
{
    mkdir(INSITU_TEST_TMP, 0777);
    snprintf(dir, sizeof dir, "%s/normalised_%s_%d", INSITU_TEST_TMP, name, (int)getpid());
    mkdir(dir, 0777);
}

/* params: [output] into dir, one camera `cam` (text of its keys), then `rest`. */
static insitu_context *make(const char *cam, const char *rest, log_buf *lb)
{
    char text[4096];
    snprintf(text, sizeof text,
             "[output]\ndirectory = %s\npattern = f_{step}.exr\npixel_type = float\nlog_level = info\n"
             "[camera c]\n%s\n%s\n", dir, cam, rest);
    insitu_desc d = {0};
    d.params_text = text;
    d.params_name = "normalised.ini";
    d.log = logger;
    d.log_user = lb;
    insitu_context *ctx = NULL;
    insitu_result r = insitu_create(&d, &ctx);
    CHECK_MSG(r == INSITU_OK, "%s", insitu_last_error(NULL));
    return ctx;
}

/* Hands s over (positions, radii times `scale`, mass times mscale) and renders `step`; the
 * frame's RGBA, interleaved, into *rgba (malloc'd) and its size into *w, *h. */
static insitu_result step_scene(insitu_context *ctx, const scene *s, double scale, double mscale, int64_t step,
                                float **rgba, int *w, int *h)
{
    double *pos = malloc(3 * s->n * sizeof *pos), *rad = malloc(s->n * sizeof *rad),
           *mass = malloc(s->n * sizeof *mass);
    for (size_t i = 0; i < s->n; ++i) {
        for (int k = 0; k < 3; ++k)
            pos[3 * i + k] = s->pos[3 * i + k] * scale;
        rad[i] = s->radius[i] * scale;
        mass[i] = s->mass[i] * mscale;
    }
    insitu_attribute a = {"mass", INSITU_FLOAT64, mass, 0};
    insitu_particles p = {0};
    p.count = s->n;
    p.position_dtype = INSITU_FLOAT64;
    p.xyz = pos;
    p.radius_dtype = INSITU_FLOAT64;
    p.radius = rad;
    p.attribute_count = 1;
    p.attributes = &a;
    insitu_result r = insitu_set_particles(ctx, &p);
    if (r == INSITU_OK)
        r = insitu_step(ctx, step, (double)step);
    free(pos);
    free(rad);
    free(mass);
    if (r != INSITU_OK || !rgba)
        return r;
    char path[700];
    snprintf(path, sizeof path, "%s/f_%06lld.exr", dir, (long long)step);
    insitu__exr_readback rb;
    insitu__msg m = {{0}};
    if (insitu__exr_read(path, &rb, &m) != INSITU_OK) {
        fprintf(stderr, "%s: %s\n", path, m.text);
        return INSITU_ERR_IO;
    }
    *w = rb.width;
    *h = rb.height;
    size_t px = (size_t)rb.width * (size_t)rb.height;
    *rgba = malloc(4 * px * sizeof(float));
    static const char *const ch[4] = {"R", "G", "B", "A"};
    for (int k = 0; k < 4; ++k) {
        const float *c = insitu__exr_find(&rb, ch[k]);
        for (size_t i = 0; i < px; ++i)
            (*rgba)[4 * i + k] = c ? c[i] : NAN;
    }
    insitu__exr_readback_free(&rb);
    return INSITU_OK;
}

/* The value after `key` in the log ("... picked sigma = 0.123 ..."), or NaN. */
static double logged_value(const log_buf *lb, const char *key)
{
    const char *s = strstr(lb->text, key);
    return s ? strtod(s + strlen(key), NULL) : NAN;
}

/* Exposure of a frame: the share of pixels with alpha > 0.01 (covered) and, of those, the
 * share with alpha > 0.98 (saturated), and the alpha 10th to 90th percentile spread. */
typedef struct exposure {
    double covered, saturated, spread;
} exposure;

static int cmp_float(const void *a, const void *b)
{
    float x = *(const float *)a, y = *(const float *)b;
    return (x > y) - (x < y);
}

static exposure expose(const float *rgba, size_t px)
{
    exposure e = {0, 0, 0};
    float *a = malloc(px * sizeof *a);
    size_t n = 0, sat = 0;
    for (size_t i = 0; i < px; ++i)
        if (rgba[4 * i + 3] > 0.01f) {
            a[n++] = rgba[4 * i + 3];
            sat += rgba[4 * i + 3] > 0.98f;
        }
    e.covered = (double)n / (double)px;
    if (n) {
        e.saturated = (double)sat / (double)n;
        qsort(a, n, sizeof *a, cmp_float);
        e.spread = a[(size_t)(0.9 * (double)(n - 1))] - a[(size_t)(0.1 * (double)(n - 1))];
    }
    free(a);
    printf("  exposure: covered %.3f, saturated %.3f of those, alpha p10-p90 spread %.3f\n", e.covered,
           e.saturated, e.spread);
    return e;
}

static void check_exposed(exposure e)
{
    CHECK_MSG(e.covered >= 0.2, "covered %.3f, want >= 0.2 (an empty frame)", e.covered);
    CHECK_MSG(e.saturated <= 0.25, "saturated %.3f of the covered pixels, want <= 0.25", e.saturated);
    CHECK_MSG(e.spread >= 0.2, "alpha p10-p90 spread %.3f, want >= 0.2 (no contrast)", e.spread);
}

/* ------------------------------------------------------------------ kernel integral */

static void kernel_integral(void)
{
    const double kappas[] = {1e-7, 5e-5, 1e-3, 0.5, 4, 9, 60};
    for (size_t k = 0; k < sizeof kappas / sizeof kappas[0]; ++k) {
        double kap = kappas[k], sum = 0;
        int n = 20000; /* Simpson on 4 pi s^2 exp(-kappa s^2), s in [0, 1] */
        for (int i = 0; i <= n; ++i) {
            double s = (double)i / n, f = 4 * INSITU__PI * s * s * exp(-kap * s * s);
            sum += f * (i == 0 || i == n ? 1 : i % 2 ? 4 : 2);
        }
        sum /= 3.0 * n;
        double got = insitu__kernel_integral(kap);
        CHECK_NEAR(got, sum, 1e-10 * sum);
    }
    CHECK_NEAR(insitu__kernel_integral(4.0), 0.664015, 1e-6);
}

/* ------------------------------------------------------------------ params */

static void params_keys(void)
{
    static const char *const head = "[camera c]\nposition = 0, 0, 5\nlook_at = 0, 0, 0\n[grid]\n";
    struct {
        const char *keys;
        insitu_result want;
        const char *message;
    } cases[] = {
        {"opacity_scale = auto\n[particles]\nnormalize_by = mass\nsigma = auto\n", INSITU_OK, NULL},
        {"[particles]\nnormalize_by = number\n", INSITU_OK, NULL},
        {"[particles]\nnormalize_by = none\nsigma = 2e-5\n", INSITU_OK, NULL},
        {"[particles]\nnormalize_by =\n", INSITU_ERR_PARAMS, "[particles] normalize_by: expected none, number"},
        {"[particles]\nsigma = autox\n", INSITU_ERR_PARAMS, "[particles] sigma: expected auto, or"},
        {"opacity_scale = -1\n", INSITU_ERR_PARAMS, "[grid] opacity_scale: expected auto, or a number"},
        {"[particles]\nnormalise_by = mass\n", INSITU_ERR_PARAMS, "normalize_by"},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; ++i) {
        char text[1024];
        snprintf(text, sizeof text, "%s%s", head, cases[i].keys);
        insitu__config cfg;
        insitu__msg m = {{0}};
        insitu_result r = insitu__config_parse(text, "t.ini", "", &cfg, &m);
        CHECK_MSG(r == cases[i].want, "case %zu: got %d (%s), want %d", i, (int)r, m.text, (int)cases[i].want);
        if (cases[i].message)
            CHECK_MSG(strstr(m.text, cases[i].message) != NULL, "case %zu: message '%s' lacks '%s'", i, m.text,
                      cases[i].message);
        if (r == INSITU_OK && i == 0) {
            CHECK(cfg.normalize == INSITU__NORMALIZE_ATTRIBUTE && !strcmp(cfg.normalize_by, "mass"));
            CHECK(cfg.sigma_auto && cfg.grid_opacity_auto);
        }
        if (r == INSITU_OK && i == 1)
            CHECK(cfg.normalize == INSITU__NORMALIZE_NUMBER && !cfg.sigma_auto && !cfg.grid_opacity_auto);
        if (r == INSITU_OK && i == 2)
            CHECK(cfg.normalize == INSITU__NORMALIZE_NONE && cfg.sigma == 2e-5);
        if (r == INSITU_OK)
            insitu__config_free(&cfg);
    }
}

/* ------------------------------------------------------------------ uniform slab */

/* The camera looks down -z at a slab of lattice A (24 x 24 x 6, h = 1, m = 1: density 1,
 * thickness 6) or B (32 x 32 x 8, h = 0.75, m = 0.75^3: the same density and thickness); its
 * rays all cross the slab where the projected lattice is uniform (|x|, |y| < 7.8 against
 * 8.5). sigma = 1/6: an optical depth of 1 along the axis, 1/cos(theta) off it. */
static const char *const slab_camera =
    "position = 0, 0, 60\nlook_at = 0, 0, 0\nfov = 14\nwidth = 40\nheight = 40";

static float *slab_frame(int which, const char *quality, const char *normalize, double sigma)
{
    char rest[512];
    snprintf(rest, sizeof rest, "[particles]\nkappa = 9\nsigma = %.17g\nnormalize_by = %s\ncolor = 1, 1, 1\n"
             "[render]\nquality = %s\n", sigma, normalize, quality);
    log_buf lb = {{0}, 0};
    insitu_context *ctx = make(slab_camera, rest, &lb);
    if (!ctx)
        return NULL;
    scene s;
    if (which == 0)
        lattice(&s, 24, 6, 1.0, 3.0, 1.0);
    else
        lattice(&s, 32, 8, 0.75, 3.0, 0.75 * 0.75 * 0.75);
    float *rgba = NULL;
    int w = 0, h = 0;
    insitu_result r = step_scene(ctx, &s, 1.0, 1.0, 0, &rgba, &w, &h);
    CHECK_MSG(r == INSITU_OK, "%s", insitu_last_error(ctx));
    scene_free(&s);
    insitu_destroy(&ctx);
    return rgba;
}

static void check_slab(const float *rgba, const char *what)
{
    if (!rgba)
        return;
    insitu__camera cam = {"c", {0, 0, 60}, {0, 0, 0}, {0, 1, 0}, 14, 40, 40, 0};
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    double worst = 0, tau0 = 1.0;
    for (int y = 0; y < 40; ++y)
        for (int x = 0; x < 40; ++x) {
            double d[3];
            insitu__view_ray(&v, x + 0.5, y + 0.5, d);
            double want = 1 - exp(-tau0 / fabs(d[2]));
            double got = rgba[4 * ((size_t)y * 40 + (size_t)x) + 3];
            worst = fmax(worst, fabs(got - want));
        }
    printf("  %s: largest |alpha - (1 - exp(-sigma rho L / cos))| %.3g (want <= 1e-3)\n", what, worst);
    CHECK_LE(worst, 1e-3);
}

static void slab_gl(void)
{
    fresh_dir("slab_gl");
    float *a = slab_frame(0, "balanced", "mass", 1.0 / 6.0);
    check_slab(a, "lattice A, balanced (GL)");
    free(a);
    a = slab_frame(1, "high", "mass", 1.0 / 6.0);
    check_slab(a, "lattice B, high (GL)");
    free(a);
}

static void slab_reference(void)
{
    fresh_dir("slab_reference");
    float *a = slab_frame(0, "reference", "mass", 1.0 / 6.0);
    check_slab(a, "lattice A, reference renderer");
    free(a);
    /* number: each kernel carries 1, so sigma is per particle per unit volume (1/h^3 = 1) */
    a = slab_frame(0, "reference", "number", 1.0 / 6.0);
    check_slab(a, "lattice A, normalize_by = number, reference renderer");
    free(a);
}

/* Two lattices of different spacing and radius, the same mass density: the same picture.
 * Each is within 7e-5 of the slab (the overlap error above); the tolerance 3e-4 leaves room
 * for the GL path's float arithmetic over the ~170 kernels a ray crosses. Without the
 * normalisation the second lattice is (0.75^3 * 8/6)... 2.4x more opaque a kernel. */
static void lattices_same_image(void)
{
    fresh_dir("lattices");
    float *a = slab_frame(0, "balanced", "mass", 1.0 / 6.0);
    float *b = slab_frame(1, "balanced", "mass", 1.0 / 6.0);
    if (a && b) {
        su_metrics m = su_compare(b, a, 4 * 40 * 40);
        printf("  lattice B vs A (balanced): max |diff| %.3g, RMSE %.3g (want max <= 3e-4)\n", m.max_abs, m.rmse);
        CHECK_LE(m.max_abs, 3e-4);
        CHECK_EQ_INT(m.nonfinite, 0);
    }
    free(a);
    free(b);
}

static void missing_attribute(void)
{
    fresh_dir("missing");
    log_buf lb = {{0}, 0};
    insitu_context *ctx = make(slab_camera, "[particles]\nnormalize_by = rho\n[render]\nquality = reference\n", &lb);
    scene s;
    lattice(&s, 2, 2, 1.0, 1.0, 1.0);
    insitu_result r = step_scene(ctx, &s, 1.0, 1.0, 0, NULL, NULL, NULL);
    CHECK_EQ_INT(r, INSITU_ERR_INVALID_ARGUMENT);
    CHECK_MSG(strstr(insitu_last_error(ctx), "normalize_by = rho") != NULL, "%s", insitu_last_error(ctx));
    scene_free(&s);
    insitu_destroy(&ctx);
}

/* ------------------------------------------------------------------ sigma = auto */

static uint64_t rng = 0x9E3779B97F4A7C15ull;
static double uniform(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return (double)(rng >> 11) / 9007199254740992.0;
}
static double gauss(void)
{
    double u = uniform() + 1e-300, v = uniform();
    return sqrt(-2 * log(u)) * cos(2 * INSITU__PI * v);
}

/* SPH-like: 3,000 equal-mass particles in three halos of different size and a uniform
 * background in the unit box, radii the distance to the 32nd neighbour (brute force). */
static void sph_like(scene *s)
{
    size_t n = 3000;
    scene_alloc(s, n);
    const double halo[3][4] = {{0.3, 0.35, 0.5, 0.04}, {0.7, 0.6, 0.45, 0.08}, {0.5, 0.5, 0.5, 0.2}};
    for (size_t i = 0; i < n; ++i) {
        int h = (int)(i % 4);
        for (int k = 0; k < 3; ++k)
            s->pos[3 * i + k] = h == 3 ? uniform() : halo[h][k] + halo[h][3] * gauss();
        s->mass[i] = 1.0 / (double)n;
    }
    double *d = malloc(n * sizeof *d);
    for (size_t i = 0; i < n; ++i) {
        for (size_t j = 0; j < n; ++j) {
            double dx = s->pos[3 * i] - s->pos[3 * j], dy = s->pos[3 * i + 1] - s->pos[3 * j + 1],
                   dz = s->pos[3 * i + 2] - s->pos[3 * j + 2];
            d[j] = dx * dx + dy * dy + dz * dz;
        }
        /* the 33rd smallest squared distance (the first is the particle itself) */
        size_t k = 32, lo = 0, hi = n - 1;
        while (lo < hi) {
            double piv = d[(lo + hi) / 2];
            size_t a = lo, b = hi;
            while (a <= b) {
                while (d[a] < piv) a++;
                while (d[b] > piv) b--;
                if (a <= b) {
                    double t = d[a]; d[a] = d[b]; d[b] = t;
                    a++;
                    if (b == 0) break;
                    b--;
                }
            }
            if (k <= b) hi = b;
            else if (k >= a) lo = a;
            else break;
        }
        s->radius[i] = sqrt(d[k]);
    }
    free(d);
}

static const char *const auto_rest =
    "[particles]\nsigma = auto\nnormalize_by = mass\ncolor = 1, 0.8, 0.5\n[render]\nquality = balanced\n";

static void auto_camera(char *buf, size_t n, double scale)
{
    snprintf(buf, n, "position = %.17g, %.17g, %.17g\nlook_at = %.17g, %.17g, %.17g\nfov = 35\nwidth = 64\n"
             "height = 64", 0.5 * scale, 0.6 * scale, 2.4 * scale, 0.5 * scale, 0.5 * scale, 0.5 * scale);
}

/* The auto sigma shows the generated SPH set, and the same picture at coordinates x1 and
 * x1000: with normalize_by = mass the optical depth is sigma times a column density, so the
 * picked sigma scales by 1000^2, and the frames match to float rounding (1e-4). */
static void sigma_auto_units(void)
{
    scene s;
    sph_like(&s);
    float *img[2] = {NULL, NULL};
    double picked[2] = {NAN, NAN};
    const double scales[2] = {1.0, 1000.0};
    for (int k = 0; k < 2; ++k) {
        char name[32], cam[512];
        snprintf(name, sizeof name, "auto_x%g", scales[k]);
        fresh_dir(name);
        auto_camera(cam, sizeof cam, scales[k]);
        log_buf lb = {{0}, 0};
        insitu_context *ctx = make(cam, auto_rest, &lb);
        int w, h;
        insitu_result r = step_scene(ctx, &s, scales[k], 1.0, 0, &img[k], &w, &h);
        CHECK_MSG(r == INSITU_OK, "%s", insitu_last_error(ctx));
        picked[k] = logged_value(&lb, "picked sigma = ");
        printf("  x%g: %s", scales[k], strstr(lb.text, "step 0: [particles]") ? strstr(lb.text, "step 0: [particles]") : "no pick logged\n");
        CHECK_MSG(strstr(lb.text, "step 0: [particles] sigma = auto picked sigma = ") != NULL,
                  "the step's log has no picked sigma:\n%s", lb.text);
        CHECK_EQ_INT(lb.picks, 1);
        if (img[k])
            check_exposed(expose(img[k], 64 * 64));
        insitu_destroy(&ctx);
    }
    CHECK_NEAR(picked[1] / picked[0], 1e6, 1e6 * 1e-5);
    if (img[0] && img[1]) {
        su_metrics m = su_compare(img[1], img[0], 4 * 64 * 64);
        printf("  x1000 vs x1: max |diff| %.3g, RMSE %.3g (want max <= 1e-4)\n", m.max_abs, m.rmse);
        CHECK_LE(m.max_abs, 1e-4);
    }
    free(img[0]);
    free(img[1]);
    scene_free(&s);
}

/* Picked once, kept: the second step (masses doubled) picks nothing new and renders as a
 * context pinned to the logged value (6 digits) does; the doubled masses show (the frames
 * differ by 0.25; picked again, they would not). The pinned frame is held to RMSE 1e-4 and
 * 1.1e-3 at any value: balanced stops a ray once its alpha passes 0.999, so a sigma rounded
 * in its 6th digit may stop a ray one step earlier or later, by at most 1e-3 of alpha. */
static void sigma_auto_fixed(void)
{
    scene s;
    sph_like(&s);
    char cam[512];
    auto_camera(cam, sizeof cam, 1.0);
    fresh_dir("auto_fixed");
    log_buf lb = {{0}, 0};
    insitu_context *ctx = make(cam, auto_rest, &lb);
    float *f0 = NULL, *f1 = NULL, *pinned = NULL;
    int w, h;
    CHECK(step_scene(ctx, &s, 1.0, 1.0, 0, &f0, &w, &h) == INSITU_OK);
    double picked = logged_value(&lb, "picked sigma = ");
    CHECK_MSG(isfinite(picked) && picked > 0, "picked %g:\n%s", picked, lb.text);
    CHECK(step_scene(ctx, &s, 1.0, 2.0, 1, &f1, &w, &h) == INSITU_OK);
    CHECK_EQ_INT(lb.picks, 1);
    insitu_destroy(&ctx);

    char rest[512];
    snprintf(rest, sizeof rest, "[particles]\nsigma = %.6g\nnormalize_by = mass\ncolor = 1, 0.8, 0.5\n"
             "[render]\nquality = balanced\n", picked);
    fresh_dir("auto_pinned");
    log_buf lp = {{0}, 0};
    ctx = make(cam, rest, &lp);
    CHECK(step_scene(ctx, &s, 1.0, 2.0, 1, &pinned, &w, &h) == INSITU_OK);
    CHECK_EQ_INT(lp.picks, 0);
    insitu_destroy(&ctx);
    if (f0 && f1 && pinned) {
        su_metrics same = su_compare(f1, pinned, 4 * 64 * 64), moved = su_compare(f1, f0, 4 * 64 * 64);
        printf("  step 1 vs pinned sigma = %.6g: max |diff| %.3g (want <= 1.1e-3), RMSE %.3g (want <= 1e-4); "
               "vs step 0: %.3g (want >= 0.05)\n", picked, same.max_abs, same.rmse, moved.max_abs);
        CHECK_LE(same.max_abs, 1.1e-3);
        CHECK_LE(same.rmse, 1e-4);
        CHECK_MSG(moved.max_abs >= 0.05, "step 1 equals step 0 (%.3g): sigma was picked again", moved.max_abs);
    }
    free(f0);
    free(f1);
    free(pinned);
    scene_free(&s);
}

/* A first step without particles picks nothing: the pick waits for a step that has some. */
static void sigma_auto_waits(void)
{
    char cam[512];
    auto_camera(cam, sizeof cam, 1.0);
    fresh_dir("auto_waits");
    log_buf lb = {{0}, 0};
    insitu_context *ctx = make(cam, auto_rest, &lb);
    insitu_attribute a = {"mass", INSITU_FLOAT64, NULL, 0};
    insitu_particles none = {0};
    none.attribute_count = 1;
    none.attributes = &a;
    CHECK(insitu_set_particles(ctx, &none) == INSITU_OK);
    CHECK(insitu_step(ctx, 0, 0.0) == INSITU_OK);
    CHECK_EQ_INT(lb.picks, 0);
    scene s;
    sph_like(&s);
    float *f = NULL;
    int w, h;
    CHECK(step_scene(ctx, &s, 1.0, 1.0, 1, &f, &w, &h) == INSITU_OK);
    CHECK_EQ_INT(lb.picks, 1);
    CHECK_MSG(strstr(lb.text, "step 1: [particles] sigma = auto picked sigma = ") != NULL, "%s", lb.text);
    if (f)
        check_exposed(expose(f, 64 * 64));
    free(f);
    scene_free(&s);
    insitu_destroy(&ctx);
}

/* ------------------------------------------------------------------ grid opacity_scale = auto */

static insitu_result grid_step(insitu_context *ctx, double scale, double vscale, int64_t step, float **rgba)
{
    enum { N = 32 };
    static double v[N * N * N];
    for (int k = 0; k < N; ++k)
        for (int j = 0; j < N; ++j)
            for (int i = 0; i < N; ++i) {
                double x = (i - 12.0) / 6.0, y = (j - 18.0) / 8.0, z = (k - 15.5) / 7.0;
                v[i + N * (j + N * k)] = vscale * exp(-(x * x + y * y + z * z));
            }
    insitu_grid g = {{N, N, N}, {0, 0, 0}, {scale, scale, scale}, INSITU_FLOAT64, v, NULL};
    insitu_result r = insitu_set_grid(ctx, &g);
    if (r == INSITU_OK)
        r = insitu_step(ctx, step, 0.0);
    if (r != INSITU_OK)
        return r;
    char path[700];
    snprintf(path, sizeof path, "%s/f_%06lld.exr", dir, (long long)step);
    insitu__exr_readback rb;
    insitu__msg m = {{0}};
    if (insitu__exr_read(path, &rb, &m) != INSITU_OK)
        return INSITU_ERR_IO;
    size_t px = (size_t)rb.width * (size_t)rb.height;
    *rgba = malloc(4 * px * sizeof(float));
    static const char *const ch[4] = {"R", "G", "B", "A"};
    for (int k = 0; k < 4; ++k) {
        const float *c = insitu__exr_find(&rb, ch[k]);
        for (size_t i = 0; i < px; ++i)
            (*rgba)[4 * i + k] = c ? c[i] : NAN;
    }
    insitu__exr_readback_free(&rb);
    return INSITU_OK;
}

static insitu_context *grid_context(double scale, const char *opacity_scale, log_buf *lb)
{
    char cam[512], rest[512];
    snprintf(cam, sizeof cam, "position = %.17g, %.17g, %.17g\nlook_at = %.17g, %.17g, %.17g\nfov = 40\n"
             "width = 48\nheight = 48", 15.5 * scale, 20 * scale, 80 * scale, 15.5 * scale, 15.5 * scale,
             15.5 * scale);
    snprintf(rest, sizeof rest, "[grid]\nrange = 0, 1\nopacity = 0:0, 1:1\nopacity_scale = %s\n", opacity_scale);
    return make(cam, rest, lb);
}

/* The auto opacity scale shows the blob, the same at spacing 1 and 1000 (the picked scale
 * 1000 times smaller), and is kept on the next step (the field halved: as pinned). */
static void grid_opacity_auto(void)
{
    float *img[2] = {NULL, NULL}, *half = NULL, *pinned = NULL;
    double picked[2] = {NAN, NAN};
    const double scales[2] = {1.0, 1000.0};
    for (int k = 0; k < 2; ++k) {
        char name[32];
        snprintf(name, sizeof name, "grid_auto_x%g", scales[k]);
        fresh_dir(name);
        log_buf lb = {{0}, 0};
        insitu_context *ctx = grid_context(scales[k], "auto", &lb);
        CHECK_MSG(grid_step(ctx, scales[k], 1.0, 0, &img[k]) == INSITU_OK, "%s", insitu_last_error(ctx));
        picked[k] = logged_value(&lb, "picked opacity_scale = ");
        CHECK_MSG(strstr(lb.text, "step 0: [grid] opacity_scale = auto picked opacity_scale = ") != NULL,
                  "no picked opacity_scale in the log:\n%s", lb.text);
        if (img[k])
            check_exposed(expose(img[k], 48 * 48));
        if (k == 0) {
            CHECK(grid_step(ctx, scales[k], 0.5, 1, &half) == INSITU_OK);
            CHECK_EQ_INT(lb.picks, 1);
        }
        insitu_destroy(&ctx);
    }
    CHECK_NEAR(picked[1] * 1000.0 / picked[0], 1.0, 1e-9);
    char pin[64];
    snprintf(pin, sizeof pin, "%.6g", picked[0]);
    fresh_dir("grid_pinned");
    log_buf lp = {{0}, 0};
    insitu_context *ctx = grid_context(1.0, pin, &lp);
    CHECK(grid_step(ctx, 1.0, 0.5, 1, &pinned) == INSITU_OK);
    insitu_destroy(&ctx);
    if (img[0] && img[1] && half && pinned) {
        su_metrics units = su_compare(img[1], img[0], 4 * 48 * 48), kept = su_compare(half, pinned, 4 * 48 * 48),
                   moved = su_compare(half, img[0], 4 * 48 * 48);
        printf("  spacing 1000 vs 1: max |diff| %.3g (want <= 1e-4); halved field vs pinned %s: %.3g (want "
               "<= 1e-4), vs step 0: %.3g (want >= 0.05)\n", units.max_abs, pin, kept.max_abs, moved.max_abs);
        CHECK_LE(units.max_abs, 1e-4);
        CHECK_LE(kept.max_abs, 1e-4);
        CHECK_MSG(moved.max_abs >= 0.05, "the halved field renders as step 0 (%.3g)", moved.max_abs);
    }
    free(img[0]);
    free(img[1]);
    free(half);
    free(pinned);
}

/* ------------------------------------------------------------------ the Gadget-4 snapshot */

/* ../shared/data/gadget4_lcdm_gas/snapshot_002.hdf5, its gas with its own smoothing lengths
 * and the header's gas mass: normalize_by = mass and sigma = auto give a frame that is
 * neither empty nor saturated, and the picked sigma is in the step's log. */
static void gadget4_auto(void)
{
#ifdef INSITU_TEST_HAVE_READERS
    char path[1024], err[1024];
    snprintf(path, sizeof path, "%s/gadget4_lcdm_gas/snapshot_002.hdf5", INSITU_DATA_DIR);
    if (!replay_have_hdf5())
        check_skip("insitu_replay's readers were built without HDF5");
    replay_data d;
    if (replay_read_gadget_hdf5(path, &d, err, sizeof err)) {
        CHECK_MSG(0, "%s", err);
        return;
    }
    CHECK(d.radius != NULL);
    const double *mass = NULL;
    for (size_t a = 0; a < d.attr_count; ++a)
        if (!strcmp(d.attr_name[a], "mass"))
            mass = d.attr[a];
    CHECK_MSG(mass != NULL, "the reader gave no gas mass");
    if (!d.radius || !mass) {
        replay_data_free(&d);
        return;
    }
    scene s = {d.count, d.pos, d.radius, (double *)mass};
    fresh_dir("gadget4");
    log_buf lb = {{0}, 0};
    insitu_context *ctx = make("position = 25000, 25000, 140000\nlook_at = 25000, 25000, 25000\nfov = 25\n"
                               "width = 80\nheight = 80", auto_rest, &lb);
    float *img = NULL;
    int w, h;
    insitu_result r = step_scene(ctx, &s, 1.0, 1.0, 0, &img, &w, &h);
    CHECK_MSG(r == INSITU_OK, "%s", insitu_last_error(ctx));
    const char *line = strstr(lb.text, "step 0: [particles] sigma = auto picked sigma = ");
    CHECK_MSG(line != NULL, "no picked sigma in the log:\n%s", lb.text);
    if (line)
        printf("  %.*s\n", (int)strcspn(line, "\n"), line);
    if (img)
        check_exposed(expose(img, (size_t)w * (size_t)h));
    free(img);
    insitu_destroy(&ctx);
    replay_data_free(&d);
#else
    check_skip("built without insitu_replay's readers");
#endif
}

/* insitu_desc.params_dir: relative paths in params_text resolve against it (insitu_replay
 * hands its edited params over this way). */
static void params_dir(void)
{
    fresh_dir("params_dir");
    insitu_desc d = {0};
    d.params_text = "[output]\ndirectory = sub\npattern = f_{step}.exr\n[camera c]\nposition = 0, 0, 5\n"
                    "look_at = 0, 0, 0\nwidth = 8\nheight = 8\n[particles]\nnormalize_by = number\n"
                    "[render]\nquality = reference\n";
    d.params_dir = dir;
    insitu_context *ctx = NULL;
    CHECK_MSG(insitu_create(&d, &ctx) == INSITU_OK, "%s", insitu_last_error(NULL));
    scene s;
    lattice(&s, 2, 2, 1.0, 1.0, 1.0);
    CHECK(step_scene(ctx, &s, 1.0, 1.0, 3, NULL, NULL, NULL) == INSITU_OK);
    char path[700];
    snprintf(path, sizeof path, "%s/sub/f_000003.exr", dir);
    CHECK_MSG(access(path, F_OK) == 0, "%s was not written", path);
    scene_free(&s);
    insitu_destroy(&ctx);
}

CHECK_MAIN({"kernel_integral", kernel_integral}, {"params_dir", params_dir}, {"params_keys", params_keys}, {"slab_gl", slab_gl},
           {"slab_reference", slab_reference}, {"lattices_same_image", lattices_same_image},
           {"missing_attribute", missing_attribute}, {"sigma_auto_units", sigma_auto_units},
           {"sigma_auto_fixed", sigma_auto_fixed},
           {"sigma_auto_waits", sigma_auto_waits}, {"grid_opacity_auto", grid_opacity_auto},
           {"gadget4_auto", gadget4_auto})
