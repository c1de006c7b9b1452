/* test_extremes.c -- the numbers stay sane where real simulations take them: far from the
 * origin, radii over seven decades, piles of coincident particles, sharp and soft kernels,
 * opaque and empty media, NaN/Inf and twenty-decade grids, degenerate grids, cameras inside
 * things, rays along the box's edges, 1x1 and 4096x4096 images.
 *
 * Every case checks that no output channel (RGBA, the grid and points layers, Z) holds a NaN
 * or an Inf, and states its error against the double-precision reference renderer (RMSE and
 * max |diff| over RGBA), bounded by the tolerance the render tests use for that mode unless
 * the case says why it differs. */
#include "scene_util.h"
#include "util.h"
#include "colormap.h"
#include "transfer.h"
#include "camera.h"
#include "params.h"
#include "scene.h"
#include "reference.h"
#include "octree/octree.h"
#include "gl/renderer.h"
#include "testing.h"

#include <stdint.h>
#include <sys/resource.h>

/* ------------------------------------------------------------------ helpers */

static uint64_t rng = 0x2545F4914F6CDD1Dull;
static double urand(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return (double)(rng >> 11) / 9007199254740992.0;
}

static size_t count_nonfinite(const float *v, size_t n)
{
    size_t bad = 0;
    for (size_t i = 0; i < n; ++i)
        if (!isfinite(v[i]))
            bad++;
    return bad;
}

/* Every output of one view: RGBA, both layers, Z. */
typedef struct outputs {
    int w, h;
    float *rgba, *grid, *points, *depth;
} outputs;

static void out_alloc(outputs *o, int w, int h)
{
    size_t px = (size_t)w * (size_t)h;
    o->w = w;
    o->h = h;
    o->rgba = malloc(px * 4 * sizeof(float));
    o->grid = malloc(px * 4 * sizeof(float));
    o->points = malloc(px * 4 * sizeof(float));
    o->depth = malloc(px * sizeof(float));
    CHECK(o->rgba && o->grid && o->points && o->depth);
}

static void out_free(outputs *o)
{
    free(o->rgba);
    free(o->grid);
    free(o->points);
    free(o->depth);
    memset(o, 0, sizeof *o);
}

/* NaN/Inf in any channel: counted and reported; a case fails on any. */
static size_t out_nonfinite(const outputs *o, const char *who, const char *label)
{
    size_t px = (size_t)o->w * (size_t)o->h;
    size_t bad = count_nonfinite(o->rgba, 4 * px) + count_nonfinite(o->grid, 4 * px) +
                 count_nonfinite(o->points, 4 * px) + count_nonfinite(o->depth, px);
    if (bad)
        fprintf(stderr, "%s: %s output holds %zu NaN/Inf values\n", label, who, bad);
    return bad;
}

/* GL render with every layer and Z; the result code is returned (cases that expect an error
 * check it), the outputs are checked for NaN/Inf when it succeeded. */
static insitu_result gl_draw(insitu__renderer *ren, const insitu__view *v, const insitu__render_settings *rs,
                             outputs *o, const char *label, insitu__msg *m)
{
    insitu__frame fr = {v->width, v->height, o->rgba, o->grid, o->points, o->depth};
    insitu_result r = insitu__renderer_draw(ren, v, rs, INSITU__LAYER_GRID | INSITU__LAYER_POINTS | INSITU__LAYER_Z,
                                            &fr, m);
    if (r == INSITU_OK)
        CHECK_EQ_INT(out_nonfinite(o, "GL", label), 0);
    return r;
}

static void gl_draw_ok(insitu__renderer *ren, const insitu__view *v, const insitu__render_settings *rs, outputs *o,
                       const char *label)
{
    insitu__msg m = {{0}};
    insitu_result r = gl_draw(ren, v, rs, o, label, &m);
    CHECK_MSG(r == INSITU_OK, "%s: %s", label, m.text);
}

static void ref_draw(const insitu__grid_view *g, const insitu__transfer *tf, const insitu__particle_set *ps,
                     const insitu__view *v, outputs *o, const char *label)
{
    insitu__msg m = {{0}};
    insitu__ref_scene sc = {g, tf, ps, 1e-5};
    CHECK_MSG(insitu__reference_render(&sc, v, 0, o->rgba, o->grid, o->depth, &m) == INSITU_OK, "%s", m.text);
    size_t px = (size_t)o->w * (size_t)o->h;
    for (size_t i = 0; i < 4 * px; ++i)
        o->points[i] = o->rgba[i] - o->grid[i];
    /* the reference's Z is INFINITY where the opacity never passes 0.5, by contract */
    for (size_t i = 0; i < px; ++i)
        if (isinf(o->depth[i]) && o->depth[i] > 0)
            o->depth[i] = 0.0f;
    CHECK_EQ_INT(out_nonfinite(o, "reference", label), 0);
}

/* States and bounds the error of GL against the reference: RMSE and max |diff| over RGBA, each
 * held to `margin` x its figure (what the case measured on llvmpipe; README "What the accuracy
 * tests hold"). */
static su_metrics compare_m(const outputs *gl, const outputs *ref, const char *label, double rmse_fig,
                            double max_fig, double margin)
{
    su_metrics mt = su_compare(gl->rgba, ref->rgba, (size_t)4 * gl->w * gl->h);
    printf("%-44s RMSE %.3g (bound %.3g), max |diff| %.3g (bound %.3g)\n", label, mt.rmse, margin * rmse_fig,
           mt.max_abs, margin * max_fig);
    CHECK_EQ_INT(mt.nonfinite, 0);
    CHECK_FIGURE_M(mt.rmse, rmse_fig, margin);
    CHECK_FIGURE_M(mt.max_abs, max_fig, margin);
    return mt;
}

static su_metrics compare(const outputs *gl, const outputs *ref, const char *label, double rmse_fig, double max_fig)
{
    return compare_m(gl, ref, label, rmse_fig, max_fig, CHECK_MARGIN);
}

/* Errors of 0.1 and more (project mode losing the order of large overlapping particles, or of
 * one the camera sits in: the paper's approximation) get a margin of 1.25: twice them would
 * be no bound at all on premultiplied pixels in [0, 1]. */
#define ORDER_LOSS_MARGIN 1.25

static double f_smooth(double x, double y, double z)
{
    return exp(-((x - 0.5) * (x - 0.5) + (y - 0.45) * (y - 0.45) + (z - 0.5) * (z - 0.5)) / 0.05) + 0.2 * y;
}

static void smooth_tf(insitu__transfer *tf, double lo, double hi, double xi_max)
{
    static const double A[3] = {0.1, 0.1, 0.4}, B[3] = {0.9, 0.9, 1.0};
    const double t[3] = {0, 0.5, 1}, xi[3] = {0, 0.4 * xi_max, xi_max};
    su_transfer(tf, A, B, lo, hi, 3, t, xi);
}

