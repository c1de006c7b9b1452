/* test_attributes.c -- what the params file says about particles, rendered through the public
 * API and measured against the double-precision reference renderer fed by the test itself:
 * color_by, opacity_by, radius_scale, kappa, sigma and color; quality = reference with
 * particles, the grid and points layers and Z; several cameras where one fails; a [grid] field
 * the handed-over grid must match; the far field over several steps with moving particles and
 * an orbiting camera, each frame against a context built afresh and against the reference.
 *
 * The expected images are not the library's own scene resolution: the test computes each
 * particle's radius, extinction and colour from the params by hand (sRGB decoded by its own
 * formula, the grayscale map's ends) and gives them to insitu__reference_render directly, so a
 * knob the library drops or applies wrongly shows in both the GPU frame and the
 * quality = reference frame. */
#define _POSIX_C_SOURCE 200809L
#include "check.h"
#include "util.h"
#include "camera.h"
#include "scene.h"
#include "reference.h"
#include "exr_read.h"

#include <stdint.h>
#include <sys/stat.h>
#include <unistd.h>

static char dir[512];

static void fresh_dir(const char *name)
{
    snprintf(dir, sizeof dir, "%s/attributes_%s_%d", INSITU_TEST_TMP, name, (int)getpid());
    mkdir(INSITU_TEST_TMP, 0777);
    mkdir(dir, 0777);
}

static insitu_context *make(const char *text)
{
    insitu_desc d = {0};
    d.params_text = text;
    d.params_name = "attributes.ini";
    insitu_context *ctx = NULL;
    insitu_result r = insitu_create(&d, &ctx);
    CHECK_REQUIRE(r == INSITU_OK, "insitu_create: %s", insitu_last_error(NULL));
    return ctx;
}

/* sRGB decoding, written out here (not the library's) */
static double srgb_lin(double c)
{
    return c <= 0.04045 ? c / 12.92 : pow((c + 0.055) / 1.055, 2.4);
}

static double clamp01(double t)
{
    return t < 0 ? 0 : t > 1 ? 1 : t;
}

/* ------------------------------------------------------------------ the scene */

enum { NP = 60, G = 20 };
static double px[NP], py[NP], pz[NP], prad[NP], ptemp[NP], pdens[NP];
static float gridv[G * G * G];

static void make_particles(double shift)
{
    uint64_t s = 0x9E3779B97F4A7C15ull;
    for (int i = 0; i < NP; ++i) {
        double u[6];
        for (int k = 0; k < 6; ++k) {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            u[k] = (double)(s >> 11) / 9007199254740992.0;
        }
        px[i] = 0.2 + 0.6 * u[0] + shift;
        py[i] = 0.25 + 0.5 * u[1];
        pz[i] = 0.2 + 0.6 * u[2];
        prad[i] = 0.03 + 0.04 * u[3];
        ptemp[i] = 12.0 * u[4] - 1.0;   /* past both ends of the range 0..10 */
        pdens[i] = 4.5 * u[5];          /* past the top of the range 0..4 */
    }
}

static void make_grid_values(void)
{
    for (int k = 0; k < G; ++k)
        for (int j = 0; j < G; ++j)
            for (int i = 0; i < G; ++i) {
                double x = (i + 0.5) / G, y = (j + 0.5) / G, z = (k + 0.5) / G;
                gridv[i + G * (j + G * k)] =
                    (float)(exp(-((x - 0.5) * (x - 0.5) + (y - 0.5) * (y - 0.5) + (z - 0.5) * (z - 0.5)) / 0.06));
            }
}

static insitu_grid api_grid(const char *name)
{
    insitu_grid g;
    memset(&g, 0, sizeof g);
    g.dims[0] = g.dims[1] = g.dims[2] = G;
    for (int a = 0; a < 3; ++a) {
        g.spacing[a] = 1.0 / G;
        g.origin[a] = 0.5 / G;
    }
    g.dtype = INSITU_FLOAT32;
    g.values = gridv;
    g.name = name;
    return g;
}

