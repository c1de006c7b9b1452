/* test_render.c -- the GPU grid raycast against analytic cases and the reference renderer. */
#include "scene_util.h"
#include "util.h"
#include "colormap.h"
#include "transfer.h"
#include "camera.h"
#include "params.h"
#include "scene.h"
#include "reference.h"
#include "gl/renderer.h"

static const double WHITE[3] = {1, 1, 1};
static const double GRAY[3] = {0.5, 0.5, 0.5};

static double f_const(double x, double y, double z)
{
    (void)x; (void)y; (void)z;
    return 0.5;
}

/* A smooth field with structure: three Gaussians and a gentle gradient. */
static double f_smooth(double x, double y, double z)
{
    double a = exp(-((x - 0.35) * (x - 0.35) + (y - 0.4) * (y - 0.4) + (z - 0.5) * (z - 0.5)) / 0.02);
    double b = 0.7 * exp(-((x - 0.65) * (x - 0.65) + (y - 0.6) * (y - 0.6) + (z - 0.4) * (z - 0.4)) / 0.01);
    double c = 0.5 * exp(-((x - 0.5) * (x - 0.5) + (y - 0.7) * (y - 0.7) + (z - 0.7) * (z - 0.7)) / 0.03);
    return a + b + c + 0.1 * x;
}

/* A cube of constant extinction sigma seen face on: every pixel whose ray crosses the front and
 * back faces has opacity 1 - exp(-sigma L), L its chord, for any step size. */
static void analytic_cube(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__grid_view g;
    double *v = su_grid(&g, 8, 8, 8, f_const);
    insitu__camera cam;
    su_camera(&cam, 0.5, 0.5, 3.0, 0.5, 0.5, 0.5, 12.0, 48, 40);
    insitu__view view;
    insitu__camera_view(&cam, 0, &view);
    const double sigmas[] = {0.1, 1.0, 3.0, 6.0};
    const double steps[] = {0.25, 1.0, 2.0, 3.7};
    float *img = malloc(sizeof(float) * 4 * 48 * 40);
    double worst = 0;
    for (int si = 0; si < 4; ++si) {
        double t0 = 0, xi = sigmas[si];
        insitu__transfer tf;
        su_transfer(&tf, GRAY, GRAY, 0, 1, 1, &t0, &xi);
        insitu__msg m;
        CHECK(insitu__renderer_set_grid(ren, &g, &tf, NULL, &m) == INSITU_OK);
        double c_lin = insitu__srgb_to_linear(0.5);
        for (int st = 0; st < 4; ++st) {
            insitu__render_settings rs;
            su_settings(&rs, INSITU__QUALITY_BALANCED);
            rs.step_voxels = steps[st];
            rs.termination = 1.0;
            insitu__frame fr = {48, 40, img, NULL, NULL, NULL};
            CHECK(insitu__renderer_draw(ren, &view, &rs, 0, &fr, &m) == INSITU_OK);
            int tested = 0;
            for (int y = 0; y < 40; ++y)
                for (int x = 0; x < 48; ++x) {
                    double d[3];
                    insitu__view_ray(&view, x + 0.5, y + 0.5, d);
                    /* front face z = 1, back face z = 0 */
                    double s1 = (1.0 - view.eye[2]) / d[2], s0 = (0.0 - view.eye[2]) / d[2];
                    double fx = view.eye[0] + s1 * d[0], fy = view.eye[1] + s1 * d[1];
                    double bx = view.eye[0] + s0 * d[0], by = view.eye[1] + s0 * d[1];
                    if (fx < 0.01 || fx > 0.99 || fy < 0.01 || fy > 0.99 || bx < 0.01 || bx > 0.99 ||
                        by < 0.01 || by > 0.99)
                        continue;
                    double L = s0 - s1, want = 1.0 - exp(-xi * L);
                    const float *p = img + 4 * (y * 48 + x);
                    double err = fabs(p[3] - want);
                    if (err > worst)
                        worst = err;
                    CHECK_NEAR(p[3], want, 1e-3);
                    CHECK_NEAR(p[0], c_lin * want, 1e-3);
                    tested++;
                }
            CHECK(tested > 200);
        }
        insitu__colormap_free(&tf.cmap);
    }
    printf("analytic cube: max |alpha - (1 - exp(-sigma L))| = %.3g over 4 sigma x 4 steps\n", worst);
    CHECK_FIGURE(worst, 6.1e-7);
    free(img);
    free(v);
    su_done(&ren);
}