static const char *const mode_names[3] = {"exact", "project", "sample"};

/* A cluster of n particles of radius r in a cube of side `side` at `c`, and a small grid
 * around it. */
static void cluster(insitu__particle_set *ps, size_t n, const double c[3], double side, double r)
{
    pset_alloc(ps, n, 3.0);
    for (size_t i = 0; i < n; ++i)
        pset_set(ps, i, c[0] + side * (urand() - 0.5), c[1] + side * (urand() - 0.5), c[2] + side * (urand() - 0.5), r,
                 1.5 / r, 0.9 * urand() + 0.1, 0.5, 0.9 * urand() + 0.1);
}

/* ------------------------------------------------------------------ cases */

/* The same scene at the origin and shifted by 1e9: radii 1e-3, a 16^3 grid of spacing 2e-3
 * around the cluster, the camera 0.1 away. Both against the reference, and against each
 * other: the octree's root box is kept in double and the shader works relative to it, so the
 * shift must change nothing but float rounding of the relative coordinates. */
static void far_offset(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 64, H = 64;
    const double offsets[2] = {0.0, 1e9};
    outputs gl[2], ref;
    out_alloc(&ref, W, H);
    insitu__transfer tf;
    smooth_tf(&tf, 0, 1.2, 60.0);
    for (int k = 0; k < 2; ++k) {
        double o = offsets[k], c[3] = {o + 0.01, o + 0.01, o + 0.01};
        rng = 12345;
        insitu__particle_set ps;
        cluster(&ps, 300, c, 0.02, 1e-3);
        insitu__grid_view g;
        double *vals = su_grid(&g, 16, 16, 16, f_smooth);
        for (int a = 0; a < 3; ++a) {
            g.spacing[a] = 0.02 / 16;
            g.origin[a] = o + 0.5 * g.spacing[a];
        }
        insitu__camera cam;
        su_camera(&cam, o + 0.07, o + 0.05, o + 0.09, c[0], c[1], c[2], 20.0, W, H);
        insitu__view v;
        insitu__camera_view(&cam, 0, &v);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_HIGH);
        insitu__msg m = {{0}};
        CHECK_MSG(insitu__renderer_set_grid(ren, &g, &tf, NULL, &m) == INSITU_OK, "%s", m.text);
        CHECK_MSG(insitu__renderer_set_particles(ren, &ps, &rs, &m) == INSITU_OK, "%s", m.text);
        out_alloc(&gl[k], W, H);
        char label[96];
        snprintf(label, sizeof label, "offset %g, radii 1e-3, exact:", o);
        gl_draw_ok(ren, &v, &rs, &gl[k], label);
        ref_draw(&g, &tf, &ps, &v, &ref, label);
        compare(&gl[k], &ref, label, 9.0e-5, 5.7e-4);
        double cover = 0;
        for (int i = 0; i < W * H; ++i)
            cover += ref.rgba[4 * i + 3];
        printf("  mean alpha %.3f\n", cover / (W * H));
        CHECK(cover / (W * H) > 0.05); /* the image is not empty */
        free(vals);
        pset_free(&ps);
    }
    su_metrics d = su_compare(gl[1].rgba, gl[0].rgba, (size_t)4 * W * H);
    printf("GL at 1e9 against GL at the origin: RMSE %.3g, max |diff| %.3g\n", d.rmse, d.max_abs);
    CHECK_FIGURE(d.max_abs, 2.5e-4);
    out_free(&gl[0]);
    out_free(&gl[1]);
    out_free(&ref);
    insitu__colormap_free(&tf.cmap);
    su_done(&ren);
}

/* Radii from 1e-7 to 1 of the box in one scene (three per decade), each with a peak optical
 * depth of about 2.6 (sigma = 3 / r), the small ones placed on pixel-centre rays so that the
 * rays do hit them. The big ones overlap everything, so every leaf holds radii seven decades
 * apart. */
static void radii_range(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 48, H = 48;
    insitu__camera cam;
    su_camera(&cam, 0.5, 0.5, 3.0, 0.5, 0.5, 0.5, 24.0, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    const int n = 22;
    insitu__particle_set ps;
    pset_alloc(&ps, (size_t)n, 2.0);
    int hit_px[22];
    for (int i = 0; i < n; ++i) {
        double r = pow(10.0, -7.0 + 7.0 * i / (n - 1));
        double cr = i % 2 ? 1.0 : 0.2, cb = i % 2 ? 0.2 : 1.0;
        if (r < 0.05) {
            /* on the ray through pixel (px, py), at depth 2.7 .. 3.3 from the eye */
            int px = 4 + (i * 7) % 40, py = 4 + (i * 11) % 40;
            hit_px[i] = py * W + px;
            double d[3], s = 2.7 + 0.6 * urand();
            insitu__view_ray(&v, px + 0.5, py + 0.5, d);
            pset_set(&ps, (size_t)i, v.eye[0] + s * d[0], v.eye[1] + s * d[1], v.eye[2] + s * d[2], r, 3.0 / r, cr, 0.5,
                     cb);
        } else {
            hit_px[i] = -1;
            pset_set(&ps, (size_t)i, 0.3 + 0.4 * urand(), 0.3 + 0.4 * urand(), 0.3 + 0.4 * urand(), r, 3.0 / r, cr, 0.5,
                     cb);
        }
    }
    outputs gl, ref;
    out_alloc(&gl, W, H);
    out_alloc(&ref, W, H);
    ref_draw(NULL, NULL, &ps, &v, &ref, "radii 1e-7..1");
    for (int mode = 0; mode < 3; ++mode) {
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_HIGH);
        rs.point_mode = (insitu__point_mode)mode;
        insitu__msg m = {{0}};
        CHECK_MSG(insitu__renderer_set_particles(ren, &ps, &rs, &m) == INSITU_OK, "%s", m.text);
        if (mode == 0) {
            insitu__octree_stats st;
            insitu__octree_get_stats(insitu__renderer_octree(ren), &st);
            printf("octree: %zu leaves, depth %d, %zu entries for %d particles\n", st.leaves, st.depth,
                   st.point_entries, n);
        }
        char label[96];
        snprintf(label, sizeof label, "radii 1e-7..1, %s:", mode_names[mode]);
        gl_draw_ok(ren, &v, &rs, &gl, label);
        /* The pixels whose ray goes through a small particle: their alpha, GL vs reference. */
        double worst_small = 0;
        int worst_i = -1;
        for (int i = 0; i < n; ++i) {
            if (hit_px[i] < 0)
                continue;
            double e = fabs(gl.rgba[4 * hit_px[i] + 3] - ref.rgba[4 * hit_px[i] + 3]);
            if (e > worst_small) {
                worst_small = e;
                worst_i = i;
            }
        }
        /* Float scene coordinates resolve ~6e-8 of the box: a 1e-7 particle's impact distance
         * is uncertain by a good fraction of its radius, so its pixel may differ by up to ~0.5
         * in alpha (the figure printed); the rest of the image is held to the usual bounds. */
        printf("  worst pixel on a small particle: |alpha GL - ref| = %.3g (radius %.2g)\n", worst_small,
               worst_i >= 0 ? ps.radius[worst_i] : 0.0);
        /* project mode composites each particle whole at its centre's projection: here the big
         * particles (radii 0.1 .. 1, coloured alternately red and blue) overlap each other and
         * each is nearly opaque, so their order is lost; that mode's error is the paper's
         * approximation, stated and bounded at what it is (RMSE 0.16 measured). */
        if (mode == 1)
            compare_m(&gl, &ref, label, 0.16, 0.49, ORDER_LOSS_MARGIN);
        else
            compare(&gl, &ref, label, 4.2e-3, 0.28);
    }
    /* the 1e-5 and larger ones are resolved: their pixels must be right in exact mode */
    {
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_HIGH);
        insitu__msg m = {{0}};
        CHECK(insitu__renderer_set_particles(ren, &ps, &rs, &m) == INSITU_OK);
        gl_draw_ok(ren, &v, &rs, &gl, "radii, exact");
        double worst = 0;
        for (int i = 0; i < n; ++i)
            if (hit_px[i] >= 0 && ps.radius[i] >= 1e-5)
                worst = fmax(worst, fabs(gl.rgba[4 * hit_px[i] + 3] - ref.rgba[4 * hit_px[i] + 3]));
        printf("  exact mode, pixels on particles of radius >= 1e-5: max |alpha GL - ref| = %.3g\n", worst);
        CHECK_FIGURE(worst, 6.5e-5);
    }
    pset_free(&ps);
    out_free(&gl);
    out_free(&ref);
    su_done(&ren);
}