static insitu_attribute attrs[2];
static insitu_particles api_particles(bool with_radius)
{
    insitu_particles p;
    memset(&p, 0, sizeof p);
    p.count = NP;
    p.position_dtype = INSITU_FLOAT64;
    p.x = px;
    p.y = py;
    p.z = pz;
    if (with_radius) {
        p.radius_dtype = INSITU_FLOAT64;
        p.radius = prad;
    } else {
        p.constant_radius = 0.08;
    }
    attrs[0].name = "temp";
    attrs[0].dtype = INSITU_FLOAT64;
    attrs[0].values = ptemp;
    attrs[1].name = "dens";
    attrs[1].dtype = INSITU_FLOAT64;
    attrs[1].values = pdens;
    p.attribute_count = 2;
    p.attributes = attrs;
    return p;
}

/* One rendered frame read back: RGBA, and the layers when written. */
typedef struct frame {
    insitu__exr_readback rb;
    int w, h;
    const float *ch[4], *grid[4], *points[4], *z;
} frame;

static void read_frame(const char *name, frame *f)
{
    char path[1024];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    insitu__msg m = {{0}};
    memset(f, 0, sizeof *f);
    CHECK_REQUIRE(insitu__exr_read(path, &f->rb, &m) == INSITU_OK, "%s: %s", path, m.text);
    f->w = f->rb.width;
    f->h = f->rb.height;
    static const char *const c[4] = {"R", "G", "B", "A"};
    static const char *const gc[4] = {"grid.R", "grid.G", "grid.B", "grid.A"};
    static const char *const pc[4] = {"points.R", "points.G", "points.B", "points.A"};
    for (int k = 0; k < 4; ++k) {
        f->ch[k] = insitu__exr_find(&f->rb, c[k]);
        f->grid[k] = insitu__exr_find(&f->rb, gc[k]);
        f->points[k] = insitu__exr_find(&f->rb, pc[k]);
        CHECK_REQUIRE(f->ch[k] != NULL, "%s: no channel %s", path, c[k]);
    }
    f->z = insitu__exr_find(&f->rb, "Z");
}

/* RGBA of a frame, interleaved, for the image metric. */
static float *interleave(const float *const ch[4], int w, int h)
{
    size_t n = (size_t)w * h;
    float *v = malloc(4 * n * sizeof(float));
    for (size_t i = 0; i < n; ++i)
        for (int k = 0; k < 4; ++k)
            v[4 * i + k] = ch[k][i];
    return v;
}

typedef struct metric {
    double rmse, max_abs;
} metric;

/* RMSE and max |a - b| over n floats; a NaN or Inf anywhere fails the test and gives inf. */
static metric diff(const float *a, const float *b, size_t n, const char *what)
{
    double se = 0, mx = 0;
    size_t bad = 0;
    for (size_t i = 0; i < n; ++i) {
        if (!isfinite(a[i]) || !isfinite(b[i])) {
            bad++;
            continue;
        }
        double d = (double)a[i] - b[i];
        se += d * d;
        mx = fmax(mx, fabs(d));
    }
    metric m = {sqrt(se / (double)n), mx};
    if (bad) {
        fprintf(stderr, "%s: %zu components not finite\n", what, bad);
        check_failures++;
        m.rmse = m.max_abs = INFINITY;
    }
    printf("%-52s RMSE %.3g, max |diff| %.3g\n", what, m.rmse, m.max_abs);
    return m;
}

static const char CAMERA[] = "[camera main]\nposition = 1.7, 1.25, 2.2\nlook_at = 0.5, 0.5, 0.5\nfov = 32\n"
                             "width = 64\nheight = 48\n";

static void view_of(insitu__view *v, double ex, double ey, double ez, int w, int h)
{
    insitu__camera cam;
    memset(&cam, 0, sizeof cam);
    strcpy(cam.name, "main");
    cam.position[0] = ex; cam.position[1] = ey; cam.position[2] = ez;
    cam.look_at[0] = cam.look_at[1] = cam.look_at[2] = 0.5;
    cam.up[1] = 1;
    cam.fov_deg = 32;
    cam.width = w;
    cam.height = h;
    insitu__camera_view(&cam, 0, v);
}