static void render_pair(insitu__renderer *ren, const insitu__grid_view *g, const insitu__transfer *tf,
                        const insitu__view *view, const insitu__render_settings *rs, float *gpu, float *ref)
{
    insitu__msg m;
    CHECK(insitu__renderer_set_grid(ren, g, tf, NULL, &m) == INSITU_OK);
    insitu__frame fr = {view->width, view->height, gpu, NULL, NULL, NULL};
    CHECK_MSG(insitu__renderer_draw(ren, view, rs, 0, &fr, &m) == INSITU_OK, "%s", m.text);
    if (ref) {
        insitu__ref_scene sc = {g, tf, NULL, 1e-6};
        CHECK(insitu__reference_render(&sc, view, 0, ref, NULL, NULL, &m) == INSITU_OK);
    }
}

static void smooth_tf(insitu__transfer *tf)
{
    static const double A[3] = {0.1, 0.2, 0.9}, B[3] = {1.0, 0.8, 0.2};
    const double t[3] = {0.0, 0.4, 1.0}, xi[3] = {0.0, 2.0, 12.0};
    su_transfer(tf, A, B, 0.0, 1.2, 3, t, xi);
}

/* GL at quality = high against the double-precision reference on a smooth field. */
static void gl_vs_reference(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__grid_view g;
    double *v = su_grid(&g, 48, 40, 44, f_smooth);
    insitu__transfer tf;
    smooth_tf(&tf);
    insitu__camera cam;
    su_camera(&cam, 2.0, 1.3, 2.4, 0.5, 0.5, 0.5, 30.0, 96, 72);
    insitu__view view;
    insitu__camera_view(&cam, 0, &view);
    size_t n = 4 * 96 * 72;
    float *gpu = malloc(n * sizeof(float)), *ref = malloc(n * sizeof(float));
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_HIGH);
    render_pair(ren, &g, &tf, &view, &rs, gpu, ref);
    su_metrics mt = su_compare(gpu, ref, n);
    double cover = 0;
    for (size_t i = 3; i < n; i += 4)
        cover += ref[i];
    printf("GL (high) vs reference: relative RMSE %.3g (RMSE %.3g, max abs %.3g), mean alpha %.3f\n",
           mt.rel_rmse, mt.rmse, mt.max_abs, cover / (96 * 72));
    CHECK(cover / (96 * 72) > 0.1); /* the scene is not empty */
    CHECK_FIGURE(mt.rel_rmse, 7.0e-5);
    CHECK_FIGURE(mt.max_abs, 3.0e-4);
    CHECK_EQ_INT(mt.nonfinite, 0);
    /* the other presets, each held to its own figure on this scene (README "What the accuracy
     * tests hold"; the paper scene's figures are the speed section's) */
    const double fig_rel[2] = {6.5e-3, 2.0e-3}, fig_max[2] = {2.9e-2, 7.9e-3};
    for (int q = INSITU__QUALITY_DRAFT; q <= INSITU__QUALITY_BALANCED; ++q) {
        su_settings(&rs, (insitu__quality)q);
        render_pair(ren, &g, &tf, &view, &rs, gpu, NULL);
        su_metrics mq = su_compare(gpu, ref, n);
        printf("  preset %s: relative RMSE %.3g, max abs %.3g\n", q == 0 ? "draft" : "balanced",
               mq.rel_rmse, mq.max_abs);
        CHECK_FIGURE(mq.rel_rmse, fig_rel[q]);
        CHECK_FIGURE(mq.max_abs, fig_max[q]);
    }
    insitu__colormap_free(&tf.cmap);
    free(gpu);
    free(ref);
    free(v);
    su_done(&ren);
}

static double blob_at[3];
static double f_blob(double x, double y, double z)
{
    double dx = x - blob_at[0], dy = y - blob_at[1], dz = z - blob_at[2];
    return exp(-(dx * dx + dy * dy + dz * dz) / 0.004);
}