/* 100,000 coincident particles: identical ones (merged into one kernel, exact), and ones
 * sharing a centre in 20 radius classes (merged per class). */
static void coincident(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 48, H = 40;
    insitu__camera cam;
    su_camera(&cam, 1.8, 1.2, 2.5, 0.5, 0.5, 0.5, 30.0, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    insitu__grid_view g;
    double *vals = su_grid(&g, 24, 24, 24, f_smooth);
    insitu__transfer tf;
    smooth_tf(&tf, 0, 1.2, 2.0);
    insitu__msg m = {{0}};
    CHECK(insitu__renderer_set_grid(ren, &g, &tf, NULL, &m) == INSITU_OK);
    outputs gl, ref;
    out_alloc(&gl, W, H);
    out_alloc(&ref, W, H);
    const size_t nc = 100000;
    for (int variant = 0; variant < 2; ++variant) {
        insitu__particle_set ps;
        pset_alloc(&ps, nc, 2.0);
        for (size_t i = 0; i < nc; ++i)
            pset_set(&ps, i, 0.45, 0.5, 0.5, variant == 0 ? 0.05 : 0.02 + 0.004 * (double)(i % 20), 0.02, 1, 0.8, 0.1);
        ref_draw(&g, &tf, &ps, &v, &ref, "coincident");
        for (int mode = 0; mode < 3; ++mode) {
            insitu__render_settings rs;
            su_settings(&rs, INSITU__QUALITY_HIGH);
            rs.point_mode = (insitu__point_mode)mode;
            CHECK_MSG(insitu__renderer_set_particles(ren, &ps, &rs, &m) == INSITU_OK, "%s", m.text);
            char label[96];
            snprintf(label, sizeof label, "100000 coincident (%s), %s:", variant == 0 ? "identical" : "20 radii",
                     mode_names[mode]);
            gl_draw_ok(ren, &v, &rs, &gl, label);
            /* figures by mode, the larger of the two variants */
            static const double fig_rmse[3] = {3.4e-5, 2.8e-3, 3.5e-5}, fig_max[3] = {1.2e-3, 6.3e-2, 1.2e-3};
            compare(&gl, &ref, label, fig_rmse[mode], fig_max[mode]);
        }
        pset_free(&ps);
    }
    out_free(&gl);
    out_free(&ref);
    insitu__colormap_free(&tf.cmap);
    free(vals);
    su_done(&ren);
}

/* Kernel sharpness from 0.1 to 1000: one particle, alpha against the closed form
 * 1 - exp(-tau(d)) (exact and project evaluate it), every mode against the reference. */
static double tau_closed(double sigma, double kappa, double r, double d)
{
    if (d >= r)
        return 0.0;
    return sigma * exp(-kappa * d * d / (r * r)) * r * sqrt(INSITU__PI / kappa) * erf(sqrt(kappa * (1 - d * d / (r * r))));
}

static void kappa_range(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 64, H = 64;
    insitu__camera cam;
    su_camera(&cam, 0.5, 0.5, 40.0, 0.5, 0.5, 0.5, 0.75, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    outputs gl, ref;
    out_alloc(&gl, W, H);
    out_alloc(&ref, W, H);
    const double kappas[5] = {0.1, 1.0, 10.0, 100.0, 1000.0};
    for (int k = 0; k < 5; ++k) {
        insitu__particle_set ps;
        pset_alloc(&ps, 1, kappas[k]);
        /* peak optical depth ~3 whatever the kernel's width */
        double sigma = 3.0 / (0.2 * sqrt(INSITU__PI / kappas[k]));
        pset_set(&ps, 0, 0.5, 0.5, 0.5, 0.2, sigma, 1, 0.6, 0.2);
        char label[96];
        snprintf(label, sizeof label, "kappa %g", kappas[k]);
        ref_draw(NULL, NULL, &ps, &v, &ref, label);
        for (int mode = 0; mode < 3; ++mode) {
            insitu__render_settings rs;
            su_settings(&rs, INSITU__QUALITY_HIGH);
            rs.point_mode = (insitu__point_mode)mode;
            rs.termination = 1.0;
            insitu__msg m = {{0}};
            CHECK(insitu__renderer_set_particles(ren, &ps, &rs, &m) == INSITU_OK);
            snprintf(label, sizeof label, "kappa %g, %s:", kappas[k], mode_names[mode]);
            gl_draw_ok(ren, &v, &rs, &gl, label);
            double worst = 0;
            for (int y = 0; y < H; ++y)
                for (int x = 0; x < W; ++x) {
                    double d[3], oc[3], tc = 0, q = 0;
                    insitu__view_ray(&v, x + 0.5, y + 0.5, d);
                    for (int a = 0; a < 3; ++a) {
                        oc[a] = ps.pos[a] - v.eye[a];
                        tc += oc[a] * d[a];
                    }
                    for (int a = 0; a < 3; ++a)
                        q += (oc[a] - tc * d[a]) * (oc[a] - tc * d[a]);
                    double want = 1 - exp(-tau_closed(sigma, kappas[k], 0.2, sqrt(q)));
                    worst = fmax(worst, fabs(gl.rgba[4 * (y * W + x) + 3] - want));
                }
            printf("  %s: max |alpha - closed form| = %.3g\n", label, worst);
            /* sample mode: before its steps were clipped to the chord and sized from the
             * kernel's width r / sqrt(kappa), its error was 0.04 at kappa 0.1 (the kernel's
             * jump at the sphere) and 0.62 at kappa 1000 (steps of r/8 aliasing) */
            /* figures by mode over the five kappas (README: every mode within 2e-3 of the
             * closed form; sample mode, the coarsest, measures 3.8e-4) */
            static const double fig_closed[3] = {2.2e-6, 1.9e-6, 3.8e-4};
            static const double fig_rmse[3] = {1.1e-4, 1.1e-4, 2.1e-4}, fig_max[3] = {3.7e-4, 3.7e-4, 3.9e-4};
            CHECK_FIGURE(worst, fig_closed[mode]);
            compare(&gl, &ref, label, fig_rmse[mode], fig_max[mode]);
        }
        pset_free(&ps);
    }
    out_free(&gl);
    out_free(&ref);
    su_done(&ren);
}

/* sigma 1e8 (and a grid whose extinction is 1e8 per unit length): opaque, the particle's
 * own colour, no NaN. */
static void sigma_huge(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 48, H = 48;
    insitu__camera cam;
    su_camera(&cam, 0.5, 0.5, 3.0, 0.5, 0.5, 0.5, 22.0, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    insitu__grid_view g;
    double *vals = su_grid(&g, 16, 16, 16, f_smooth);
    outputs gl, ref;
    out_alloc(&gl, W, H);
    out_alloc(&ref, W, H);
    insitu__particle_set ps;
    pset_alloc(&ps, 3, 2.0);
    pset_set(&ps, 0, 0.35, 0.5, 0.8, 0.15, 1e8, 1.0, 0.2, 0.1);
    pset_set(&ps, 1, 0.65, 0.5, 0.6, 0.15, 1e8, 0.1, 1.0, 0.2);
    pset_set(&ps, 2, 0.5, 0.5, 0.2, 0.3, 1e8, 0.1, 0.2, 1.0); /* behind the others */
    insitu__msg m = {{0}};
    for (int with_grid = 0; with_grid < 2; ++with_grid) {
        insitu__transfer tf;
        smooth_tf(&tf, 0, 1.2, with_grid ? 1e8 : 0.0);
        if (with_grid)
            CHECK(insitu__renderer_set_grid(ren, &g, &tf, NULL, &m) == INSITU_OK);
        ref_draw(with_grid ? &g : NULL, with_grid ? &tf : NULL, &ps, &v, &ref, "sigma 1e8");
        for (int mode = 0; mode < 3; ++mode) {
            insitu__render_settings rs;
            su_settings(&rs, INSITU__QUALITY_HIGH);
            rs.point_mode = (insitu__point_mode)mode;
            rs.termination = 1.0;
            CHECK(insitu__renderer_set_particles(ren, &ps, &rs, &m) == INSITU_OK);
            char label[96];
            snprintf(label, sizeof label, "sigma 1e8%s, %s:", with_grid ? " + grid xi 1e8" : "", mode_names[mode]);
            gl_draw_ok(ren, &v, &rs, &gl, label);
            /* the front particle's core: opaque, its own colour */
            double d[3];
            int cx = -1, cy = -1;
            for (int y = 0; y < H && cx < 0; ++y)
                for (int x = 0; x < W; ++x) {
                    insitu__view_ray(&v, x + 0.5, y + 0.5, d);
                    double s = (0.8 - v.eye[2]) / d[2], px = v.eye[0] + s * d[0], py = v.eye[1] + s * d[1];
                    if (fabs(px - 0.35) < 0.03 && fabs(py - 0.5) < 0.03) {
                        cx = x;
                        cy = y;
                        break;
                    }
                }
            CHECK(cx >= 0);
            if (cx >= 0 && !with_grid) { /* (with the grid, the opaque grid is in front) */
                const float *p = &gl.rgba[4 * (cy * W + cx)];
                printf("  front particle's core: RGBA (%.4f %.4f %.4f %.4f)\n", p[0], p[1], p[2], p[3]);
                CHECK_NEAR(p[3], 1.0, 1e-6);
                CHECK_NEAR(p[0], 1.0, 1e-3);
                CHECK_NEAR(p[1], 0.2, 1e-3);
                CHECK_NEAR(p[2], 0.1, 1e-3);
            }
            /* An opaque edge is a step in the image: pixels whose centre is within a pixel of
             * a particle's silhouette can differ entirely (project mode deposits a particle at
             * its projection; the grid's edge moves by a ray step). Only RMSE and max are
             * stated and held to their figures: every mode measures the same here (1.3e-4 and
             * 3.9e-4 without the grid, 8.4e-5 and 2.6e-4 with it). */
            compare(&gl, &ref, label, with_grid ? 8.5e-5 : 1.3e-4, with_grid ? 2.6e-4 : 3.9e-4);
        }
        insitu__colormap_free(&tf.cmap);
    }
    pset_free(&ps);
    free(vals);
    out_free(&gl);
    out_free(&ref);
    su_done(&ren);
}

/* No extinction anywhere (sigma 0 particles, a grid curve of zeros): every channel exactly 0,
 * Z "never reached". */
static void zero_extinction(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 32, H = 32;
    insitu__camera cam;
    su_camera(&cam, 1.8, 1.2, 2.5, 0.5, 0.5, 0.5, 30.0, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    insitu__grid_view g;
    double *vals = su_grid(&g, 16, 16, 16, f_smooth);
    insitu__transfer tf;
    smooth_tf(&tf, 0, 1.2, 0.0);
    insitu__particle_set ps;
    pset_alloc(&ps, 200, 2.0);
    for (size_t i = 0; i < 200; ++i)
        pset_set(&ps, i, urand(), urand(), urand(), 0.05, 0.0, 1, 1, 1);
    insitu__msg m = {{0}};
    CHECK(insitu__renderer_set_grid(ren, &g, &tf, NULL, &m) == INSITU_OK);
    outputs gl, ref;
    out_alloc(&gl, W, H);
    out_alloc(&ref, W, H);
    ref_draw(&g, &tf, &ps, &v, &ref, "zero extinction");
    for (int mode = 0; mode < 3; ++mode) {
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_HIGH);
        rs.point_mode = (insitu__point_mode)mode;
        CHECK(insitu__renderer_set_particles(ren, &ps, &rs, &m) == INSITU_OK);
        char label[96];
        snprintf(label, sizeof label, "zero extinction, %s:", mode_names[mode]);
        gl_draw_ok(ren, &v, &rs, &gl, label);
        double mx = 0;
        int far = 0;
        for (int i = 0; i < 4 * W * H; ++i)
            mx = fmax(mx, fabs(gl.rgba[i]) + fabs(gl.grid[i]) + fabs(gl.points[i]));
        for (int i = 0; i < W * H; ++i)
            far += gl.depth[i] >= 3e38f;
        printf("  max |any channel| = %g, Z never reached in %d of %d pixels\n", mx, far, W * H);
        CHECK_EQ_INT(mx, 0);
        CHECK_EQ_INT(far, W * H);
        compare(&gl, &ref, label, 0.0, 0.0);
    }
    pset_free(&ps);
    insitu__colormap_free(&tf.cmap);
    free(vals);
    out_free(&gl);
    out_free(&ref);
    su_done(&ren);
}

/* NaN, +Inf and -Inf grid values, as float32 and float64: counted, transparent (the
 * trilinear weights renormalise over the valid neighbours; both renderers do the same). */
static void grid_nonfinite(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 48, H = 40, N = 20;
    insitu__camera cam;
    su_camera(&cam, 1.8, 1.2, 2.5, 0.5, 0.5, 0.5, 30.0, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    outputs gl, ref;
    out_alloc(&gl, W, H);
    out_alloc(&ref, W, H);
    for (int dt = 0; dt < 2; ++dt) {
        insitu__grid_view g;
        double *vals = su_grid(&g, N, N, N, f_smooth);
        float *fvals = malloc(sizeof(float) * N * N * N);
        uint64_t planted = 0;
        for (int i = 0; i < N * N * N; ++i) {
            int x = i % N, y = (i / N) % N, z = i / (N * N);
            if (z == 10 && x < 12)
                vals[i] = NAN; /* a slab of NaN */
            else if ((x * 7 + y * 3 + z) % 29 == 0)
                vals[i] = (i % 2) ? INFINITY : -INFINITY;
            else
                continue;
            planted++;
        }
        for (int i = 0; i < N * N * N; ++i)
            fvals[i] = (float)vals[i];
        if (dt == 0) {
            g.dtype = INSITU_FLOAT32;
            g.values = fvals;
        }
        insitu__transfer tf;
        smooth_tf(&tf, 0, 1.2, 3.0);
        uint64_t counted = 0, counted2 = 0;
        double range[2];
        insitu__msg m = {{0}};
        CHECK(insitu__renderer_set_grid(ren, &g, &tf, &counted, &m) == INSITU_OK);
        CHECK(insitu__data_range(g.dtype, g.values, (size_t)N * N * N, 0, false, range, &counted2));
        printf("%s grid: %llu NaN/Inf planted, %llu counted by the upload, %llu by the range scan, finite range "
               "[%.3g, %.3g]\n",
               dt == 0 ? "float32" : "float64", (unsigned long long)planted, (unsigned long long)counted,
               (unsigned long long)counted2, range[0], range[1]);
        CHECK_EQ_INT(counted, planted);
        CHECK_EQ_INT(counted2, planted);
        CHECK(isfinite(range[0]) && isfinite(range[1]));
        CHECK(insitu__renderer_set_particles(ren, NULL, NULL, &m) == INSITU_OK);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_HIGH);
        char label[96];
        snprintf(label, sizeof label, "grid with NaN/+-Inf (%s):", dt == 0 ? "float32" : "float64");
        gl_draw_ok(ren, &v, &rs, &gl, label);
        ref_draw(&g, &tf, NULL, &v, &ref, label);
        compare(&gl, &ref, label, 1.9e-4, 3.0e-3);
        insitu__colormap_free(&tf.cmap);
        free(vals);
        free(fvals);
    }
    out_free(&gl);
    out_free(&ref);
    su_done(&ren);
}

/* Log scaling over 60 decades (float32 1e-30..1e30) and 600 (float64 1e-300..1e300): the
 * range from the data, t = log-scaled value, GL against the reference. */
static double g_lo_exp, g_hi_exp;
static double f_decades(double x, double y, double z)
{
    double f = f_smooth(x, y, z) / 1.2; /* in [0, 1) */
    return pow(10.0, g_lo_exp + (g_hi_exp - g_lo_exp) * f);
}

static void log_extreme_range(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 48, H = 40, N = 24;
    insitu__camera cam;
    su_camera(&cam, 1.8, 1.2, 2.5, 0.5, 0.5, 0.5, 30.0, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    outputs gl, ref;
    out_alloc(&gl, W, H);
    out_alloc(&ref, W, H);
    for (int dt = 0; dt < 2; ++dt) {
        g_lo_exp = dt == 0 ? -30 : -300;
        g_hi_exp = dt == 0 ? 30 : 300;
        insitu__grid_view g;
        double *vals = su_grid(&g, N, N, N, f_decades);
        float *fvals = malloc(sizeof(float) * N * N * N);
        for (int i = 0; i < N * N * N; ++i)
            fvals[i] = (float)vals[i];
        if (dt == 0) {
            g.dtype = INSITU_FLOAT32;
            g.values = fvals;
        }
        insitu__transfer tf;
        smooth_tf(&tf, 1, 10, 3.0);
        tf.log_scale = true;
        uint64_t bad = 0;
        CHECK(insitu__data_range(g.dtype, g.values, (size_t)N * N * N, 0, true, tf.range, &bad));
        CHECK_EQ_INT(bad, 0);
        printf("%s: data range [%.3g, %.3g], log scaling\n", dt == 0 ? "float32" : "float64", tf.range[0], tf.range[1]);
        double decades = log10(tf.range[1]) - log10(tf.range[0]);
        CHECK(decades > 0.8 * (g_hi_exp - g_lo_exp)); /* the data do span the decades */
        insitu__msg m = {{0}};
        CHECK(insitu__renderer_set_grid(ren, &g, &tf, NULL, &m) == INSITU_OK);
        CHECK(insitu__renderer_set_particles(ren, NULL, NULL, &m) == INSITU_OK);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_HIGH);
        char label[96];
        snprintf(label, sizeof label, "log scale 1e%+.0f..1e%+.0f (%s):", g_lo_exp, g_hi_exp,
                 dt == 0 ? "float32" : "float64");
        gl_draw_ok(ren, &v, &rs, &gl, label);
        ref_draw(&g, &tf, NULL, &v, &ref, label);
        su_metrics mt = compare(&gl, &ref, label, 1.2e-5, 2.4e-4);
        (void)mt;
        double a = 0;
        for (int i = 0; i < W * H; ++i)
            a += ref.rgba[4 * i + 3];
        CHECK(a / (W * H) > 0.1); /* something is drawn */
        insitu__colormap_free(&tf.cmap);
        free(vals);
        free(fvals);
    }
    out_free(&gl);
    out_free(&ref);
    su_done(&ren);
}

/* Zeros and negatives under log scaling: they have no logarithm; both renderers map them to
 * t = 0, the range's lower end (as values below the range are), so they take the colour and
 * extinction of the curve's first point, and the automatic range comes from the positive
 * values alone. Checked: the image equals that of the same grid with every value <= 0
 * replaced by the range's lower end, on GL and on the reference. */
static double f_signed(double x, double y, double z)
{
    double f = f_smooth(x, y, z);
    if (x < 0.35)
        return 0.0;
    if (y < 0.3)
        return -f;
    return pow(10.0, -3 + 6 * f / 1.2);
}

static void log_nonpositive(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 48, H = 40, N = 24;
    insitu__camera cam;
    su_camera(&cam, 1.8, 1.2, 2.5, 0.5, 0.5, 0.5, 30.0, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    insitu__grid_view g, g2;
    double *vals = su_grid(&g, N, N, N, f_signed);
    double *vals2 = su_grid(&g2, N, N, N, f_signed);
    insitu__transfer tf;
    static const double A[3] = {0.8, 0.2, 0.1}, B[3] = {0.1, 0.3, 1.0};
    const double t[3] = {0, 0.5, 1}, xi[3] = {1.0, 0.5, 3.0}; /* t = 0 is not transparent */
    su_transfer(&tf, A, B, 1, 10, 3, t, xi);
    tf.log_scale = true;
    CHECK(insitu__data_range(INSITU_FLOAT64, vals, (size_t)N * N * N, 0, true, tf.range, NULL));
    int nonpos = 0;
    for (int i = 0; i < N * N * N; ++i)
        if (vals2[i] <= 0) {
            vals2[i] = tf.range[0];
            nonpos++;
        }
    printf("%d of %d values <= 0; range from the positive ones [%.3g, %.3g]\n", nonpos, N * N * N, tf.range[0],
           tf.range[1]);
    CHECK(nonpos > N * N * N / 4);
    CHECK(tf.range[0] > 0);
    outputs gl, gl2, ref, ref2;
    out_alloc(&gl, W, H);
    out_alloc(&gl2, W, H);
    out_alloc(&ref, W, H);
    out_alloc(&ref2, W, H);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_HIGH);
    insitu__msg m = {{0}};
    CHECK(insitu__renderer_set_grid(ren, &g, &tf, NULL, &m) == INSITU_OK);
    gl_draw_ok(ren, &v, &rs, &gl, "log, zeros and negatives");
    CHECK(insitu__renderer_set_grid(ren, &g2, &tf, NULL, &m) == INSITU_OK);
    gl_draw_ok(ren, &v, &rs, &gl2, "log, zeros replaced");
    ref_draw(&g, &tf, NULL, &v, &ref, "log, zeros and negatives");
    ref_draw(&g2, &tf, NULL, &v, &ref2, "log, zeros replaced");
    compare(&gl, &ref, "log scale, zeros and negatives:", 3.1e-5, 5.6e-4);
    su_metrics a = su_compare(gl.rgba, gl2.rgba, (size_t)4 * W * H), b = su_compare(ref.rgba, ref2.rgba, (size_t)4 * W * H);
    printf("same as values <= 0 replaced by the range's low end: GL max |diff| %.3g, reference %.3g (bound 1e-5)\n",
           a.max_abs, b.max_abs);
    CHECK_LE(a.max_abs, 1e-5);
    CHECK_LE(b.max_abs, 1e-5);
    insitu__colormap_free(&tf.cmap);
    free(vals);
    free(vals2);
    out_free(&gl);
    out_free(&gl2);
    out_free(&ref);
    out_free(&ref2);
    su_done(&ren);
}

/* Degenerate grids: 1xNxN (one node thick: constant along x, a slab one spacing thick),
 * and 2x2x2, seen obliquely and face-on, with particles in them. */
static void thin_grids(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 48, H = 40;
    const double cams[3][3] = {{1.8, 1.2, 2.5}, {3.0, 0.5, 0.5}, {0.5, 0.5, 3.0}};
    const int shapes[2][3] = {{1, 16, 16}, {2, 2, 2}};
    outputs gl, ref;
    out_alloc(&gl, W, H);
    out_alloc(&ref, W, H);
    insitu__particle_set ps;
    pset_alloc(&ps, 20, 2.0);
    for (size_t i = 0; i < 20; ++i)
        pset_set(&ps, i, 0.2 + 0.6 * urand(), 0.2 + 0.6 * urand(), 0.2 + 0.6 * urand(), 0.05, 40, 1, 0.4, 0.1);
    for (int s = 0; s < 2; ++s) {
        insitu__grid_view g;
        double *vals = su_grid(&g, shapes[s][0], shapes[s][1], shapes[s][2], f_smooth);
        insitu__transfer tf;
        smooth_tf(&tf, 0, 1.2, s == 0 ? 30.0 : 3.0); /* the slab is thin: more extinction */
        insitu__msg m = {{0}};
        CHECK(insitu__renderer_set_grid(ren, &g, &tf, NULL, &m) == INSITU_OK);
        for (int with_p = 0; with_p < 2; ++with_p) {
            insitu__render_settings rs;
            su_settings(&rs, INSITU__QUALITY_HIGH);
            CHECK(insitu__renderer_set_particles(ren, with_p ? &ps : NULL, &rs, &m) == INSITU_OK);
            for (int c = 0; c < 3; ++c) {
                insitu__camera cam;
                su_camera(&cam, cams[c][0], cams[c][1], cams[c][2], 0.5, 0.5, 0.5, 30.0, W, H);
                insitu__view v;
                insitu__camera_view(&cam, 0, &v);
                char label[96];
                snprintf(label, sizeof label, "grid %dx%dx%d%s, view %d:", shapes[s][0], shapes[s][1], shapes[s][2],
                         with_p ? " + particles" : "", c);
                gl_draw_ok(ren, &v, &rs, &gl, label);
                ref_draw(&g, &tf, with_p ? &ps : NULL, &v, &ref, label);
                compare(&gl, &ref, label, 4.0e-4, 5.2e-3); /* the worst view, 1x16x16 face on */
            }
        }
        insitu__colormap_free(&tf.cmap);
        free(vals);
    }
    pset_free(&ps);
    out_free(&gl);
    out_free(&ref);
    su_done(&ren);
}

/* The camera inside the grid's volume, and inside a particle (at its centre and off it),
 * looking several ways; every mode. */
static void camera_inside(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 40, H = 40;
    insitu__grid_view g;
    double *vals = su_grid(&g, 24, 24, 24, f_smooth);
    insitu__transfer tf;
    smooth_tf(&tf, 0, 1.2, 2.0);
    insitu__particle_set ps;
    pset_alloc(&ps, 41, 2.0);
    pset_set(&ps, 0, 0.5, 0.5, 0.5, 0.2, 8.0, 1.0, 0.3, 0.1); /* the one the camera sits in */
    for (size_t i = 1; i < 41; ++i)
        pset_set(&ps, i, 0.1 + 0.8 * urand(), 0.1 + 0.8 * urand(), 0.1 + 0.8 * urand(), 0.04, 60, 0.2, 0.9, 0.3);
    insitu__msg m = {{0}};
    CHECK(insitu__renderer_set_grid(ren, &g, &tf, NULL, &m) == INSITU_OK);
    const double eyes[3][3] = {{0.3, 0.7, 0.75}, {0.5, 0.5, 0.5}, {0.55, 0.45, 0.6}};
    const double ats[2][3] = {{0.9, 0.1, 0.2}, {0.1, 0.6, 0.9}};
    const char *where[3] = {"in the grid", "at a particle's centre", "inside a particle, off centre"};
    outputs gl, ref;
    out_alloc(&gl, W, H);
    out_alloc(&ref, W, H);
    for (int e = 0; e < 3; ++e)
        for (int a = 0; a < 2; ++a) {
            insitu__camera cam;
            su_camera(&cam, eyes[e][0], eyes[e][1], eyes[e][2], ats[a][0], ats[a][1], ats[a][2], 60.0, W, H);
            insitu__view v;
            insitu__camera_view(&cam, 0, &v);
            ref_draw(&g, &tf, &ps, &v, &ref, "camera inside");
            for (int mode = 0; mode < 3; ++mode) {
                insitu__render_settings rs;
                su_settings(&rs, INSITU__QUALITY_HIGH);
                rs.point_mode = (insitu__point_mode)mode;
                CHECK(insitu__renderer_set_particles(ren, &ps, &rs, &m) == INSITU_OK);
                char label[96];
                snprintf(label, sizeof label, "camera %s, dir %d, %s:", where[e], a, mode_names[mode]);
                gl_draw_ok(ren, &v, &rs, &gl, label);
                /* project mode deposits a particle's whole chord at its centre's projection: for
                 * a camera inside a particle that is behind the eye for half the directions, so
                 * its error here is the particle's own share (stated, bounded loosely). */
                bool in_particle = e > 0;
                if (mode == 1 && in_particle)
                    compare_m(&gl, &ref, label, 0.143, 0.31, ORDER_LOSS_MARGIN);
                else if (mode == 1)
                    compare(&gl, &ref, label, 6.2e-3, 3.2e-2);
                else
                    compare(&gl, &ref, label, mode == 0 ? 1.1e-4 : 1.8e-4, mode == 0 ? 3.1e-4 : 4.8e-4);
            }
        }
    pset_free(&ps);
    insitu__colormap_free(&tf.cmap);
    free(vals);
    out_free(&gl);
    out_free(&ref);
    su_done(&ren);
}

/* Rays exactly along the box's faces, edges and through its corners: odd image sizes put a
 * pixel centre on the camera axis, and the axis is aimed along an edge, through a corner, and
 * within a face. The grid box is exactly [0,1]^3 (cell-centred, spacing 1/16); particles sit
 * tangent to the faces. */
static void grazing(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 33, H = 33;
    insitu__grid_view g;
    double *vals = su_grid(&g, 16, 16, 16, f_smooth);
    insitu__transfer tf;
    smooth_tf(&tf, 0, 1.2, 3.0);
    insitu__particle_set ps;
    pset_alloc(&ps, 4, 2.0);
    pset_set(&ps, 0, 0.1, 0.5, 0.5, 0.1, 30, 1, 0.2, 0.1);   /* tangent to x = 0 */
    pset_set(&ps, 1, 0.5, 0.9, 0.5, 0.1, 30, 0.2, 1, 0.1);   /* tangent to y = 1 */
    pset_set(&ps, 2, 0.9, 0.1, 0.9, 0.1, 30, 0.1, 0.2, 1);   /* in a corner */
    pset_set(&ps, 3, 0.0, 0.0, 0.5, 0.1, 30, 1, 1, 0.2);     /* centred on an edge */
    insitu__msg m = {{0}};
    CHECK(insitu__renderer_set_grid(ren, &g, &tf, NULL, &m) == INSITU_OK);
    struct { double eye[3], at[3]; const char *what; } views[4] = {
        {{0.0, 0.0, 3.0}, {0.0, 0.0, 0.0}, "axis along the edge x = y = 0"},
        {{2.0, 2.0, 2.0}, {1.0, 1.0, 1.0}, "axis through the corner (1,1,1)"},
        {{0.0, 0.5, 3.0}, {0.0, 0.5, 0.5}, "axis in the face x = 0"},
        {{1.0, 3.0, 1.0}, {1.0, 0.0, 1.0}, "axis along the edge x = z = 1"},
    };
    outputs gl, ref;
    out_alloc(&gl, W, H);
    out_alloc(&ref, W, H);
    for (int with_p = 0; with_p < 2; ++with_p)
        for (int k = 0; k < 4; ++k) {
            insitu__camera cam;
            su_camera(&cam, views[k].eye[0], views[k].eye[1], views[k].eye[2], views[k].at[0], views[k].at[1],
                      views[k].at[2], 20.0, W, H);
            if (k == 3) { cam.up[1] = 0; cam.up[2] = 1; }
            insitu__view v;
            insitu__camera_view(&cam, 0, &v);
            insitu__render_settings rs;
            su_settings(&rs, INSITU__QUALITY_HIGH);
            CHECK(insitu__renderer_set_particles(ren, with_p ? &ps : NULL, &rs, &m) == INSITU_OK);
            char label[96];
            snprintf(label, sizeof label, "%s%s:", views[k].what, with_p ? " + particles" : "");
            gl_draw_ok(ren, &v, &rs, &gl, label);
            ref_draw(&g, &tf, with_p ? &ps : NULL, &v, &ref, label);
            /* The pixel on the axis (16, 16), and its row or column, lie exactly on a face or
             * edge of the box (the reference counts the box as closed). Before the fix in
             * box_hit (raycast_frag.glsl) GL dropped them: GLSL's min/max swallowed the NaN of
             * 0 * inf, so these rays missed the box (error 0.19 in alpha). */
            int c = 4 * (16 * W + 16);
            double e = 0;
            for (int q = 0; q < 4; ++q)
                e = fmax(e, fabs(gl.rgba[c + q] - ref.rgba[c + q]));
            printf("  grazing pixel: GL A %.4f, reference A %.4f\n", gl.rgba[c + 3], ref.rgba[c + 3]);
            CHECK_FIGURE(e, 8.2e-4); /* the pixel: no worse than the image's worst */
            compare(&gl, &ref, label, 5.7e-5, 8.2e-4);
        }
    pset_free(&ps);
    insitu__colormap_free(&tf.cmap);
    free(vals);
    out_free(&gl);
    out_free(&ref);
    su_done(&ren);
}

static long peak_rss_mb(void)
{
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    return ru.ru_maxrss / 1024;
}

/* A 1x1 image: its one ray is the camera's axis. */
static void image_1x1(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__grid_view g;
    double *vals = su_grid(&g, 32, 32, 32, f_smooth);
    insitu__transfer tf;
    smooth_tf(&tf, 0, 1.2, 3.0);
    insitu__particle_set ps;
    pset_alloc(&ps, 500, 2.0);
    for (size_t i = 0; i < 500; ++i)
        pset_set(&ps, i, 0.2 + 0.6 * urand(), 0.2 + 0.6 * urand(), 0.2 + 0.6 * urand(), 0.02 + 0.02 * urand(), 60, 1,
                 0.4, 0.1);
    insitu__msg m = {{0}};
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_HIGH);
    CHECK(insitu__renderer_set_grid(ren, &g, &tf, NULL, &m) == INSITU_OK);
    CHECK(insitu__renderer_set_particles(ren, &ps, &rs, &m) == INSITU_OK);
    {
        insitu__camera cam;
        su_camera(&cam, 1.8, 1.2, 2.5, 0.5, 0.5, 0.5, 30.0, 1, 1);
        insitu__view v;
        insitu__camera_view(&cam, 0, &v);
        outputs gl, ref;
        out_alloc(&gl, 1, 1);
        out_alloc(&ref, 1, 1);
        gl_draw_ok(ren, &v, &rs, &gl, "1x1");
        ref_draw(&g, &tf, &ps, &v, &ref, "1x1");
        printf("1x1: GL (%.4f %.4f %.4f %.4f), reference (%.4f %.4f %.4f %.4f)\n", gl.rgba[0], gl.rgba[1], gl.rgba[2],
               gl.rgba[3], ref.rgba[0], ref.rgba[1], ref.rgba[2], ref.rgba[3]);
        CHECK(ref.rgba[3] > 0.5);
        compare(&gl, &ref, "1x1 image:", 1.3e-4, 2.2e-4);
        out_free(&gl);
        out_free(&ref);
    }
    pset_free(&ps);
    insitu__colormap_free(&tf.cmap);
    free(vals);
    su_done(&ren);
}

/* A 4096x4096 image of a light scene (16^3 grid, 200 particles, the draft preset, the box
 * filling about a quarter of the view, so that llvmpipe renders it in about a minute), a 64x64 subsample of its pixels against the
 * reference (rays traced one by one), and the host memory stated: 4096^2 x RGBA float is
 * 256 MiB per buffer; this test holds RGBA, the two layers and Z (832 MiB), the renderer
 * reads back through a scratch of two RGBA planes (512 MiB), and llvmpipe keeps the four
 * RGBA32F ray-state images in host memory (1 GiB): about 2.4 GiB in all. */
static void image_4096(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__grid_view g;
    double *vals = su_grid(&g, 16, 16, 16, f_smooth);
    insitu__transfer tf;
    smooth_tf(&tf, 0, 1.2, 3.0);
    insitu__particle_set ps;
    pset_alloc(&ps, 200, 2.0);
    for (size_t i = 0; i < 200; ++i)
        pset_set(&ps, i, 0.2 + 0.6 * urand(), 0.2 + 0.6 * urand(), 0.2 + 0.6 * urand(), 0.02 + 0.02 * urand(), 60, 1,
                 0.4, 0.1);
    insitu__msg m = {{0}};
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_DRAFT);
    CHECK(insitu__renderer_set_grid(ren, &g, &tf, NULL, &m) == INSITU_OK);
    CHECK(insitu__renderer_set_particles(ren, &ps, &rs, &m) == INSITU_OK);
    {
        const int S = 4096;
        insitu__camera cam;
        su_camera(&cam, 1.8, 1.2, 2.5, 0.5, 0.5, 0.5, 60.0, S, S); /* the box fills ~1/4 */
        insitu__view v;
        insitu__camera_view(&cam, 0, &v);
        long before = peak_rss_mb();
        outputs gl;
        out_alloc(&gl, S, S);
        double t0 = insitu__now_ms();
        insitu_result r = gl_draw(ren, &v, &rs, &gl, "4096x4096", &m);
        double ms = insitu__now_ms() - t0;
        CHECK_MSG(r == INSITU_OK, "4096x4096: %s", m.text);
        printf("4096x4096: rendered in %.1f s in %d passes; peak host memory %ld MiB (%ld MiB before the image)\n",
               ms / 1e3, insitu__renderer_last_passes(ren), peak_rss_mb(), before);
        /* the layer split and the total agree everywhere */
        double worst = 0;
        size_t n = (size_t)4 * S * S;
        for (size_t i = 0; i < n; i += 7)
            worst = fmax(worst, fabs((double)gl.grid[i] + gl.points[i] - gl.rgba[i]));
        CHECK_LE(worst, 1e-5);
        /* a 64x64 subsample against the reference, ray by ray */
        insitu__ref_scene sc = {&g, &tf, &ps, 1e-5};
        double se = 0, mx = 0;
        int count = 0;
        for (int y = 31; y < S; y += 64)
            for (int x = 31; x < S; x += 64) {
                double d[3], rgba[4];
                insitu__view_ray(&v, x + 0.5, y + 0.5, d);
                insitu__reference_ray(&sc, v.eye, d, rgba, NULL, NULL);
                for (int q = 0; q < 4; ++q) {
                    double e = gl.rgba[4 * ((size_t)y * S + x) + q] - rgba[q];
                    se += e * e;
                    mx = fmax(mx, fabs(e));
                }
                count++;
            }
        double rmse = sqrt(se / (4.0 * count));
        printf("4096x4096, %d subsampled pixels against the reference: RMSE %.3g, max |diff| %.3g\n", count, rmse,
               mx);
        CHECK_FIGURE(rmse, 2.7e-3); /* draft preset: project mode, 5-voxel steps */
        CHECK_FIGURE(mx, 8.3e-2);
        /* 4 output buffers (13 floats/pixel), readback scratch (8), the GL side (16 + frame) */
        CHECK_LE(peak_rss_mb() - before, 4096);
        out_free(&gl);
    }
    pset_free(&ps);
    insitu__colormap_free(&tf.cmap);
    free(vals);
    su_done(&ren);
}

CHECK_MAIN({"far_offset", far_offset}, {"radii_range", radii_range}, {"coincident", coincident},
           {"kappa_range", kappa_range}, {"sigma_huge", sigma_huge}, {"zero_extinction", zero_extinction},
           {"grid_nonfinite", grid_nonfinite}, {"log_extreme_range", log_extreme_range},
           {"log_nonpositive", log_nonpositive}, {"thin_grids", thin_grids}, {"camera_inside", camera_inside},
           {"grazing", grazing}, {"image_1x1", image_1x1}, {"image_4096", image_4096})