/* The expected particles for the attributes case, by hand from its params. */
static void expected_particles(insitu__particle_set *ps, double radius_scale, double kappa, double sigma,
                               bool color_by, const double color_srgb[3], bool opacity_by, bool with_radius)
{
    ps->count = NP;
    ps->pos = malloc(3 * NP * sizeof(double));
    ps->radius = malloc(NP * sizeof(double));
    ps->sigma = malloc(NP * sizeof(double));
    ps->rgb = malloc(3 * NP * sizeof(double));
    ps->ids = NULL;
    ps->kappa = kappa;
    for (int i = 0; i < NP; ++i) {
        ps->pos[3 * i] = px[i];
        ps->pos[3 * i + 1] = py[i];
        ps->pos[3 * i + 2] = pz[i];
        ps->radius[i] = (with_radius ? prad[i] : 0.08) * radius_scale;
        /* color_by temp, grayscale, range 0..10: grey level t in sRGB */
        double t = clamp01(ptemp[i] / 10.0);
        for (int k = 0; k < 3; ++k)
            ps->rgb[3 * i + k] = color_by ? srgb_lin(t) : srgb_lin(color_srgb[k]);
        /* opacity_by dens, range 0..4: sigma times t */
        ps->sigma[i] = sigma * (opacity_by ? clamp01(pdens[i] / 4.0) : 1.0);
    }
}

static void free_particles(insitu__particle_set *ps)
{
    free(ps->pos);
    free(ps->radius);
    free(ps->sigma);
    free(ps->rgb);
}

/* Renders one step of `params` (an [output] section is prepended) through the API. */
static insitu_result api_step(const char *params, bool grid, bool with_radius, int64_t step)
{
    char text[8192];
    snprintf(text, sizeof text, "[output]\ndirectory = %s\npattern = {camera}_{step}.exr\nstep_digits = 2\n"
             "pixel_type = float\n%s", dir, params);
    insitu_context *ctx = make(text);
    if (grid) {
        insitu_grid g = api_grid("density");
        CHECK_REQUIRE(insitu_set_grid(ctx, &g) == INSITU_OK, "%s", insitu_last_error(ctx));
    }
    insitu_particles p = api_particles(with_radius);
    CHECK_REQUIRE(insitu_set_particles(ctx, &p) == INSITU_OK, "%s", insitu_last_error(ctx));
    insitu_result r = insitu_step(ctx, step, (double)step);
    if (r != INSITU_OK)
        fprintf(stderr, "insitu_step: %s\n", insitu_last_error(ctx));
    insitu_destroy(&ctx);
    return r;
}

/* The same params at `quality` (high: the GPU path; reference: the CPU renderer) through the
 * API, against the hand-made expectation. */
static void attributes_case(const char *label, const char *particles_section, double radius_scale, double kappa,
                            double sigma, bool color_by, const double color[3], bool opacity_by, bool with_radius,
                            double gl_rmse_fig, double gl_max_fig)
{
    make_particles(0.0);
    insitu__view v;
    view_of(&v, 1.7, 1.25, 2.2, 64, 48);
    insitu__particle_set ps;
    expected_particles(&ps, radius_scale, kappa, sigma, color_by, color, opacity_by, with_radius);
    size_t n = (size_t)4 * v.width * v.height;
    float *want = malloc(n * sizeof(float));
    insitu__ref_scene sc = {NULL, NULL, &ps, 1e-5};
    insitu__msg m = {{0}};
    CHECK_REQUIRE(insitu__reference_render(&sc, &v, 0, want, NULL, NULL, &m) == INSITU_OK, "%s", m.text);
    double alpha = 0;
    for (size_t i = 3; i < n; i += 4)
        alpha += want[i];
    printf("%s: mean alpha of the expected image %.3f\n", label, alpha / (n / 4));
    CHECK(alpha / (n / 4) > 0.05);   /* the particles are there */
    const char *quality[2] = {"high", "reference"};
    for (int q = 0; q < 2; ++q) {
        char params[4096], name[64];
        snprintf(params, sizeof params, "%s[particles]\n%s[render]\nquality = %s\n", CAMERA, particles_section,
                 quality[q]);
        CHECK_REQUIRE(api_step(params, false, with_radius, q) == INSITU_OK, "step failed");
        snprintf(name, sizeof name, "main_%02d.exr", q);
        frame f;
        read_frame(name, &f);
        float *got = interleave(f.ch, f.w, f.h);
        char what[160];
        snprintf(what, sizeof what, "%s, quality = %s, vs expected:", label, quality[q]);
        metric e = diff(got, want, n, what);
        if (q == 0) {
            CHECK_FIGURE(e.rmse, gl_rmse_fig);
            CHECK_FIGURE(e.max_abs, gl_max_fig);
        } else {
            /* the same renderer at the same tolerance on the same particles: equal to float
             * rounding of the particle set's values (and the frame's float pixels) */
            CHECK_LE(e.max_abs, 2e-5);
        }
        free(got);
        insitu__exr_readback_free(&f.rb);
    }
    free(want);
    free_particles(&ps);
}