/* Opacity-weighted centroid of an image, in pixels. */
static void centroid(const float *img, int w, int h, double *cx, double *cy)
{
    double s = 0, sx = 0, sy = 0;
    for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) {
            double a = img[4 * (y * w + x) + 3];
            s += a;
            sx += a * (x + 0.5);
            sy += a * (y + 0.5);
        }
    *cx = s > 0 ? sx / s : -1;
    *cy = s > 0 ? sy / s : -1;
}

/* Blobs on +x, +y, +z land where a right-handed world with y up puts them, for two cameras. */
static void orientation(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 80, H = 60;
    float *img = malloc(sizeof(float) * 4 * W * H);
    const double t0[2] = {0, 1}, xi[2] = {0, 40};
    insitu__transfer tf;
    su_transfer(&tf, WHITE, WHITE, 0, 1, 2, t0, xi);
    const double blobs[3][3] = {{0.85, 0.5, 0.5}, {0.5, 0.85, 0.5}, {0.5, 0.5, 0.85}};
    double cx[2][3], cy[2][3];
    for (int c = 0; c < 2; ++c) {
        insitu__camera cam;
        if (c == 0)
            su_camera(&cam, 0.5, 0.5, 3.5, 0.5, 0.5, 0.5, 30, W, H); /* on +z, looking down -z */
        else
            su_camera(&cam, 3.5, 0.5, 0.5, 0.5, 0.5, 0.5, 30, W, H); /* on +x, looking down -x */
        insitu__view view;
        insitu__camera_view(&cam, 0, &view);
        for (int b = 0; b < 3; ++b) {
            memcpy(blob_at, blobs[b], sizeof blob_at);
            insitu__grid_view g;
            double *v = su_grid(&g, 32, 32, 32, f_blob);
            insitu__render_settings rs;
            su_settings(&rs, INSITU__QUALITY_BALANCED);
            render_pair(ren, &g, &tf, &view, &rs, img, NULL);
            centroid(img, W, H, &cx[c][b], &cy[c][b]);
            free(v);
        }
    }
    const double mx = W / 2.0, my = H / 2.0, margin = 6;
    printf("camera on +z: +x blob at (%.1f, %.1f), +y blob at (%.1f, %.1f), +z blob at (%.1f, %.1f)\n",
           cx[0][0], cy[0][0], cx[0][1], cy[0][1], cx[0][2], cy[0][2]);
    printf("camera on +x: +x blob at (%.1f, %.1f), +y blob at (%.1f, %.1f), +z blob at (%.1f, %.1f)\n",
           cx[1][0], cy[1][0], cx[1][1], cy[1][1], cx[1][2], cy[1][2]);
    /* camera on +z, up +y: +x is to the right, +y is up (smaller row), +z in the middle */
    CHECK(cx[0][0] > mx + margin && fabs(cy[0][0] - my) < 2);
    CHECK(cy[0][1] < my - margin && fabs(cx[0][1] - mx) < 2);
    CHECK(fabs(cx[0][2] - mx) < 2 && fabs(cy[0][2] - my) < 2);
    /* camera on +x looking at -x, up +y: +z is to the LEFT (right-handed), +y up */
    CHECK(cx[1][2] < mx - margin && fabs(cy[1][2] - my) < 2);
    CHECK(cy[1][1] < my - margin && fabs(cx[1][1] - mx) < 2);
    CHECK(fabs(cx[1][0] - mx) < 2 && fabs(cy[1][0] - my) < 2);
    insitu__colormap_free(&tf.cmap);
    free(img);
    su_done(&ren);
}

static double f_nan(double x, double y, double z)
{
    if (x < 0.3)
        return NAN;
    if (x > 0.8 && y > 0.8)
        return INFINITY;
    if (x > 0.8 && y < 0.2)
        return -INFINITY;
    return f_smooth(x, y, z);
}