/* color_by (grayscale, range 0..10, values beyond both ends), opacity_by (range 0..4),
 * radius_scale 1.5 on per-particle radii, kappa 2.5, sigma 30. Each differs from its default,
 * and each one dropped or misapplied changes the image by far more than the bounds. */
static void particle_attributes(void)
{
    fresh_dir("attributes");
    attributes_case("color_by + opacity_by + radius_scale + kappa + sigma",
                    "radius_scale = 1.5\nkappa = 2.5\nsigma = 30\ncolor_by = temp\ncolormap = grayscale\n"
                    "range = 0, 10\nopacity_by = dens\nopacity_by_range = 0, 4\n",
                    1.5, 2.5, 30.0, true, NULL, true, true, 5.3e-5, 6.8e-4);
}

/* A constant colour (sRGB, decoded to linear), the default kappa (4) and sigma (50), a
 * constant radius scaled by radius_scale. */
static void constant_color(void)
{
    fresh_dir("color");
    const double c[3] = {1.0, 0.5, 0.2};
    attributes_case("color 1, 0.5, 0.2, kappa/sigma defaults", "color = 1, 0.5, 0.2\nradius_scale = 0.8\n", 0.8,
                    4.0, 50.0, false, c, false, false, 1.8e-5, 1.4e-4);
}

/* quality = reference through the API with a grid, particles, the grid and points layers and
 * Z, off axis: every channel against insitu__reference_render of the same scene (Z converted
 * from the reference's distance along the ray to depth along the view axis), and the GPU
 * path's (quality = high) layers and Z against the same. */
static void reference_layers_z(void)
{
    fresh_dir("reflayers");
    make_particles(0.0);
    make_grid_values();
    insitu__view v;
    view_of(&v, 1.7, 1.25, 2.2, 64, 48);
    const int W = v.width, H = v.height;
    size_t px_n = (size_t)W * H, n = 4 * px_n;
    /* the expected: grid [0,1] map grayscale, opacity 0:0, 1:6; particles colour 1, 0.6, 0.2 */
    insitu__particle_set ps;
    const double c[3] = {1.0, 0.6, 0.2};
    expected_particles(&ps, 1.0, 3.0, 40.0, false, c, false, true);
    insitu__grid_view gv;
    memset(&gv, 0, sizeof gv);
    gv.dims[0] = gv.dims[1] = gv.dims[2] = G;
    for (int a = 0; a < 3; ++a) {
        gv.spacing[a] = 1.0 / G;
        gv.origin[a] = 0.5 / G;
    }
    gv.dtype = INSITU_FLOAT32;
    gv.values = gridv;
    insitu__transfer tf;
    memset(&tf, 0, sizeof tf);
    double cx[2] = {0, 1}, crgb[6] = {0, 0, 0, 1, 1, 1};
    tf.cmap.count = 2;
    tf.cmap.x = cx;
    tf.cmap.rgb = crgb;
    tf.range[0] = 0;
    tf.range[1] = 1;
    tf.curve_count = 2;
    tf.curve_t[0] = 0;
    tf.curve_t[1] = 1;
    tf.curve_xi[0] = 0;
    tf.curve_xi[1] = 6;
    tf.opacity_scale = 1;
    float *want = malloc(n * sizeof(float)), *want_grid = malloc(n * sizeof(float)), *want_z = malloc(px_n * sizeof(float));
    insitu__ref_scene sc = {&gv, &tf, &ps, 1e-5};
    insitu__msg m = {{0}};
    CHECK_REQUIRE(insitu__reference_render(&sc, &v, 0, want, want_grid, want_z, &m) == INSITU_OK, "%s", m.text);
    /* Z: the reference gives the distance along the ray; the frame, depth along the view axis */
    int reached = 0;
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
            double d[3];
            insitu__view_ray(&v, x + 0.5, y + 0.5, d);
            double cosf = d[0] * v.forward[0] + d[1] * v.forward[1] + d[2] * v.forward[2];
            float *z = &want_z[(size_t)y * W + x];
            if (isinf(*z)) {
                *z = 3.4e38f;
            } else {
                *z = (float)(*z * cosf);
                reached++;
            }
        }
    printf("Z reached (opacity past 0.5) in %d of %d pixels of the expected image\n", reached, W * H);
    CHECK(reached > W * H / 10 && reached < W * H);
    float *want_points = malloc(n * sizeof(float));
    for (size_t i = 0; i < n; ++i)
        want_points[i] = want[i] - want_grid[i];
    const char *quality[2] = {"reference", "high"};
    for (int q = 0; q < 2; ++q) {
        /* api_step puts this text right after its [output] keys: layers is one of them */
        char text[8192], name[64];
        snprintf(text, sizeof text, "layers = Z, grid, points\n%s[grid]\nfield = density\ncolormap = grayscale\n"
                 "range = 0, 1\nopacity = 0:0, 1:6\n[particles]\nkappa = 3\nsigma = 40\ncolor = 1, 0.6, 0.2\n"
                 "[render]\nquality = %s\n", CAMERA, quality[q]);
        CHECK_REQUIRE(api_step(text, true, true, q) == INSITU_OK, "step failed");
        snprintf(name, sizeof name, "main_%02d.exr", q);
        frame f;
        read_frame(name, &f);
        CHECK_REQUIRE(f.z && f.grid[0] && f.points[0], "%s: the Z, grid and points layers are missing", name);
        float *got = interleave(f.ch, W, H), *got_grid = interleave(f.grid, W, H), *got_points = interleave(f.points, W, H);
        char what[160];
        snprintf(what, sizeof what, "quality = %s: RGBA vs reference", quality[q]);
        metric e = diff(got, want, n, what);
        snprintf(what, sizeof what, "quality = %s: grid layer vs reference's share", quality[q]);
        metric eg = diff(got_grid, want_grid, n, what);
        snprintf(what, sizeof what, "quality = %s: points layer vs reference's share", quality[q]);
        metric ep = diff(got_points, want_points, n, what);
        /* Z: reached in the same pixels (but for pixels whose opacity is within float rounding
         * of 0.5), the depth within a fraction of a grid cell */
        int mismatch = 0, compared = 0;
        double zmax = 0;
        for (size_t i = 0; i < px_n; ++i) {
            bool a = f.z[i] < 1e38f, b = want_z[i] < 1e38f;
            if (a != b) {
                mismatch++;
                continue;
            }
            if (a) {
                zmax = fmax(zmax, fabs((double)f.z[i] - want_z[i]));
                compared++;
            }
        }
        printf("quality = %s: Z reached in other pixels than the reference's: %d; max |Z - reference| %.3g over %d\n",
               quality[q], mismatch, zmax, compared);
        if (q == 0) {
            CHECK_LE(e.max_abs, 2e-5);
            CHECK_LE(eg.max_abs, 2e-5);
            CHECK_LE(ep.max_abs, 2e-5);
            CHECK_EQ_INT(mismatch, 0);
            CHECK_LE(zmax, 1e-4);
        } else {
            CHECK_FIGURE(e.rmse, 3.2e-5);
            CHECK_FIGURE(eg.rmse, 3.4e-5);
            CHECK_FIGURE(ep.rmse, 2.7e-5);
            CHECK_LE(mismatch, 2);   /* 0 measured; a pixel or two at exactly 0.5 may round apart */
            CHECK_FIGURE(zmax, 7.1e-4);
        }
        free(got);
        free(got_grid);
        free(got_points);
        insitu__exr_readback_free(&f.rb);
    }
    free(want);
    free(want_grid);
    free(want_z);
    free(want_points);
    free_particles(&ps);
}

/* [grid] field = density: a grid named otherwise, or with no name, is refused naming both;
 * "density" is taken. */