/* NaN and +-Inf values render transparent (and match the reference's handling). */
static void nan_inf_transparent(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__grid_view g;
    double *v = su_grid(&g, 40, 40, 40, f_nan);
    insitu__transfer tf;
    smooth_tf(&tf);
    insitu__camera cam;
    su_camera(&cam, 0.5, 0.5, 3.0, 0.5, 0.5, 0.5, 25, 64, 64);
    insitu__view view;
    insitu__camera_view(&cam, 0, &view);
    size_t n = 4 * 64 * 64;
    float *gpu = malloc(n * sizeof(float)), *ref = malloc(n * sizeof(float));
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_HIGH);
    uint64_t invalid = 0;
    insitu__msg m;
    CHECK(insitu__renderer_set_grid(ren, &g, &tf, &invalid, &m) == INSITU_OK);
    size_t want_invalid = 0;
    for (size_t i = 0; i < 40 * 40 * 40; ++i)
        want_invalid += !isfinite(v[i]);
    CHECK_EQ_INT(invalid, want_invalid);
    render_pair(ren, &g, &tf, &view, &rs, gpu, ref);
    su_metrics mt = su_compare(gpu, ref, n);
    printf("NaN/Inf grid: %llu invalid values, relative RMSE vs reference %.3g, max abs %.3g\n",
           (unsigned long long)invalid, mt.rel_rmse, mt.max_abs);
    CHECK_EQ_INT(mt.nonfinite, 0);
    CHECK_FIGURE(mt.rel_rmse, 2.0e-4);
    CHECK_FIGURE(mt.max_abs, 4.2e-4);
    /* a column of pixels whose rays see only NaN cells (x < 0.3 - one cell) is transparent */
    int checked = 0;
    for (int y = 20; y < 44; ++y)
        for (int x = 0; x < 64; ++x) {
            double d[3];
            insitu__view_ray(&view, x + 0.5, y + 0.5, d);
            double s0 = -view.eye[2] / d[2], s1 = (1 - view.eye[2]) / d[2];
            double x0 = view.eye[0] + s0 * d[0], x1 = view.eye[0] + s1 * d[0];
            if (fmax(x0, x1) < 0.3 - 1.0 / 40 && fmin(x0, x1) > 0.0) {
                CHECK_NEAR(gpu[4 * (y * 64 + x) + 3], 0.0, 1e-7);
                checked++;
            }
        }
    CHECK(checked > 50);
    insitu__colormap_free(&tf.cmap);
    free(gpu);
    free(ref);
    free(v);
    su_done(&ren);
}

/* Halving the step brings the image closer to the reference (midpoint rule, second order:
 * each halving should cut the error about 4x; measured 5.2x, 2.8x, 4.0x, so each must at least
 * halve it), and each step's error is held to its figure. */
static void step_independence(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__grid_view g;
    double *v = su_grid(&g, 32, 32, 32, f_smooth);
    insitu__transfer tf;
    smooth_tf(&tf);
    insitu__camera cam;
    su_camera(&cam, 1.9, 1.5, 2.2, 0.5, 0.5, 0.5, 30.0, 64, 48);
    insitu__view view;
    insitu__camera_view(&cam, 0, &view);
    size_t n = 4 * 64 * 48;
    float *gpu = malloc(n * sizeof(float)), *ref = malloc(n * sizeof(float));
    const double steps[] = {2.0, 1.0, 0.5, 0.25};
    double err[4];
    const double fig[4] = {3.2e-4, 6.1e-5, 2.2e-5, 5.4e-6};
    for (int i = 0; i < 4; ++i) {
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_HIGH);
        rs.step_voxels = steps[i];
        render_pair(ren, &g, &tf, &view, &rs, gpu, i == 0 ? ref : NULL);
        err[i] = su_compare(gpu, ref, n).rmse;
        printf("step %.2f voxels: RMSE vs reference %.3g\n", steps[i], err[i]);
        CHECK_FIGURE(err[i], fig[i]);
    }
    for (int i = 1; i < 4; ++i)
        CHECK_LE(err[i], 0.5 * err[i - 1]);
    insitu__colormap_free(&tf.cmap);
    free(gpu);
    free(ref);
    free(v);
    su_done(&ren);
}

CHECK_MAIN({"analytic_cube", analytic_cube}, {"gl_vs_reference", gl_vs_reference},
           {"orientation", orientation}, {"nan_inf_transparent", nan_inf_transparent},
           {"step_independence", step_independence})