static void grid_field_mismatch(void)
{
    fresh_dir("field");
    make_grid_values();
    char text[4096];
    snprintf(text, sizeof text, "[output]\ndirectory = %s\n%s[grid]\nfield = density\n", dir, CAMERA);
    insitu_context *ctx = make(text);
    insitu_grid g = api_grid("temperature");
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_MSG(strstr(insitu_last_error(ctx), "temperature") && strstr(insitu_last_error(ctx), "density"), "'%s'",
              insitu_last_error(ctx));
    g = api_grid(NULL);
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_MSG(strstr(insitu_last_error(ctx), "density"), "'%s'", insitu_last_error(ctx));
    /* a refused grid is no grid: the step says so */
    CHECK_EQ_INT(insitu_step(ctx, 0, 0.0), INSITU_ERR_CALL_ORDER);
    g = api_grid("density");
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    CHECK_EQ_INT(insitu_step(ctx, 1, 1.0), INSITU_OK);
    insitu_destroy(&ctx);
}

static bool exists(const char *name)
{
    char path[1024];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

/* Three cameras, the middle one's frame cannot be written (a folder sits at its name): the
 * step returns the error, the other two cameras write theirs, no temporary file is left, and
 * the next step (the folder gone) writes all three. The README's on_error = skip_frame says
 * this. */
static void cameras_one_fails(void)
{
    fresh_dir("cameras");
    make_grid_values();
    char text[4096];
    snprintf(text, sizeof text,
             "[output]\ndirectory = %s\npattern = {camera}_{step}.exr\nstep_digits = 2\n"
             "[camera a]\nposition = 0.5, 0.5, 3\nlook_at = 0.5, 0.5, 0.5\nwidth = 24\nheight = 16\n"
             "[camera b]\nposition = 3, 0.5, 0.5\nlook_at = 0.5, 0.5, 0.5\nwidth = 24\nheight = 16\n"
             "[camera c]\nposition = 0.5, 3, 0.6\nlook_at = 0.5, 0.5, 0.5\nwidth = 24\nheight = 16\n"
             "[grid]\nopacity = 0:0, 1:6\n", dir);
    insitu_context *ctx = make(text);
    char blocker[1024];
    snprintf(blocker, sizeof blocker, "%s/b_01.exr", dir);
    CHECK_REQUIRE(mkdir(blocker, 0777) == 0, "mkdir %s", blocker);
    insitu_grid g = api_grid(NULL);
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    insitu_result r = insitu_step(ctx, 1, 1.0);
    printf("step 1 with camera b's frame blocked: %s (%s)\n", insitu_result_string(r), insitu_last_error(ctx));
    CHECK(r != INSITU_OK);
    CHECK_MSG(strstr(insitu_last_error(ctx), "b_01") != NULL, "'%s'", insitu_last_error(ctx));
    CHECK(exists("a_01.exr"));
    CHECK(exists("c_01.exr"));
    CHECK(!exists("b_01.exr"));
    insitu_step_stats st;
    CHECK_EQ_INT(insitu_get_step_stats(ctx, &st), INSITU_OK);
    CHECK_EQ_INT(st.frames_written, 2);
    /* nothing half-written left behind */
    char cmd[1200];
    snprintf(cmd, sizeof cmd, "ls -a %s | grep -v -e '^\\.' -e '^\\.\\.$' -e '\\.exr$' | grep -q .", dir);
    CHECK_MSG(system(cmd) != 0, "a temporary file is left in %s", dir);
    CHECK(rmdir(blocker) == 0);
    g = api_grid(NULL);
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    CHECK_EQ_INT(insitu_step(ctx, 2, 2.0), INSITU_OK);
    CHECK(exists("a_02.exr") && exists("b_02.exr") && exists("c_02.exr"));
    insitu_destroy(&ctx);
}

/* The far field over several steps: particles drift each step, one camera orbits 15 degrees a
 * step and one stays put (so the particles alone change what is near and far),
 * far_field_distance splits them into splats and raycast ones. Every frame equals the frame of
 * a context built afresh for that step (same params, leaf_threshold pinned), and is within its
 * figure of the reference renderer's image of that step. */
static void farfield_steps(void)
{
    fresh_dir("ffsteps");
    make_grid_values();
#define FF_REST "[grid]\nfield = density\ncolormap = grayscale\nrange = 0, 1\nopacity = 0:0, 1:3\n[particles]\n" \
                "kappa = 3\nsigma = 40\ncolor = 1, 0.6, 0.2\n[render]\nquality = high\nleaf_threshold = 16\n" \
                "far_field_distance = 2.1\n"
    /* one run with the orbiting camera, one with the camera that stays put (a context each: two
     * cameras in one context would change the eye between draws anyway) */
    static const char *const bodies[2] = {
        "[camera main]\nposition = 0.5, 0.6, 2.6\nlook_at = 0.5, 0.5, 0.5\nfov = 34\nwidth = 64\nheight = 48\n"
        "orbit = 15\n" FF_REST,
        "[camera fixed]\nposition = 2.3, 0.9, 1.3\nlook_at = 0.5, 0.5, 0.5\nfov = 34\nwidth = 64\nheight = 48\n" FF_REST};
    for (int bi = 0; bi < 2; ++bi) {
    const char *body = bodies[bi];
    char text[8192];
    snprintf(text, sizeof text, "[output]\ndirectory = %s\npattern = run_{camera}_{step}.exr\nstep_digits = 2\n"
             "pixel_type = float\nlayers = Z\n%s", dir, body);
    insitu_context *run = make(text);
    const int steps = 5;
    for (int s = 0; s < steps; ++s) {
        if (bi == 0) {
            make_particles(0.03 * s);   /* a drift: the boxes and the split move */
        } else {
            /* small moves inside the particles' box: the near octree must still be made anew */
            make_particles(0.0);
            for (int i = 0; i < NP; ++i) {
                px[i] += 0.008 * sin(1.7 * i + s);
                py[i] += 0.008 * cos(2.3 * i + s);
            }
        }
        insitu_grid g = api_grid("density");
        insitu_particles p = api_particles(true);
        CHECK_REQUIRE(insitu_set_grid(run, &g) == INSITU_OK, "%s", insitu_last_error(run));
        CHECK_REQUIRE(insitu_set_particles(run, &p) == INSITU_OK, "%s", insitu_last_error(run));
        CHECK_REQUIRE(insitu_step(run, s, s) == INSITU_OK, "step %d: %s", s, insitu_last_error(run));
        /* the same step, afresh */
        char fresh_text[8192];
        snprintf(fresh_text, sizeof fresh_text, "[output]\ndirectory = %s\npattern = fresh_{camera}_{step}.exr\n"
                 "step_digits = 2\npixel_type = float\n%s", dir, body);
        insitu_context *fresh = make(fresh_text);
        CHECK_REQUIRE(insitu_set_grid(fresh, &g) == INSITU_OK, "%s", insitu_last_error(fresh));
        CHECK_REQUIRE(insitu_set_particles(fresh, &p) == INSITU_OK, "%s", insitu_last_error(fresh));
        CHECK_REQUIRE(insitu_step(fresh, s, s) == INSITU_OK, "fresh step %d: %s", s, insitu_last_error(fresh));
        insitu_destroy(&fresh);
        /* and the reference renderer's image of it (quality = reference, the same params) */
        char ref_text[8192], ref2[8192];
        snprintf(ref_text, sizeof ref_text, "[output]\ndirectory = %s\npattern = ref_{camera}_{step}.exr\n"
                 "step_digits = 2\npixel_type = float\nlayers = Z\n%s", dir, body);
        char *q2 = strstr(ref_text, "quality = high");
        CHECK_REQUIRE(q2 != NULL, "no quality key");
        snprintf(ref2, sizeof ref2, "%.*squality = reference%s", (int)(q2 - ref_text), ref_text,
                 q2 + strlen("quality = high"));
        insitu_context *ref = make(ref2);
        CHECK_REQUIRE(insitu_set_grid(ref, &g) == INSITU_OK, "%s", insitu_last_error(ref));
        CHECK_REQUIRE(insitu_set_particles(ref, &p) == INSITU_OK, "%s", insitu_last_error(ref));
        CHECK_REQUIRE(insitu_step(ref, s, s) == INSITU_OK, "reference step %d: %s", s, insitu_last_error(ref));
        insitu_destroy(&ref);
        {
        int cam = bi;
        const char *cname = cam ? "fixed" : "main";
        char name[64];
        frame a, b, c;
        snprintf(name, sizeof name, "run_%s_%02d.exr", cname, s);
        read_frame(name, &a);
        snprintf(name, sizeof name, "fresh_%s_%02d.exr", cname, s);
        read_frame(name, &b);
        snprintf(name, sizeof name, "ref_%s_%02d.exr", cname, s);
        read_frame(name, &c);
        float *ia = interleave(a.ch, a.w, a.h), *ib = interleave(b.ch, b.w, b.h), *ic = interleave(c.ch, c.w, c.h);
        size_t n = (size_t)4 * a.w * a.h;
        char what[128];
        snprintf(what, sizeof what, "step %d, %s: the run's frame vs a fresh context's", s, cname);
        metric e = diff(ia, ib, n, what);
        CHECK_LE(e.max_abs, 0.0);
        snprintf(what, sizeof what, "step %d, %s: the run's frame vs the reference", s, cname);
        metric er = diff(ia, ic, n, what);
        CHECK_FIGURE(er.rmse, 1.3e-3);
        /* Z, where splats and raycast particles both set it: reached in the same pixels as the
         * reference's (0 measured; a pixel or two at exactly 0.5 may round apart), at about the
         * same depth: the splat layer is added whole where the nearest far particle's
         * centre projects on the ray (shaders/splat_frag.glsl), so its opacity passes 0.5
         * there, not inside the kernels: off by up to 0.17 here (radii 0.03-0.07; the
         * raycast's own Z is within 7e-4, reference_layers_z) */
        CHECK_REQUIRE(a.z && c.z, "no Z layer");
        int zmis = 0, zn = 0;
        double zmax = 0;
        for (size_t i = 0; i < (size_t)a.w * a.h; ++i) {
            bool ra = a.z[i] < 1e38f, rc = c.z[i] < 1e38f;
            if (ra != rc)
                zmis++;
            else if (ra) {
                zmax = fmax(zmax, fabs((double)a.z[i] - c.z[i]));
                zn++;
            }
        }
        printf("step %d, %s: Z reached in %d pixels, in other pixels than the reference's: %d; max |Z - reference| "
               "%.3g\n", s, cname, zn, zmis, zmax);
        CHECK(zn > 100);
        CHECK_LE(zmis, 2);
        CHECK_FIGURE(zmax, 0.18);
        if (s == 0 && cam == 0) {
            /* the far field is in effect: without it the image differs */
            char off_text[8192], off2[8192];
            snprintf(off_text, sizeof off_text, "[output]\ndirectory = %s\npattern = off_{camera}_{step}.exr\n"
                     "step_digits = 2\npixel_type = float\n%s", dir, body);
            char *q3 = strstr(off_text, "far_field_distance = 2.1");
            CHECK_REQUIRE(q3 != NULL, "no far_field_distance key");
            snprintf(off2, sizeof off2, "%.*sfar_field_distance = inf%s", (int)(q3 - off_text), off_text,
                     q3 + strlen("far_field_distance = 2.1"));
            insitu_context *off = make(off2);
            CHECK_REQUIRE(insitu_set_grid(off, &g) == INSITU_OK, "%s", insitu_last_error(off));
            CHECK_REQUIRE(insitu_set_particles(off, &p) == INSITU_OK, "%s", insitu_last_error(off));
            CHECK_REQUIRE(insitu_step(off, s, s) == INSITU_OK, "step %d: %s", s, insitu_last_error(off));
            insitu_destroy(&off);
            frame o;
            read_frame("off_main_00.exr", &o);
            float *io = interleave(o.ch, o.w, o.h);
            metric eo = diff(ia, io, n, "step 0: the run's frame vs far field off");
            CHECK(eo.max_abs > 1e-2);
            free(io);
            insitu__exr_readback_free(&o.rb);
        }
        free(ia);
        free(ib);
        free(ic);
        insitu__exr_readback_free(&a.rb);
        insitu__exr_readback_free(&b.rb);
        insitu__exr_readback_free(&c.rb);
        }
    }
    insitu_destroy(&run);
    }
}

CHECK_MAIN({"particle_attributes", particle_attributes}, {"constant_color", constant_color},
           {"reference_layers_z", reference_layers_z}, {"grid_field_mismatch", grid_field_mismatch},
           {"cameras_one_fails", cameras_one_fails}, {"farfield_steps", farfield_steps})
