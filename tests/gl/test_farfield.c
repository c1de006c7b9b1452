/* test_farfield.c -- far-field splats (the paper's hybrid two-pass mode): off when no particle
 * is far (image bit-identical to the plain raycast, no splat code), a lone splat against the
 * reference, near and far particles each drawn exactly once, the splat layer composited at
 * the right depth against a grid slab (also across resumed passes), and which shader code
 * each case compiles. */
#include "scene_util.h"
#include "util.h"
#include "colormap.h"
#include "transfer.h"
#include "camera.h"
#include "params.h"
#include "scene.h"
#include "reference.h"
#include "gl/renderer.h"
#include "testing.h"

#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>

#include <stdint.h>

/* Colours on the GPU's 10-bit grid (points/point_words.c packs them as unorms), so that these tests,
 * which bound the splat's and the raycast's geometry and opacity at 1e-4, see no colour
 * quantisation (tests/gl/test_particles.c measures that on arbitrary colours). */
static double q10(double c)
{
    return floor(c * 1023.0 + 0.5) / 1023.0;
}

static void pset_set_q10(insitu__particle_set *ps, size_t i, double x, double y, double z, double r,
                         double sigma, double cr, double cg, double cb)
{
    cr = q10(cr);
    cg = q10(cg);
    cb = q10(cb);
    pset_set(ps, i, x, y, z, r, sigma, cr, cg, cb);
}

static uint64_t rng = 88172645463325252ull;
static double urand(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return (double)(rng >> 11) / 9007199254740992.0;
}

static double f_smooth(double x, double y, double z)
{
    return 0.6 + 0.4 * sin(6 * x) * cos(5 * y) * sin(4 * z + 1);
}

static void draw(insitu__renderer *ren, const insitu__view *v, const insitu__render_settings *rs, unsigned layers,
                 float *rgba, float *grid, float *points)
{
    insitu__msg m = {{0}};
    insitu__frame fr = {v->width, v->height, rgba, grid, points, NULL};
    insitu_result r = insitu__renderer_draw(ren, v, rs, layers, &fr, &m);
    CHECK_MSG(r == INSITU_OK, "%s", m.text);
}

static void reference(const insitu__grid_view *g, const insitu__transfer *tf, const insitu__particle_set *ps,
                      const insitu__view *v, float *rgba)
{
    insitu__msg m = {{0}};
    insitu__ref_scene sc = {g, tf, ps, 1e-6};
    CHECK_MSG(insitu__reference_render(&sc, v, 0, rgba, NULL, NULL, &m) == INSITU_OK, "%s", m.text);
}

static void upload(insitu__renderer *ren, const insitu__particle_set *ps, const insitu__render_settings *rs)
{
    insitu__msg m = {{0}};
    CHECK_MSG(insitu__renderer_set_particles(ren, ps, rs, &m) == INSITU_OK, "%s", m.text);
}

/* What the raycast program in use holds: particle code (the octree block), splat code. */
static void program_has(bool *particles, bool *splats)
{
    GLint prog = 0;
    glGetIntegerv(GL_CURRENT_PROGRAM, &prog);
    *particles = glGetUniformLocation((GLuint)prog, "u_tb_nodes") >= 0;
    *splats = glGetUniformLocation((GLuint)prog, "u_splat_color") >= 0;
}

static double dist3(const double *a, const double *b)
{
    double dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
    return sqrt(dx * dx + dy * dy + dz * dz);
}

/* The distance beyond every particle: bit-identical to the plain raycast (max abs diff 0),
 * no splat pass and no splat code. Just inside the farthest particle, the pass runs: so the
 * comparison is not between two runs of one code path by construction. */
static void beyond_all_equals_raycast(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__grid_view g;
    double *vals = su_grid(&g, 24, 24, 24, f_smooth);
    static const double A[3] = {0.1, 0.1, 0.4}, B[3] = {0.9, 0.9, 1.0};
    const double t[3] = {0, 0.5, 1}, xi[3] = {0, 0.8, 3};
    insitu__transfer tf;
    su_transfer(&tf, A, B, 0, 1.2, 3, t, xi);
    insitu__msg m;
    CHECK(insitu__renderer_set_grid(ren, &g, &tf, NULL, &m) == INSITU_OK);
    size_t n = 2000;
    insitu__particle_set ps;
    pset_alloc(&ps, n, 3.0);
    for (size_t i = 0; i < n; ++i)
        pset_set_q10(&ps, i, 0.2 + 0.6 * urand(), 0.2 + 0.6 * urand(), 0.2 + 0.6 * urand(), 0.01 + 0.02 * urand(), 80.0,
                 urand(), urand(), urand());
    const int W = 64, H = 48;
    insitu__camera cam;
    su_camera(&cam, 1.6, 1.1, 2.2, 0.5, 0.5, 0.5, 28.0, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    double dmax = 0;
    for (size_t i = 0; i < n; ++i)
        dmax = fmax(dmax, dist3(&ps.pos[3 * i], v.eye));
    size_t nv = (size_t)4 * W * H;
    float *plain = malloc(sizeof(float) * nv), *hyb = malloc(sizeof(float) * nv);
    for (int mode = 0; mode < 3; ++mode) {
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_BALANCED);
        rs.point_mode = (insitu__point_mode)mode;
        upload(ren, &ps, &rs);
        draw(ren, &v, &rs, 0, plain, NULL, NULL);
        /* beyond every particle by more than float's resolution of the centres, which reach the
         * near/far split as float scene coordinates (relative 6e-8 of the root box) */
        rs.far_field_distance = dmax * (1 + 1e-6);
        draw(ren, &v, &rs, 0, hyb, NULL, NULL);
        bool has_p, has_s;
        program_has(&has_p, &has_s);
        CHECK(has_p && !has_s);
        CHECK_EQ_INT(insitu__renderer_last_splats(ren), 0);
        su_metrics mt = su_compare(hyb, plain, nv);
        printf("mode %d, distance %.6f beyond every particle: max abs diff to the plain raycast %.3g\n", mode,
               rs.far_field_distance, mt.max_abs);
        CHECK_EQ_INT(memcmp(hyb, plain, sizeof(float) * nv), 0);
        CHECK_LE(mt.max_abs, 0.0);
        rs.far_field_distance = dmax * (1 - 1e-6);
        draw(ren, &v, &rs, 0, hyb, NULL, NULL);
        program_has(&has_p, &has_s);
        CHECK(has_p && has_s);
        CHECK_EQ_INT(insitu__renderer_last_splats(ren), 1);
    }
    pset_free(&ps);
    insitu__colormap_free(&tf.cmap);
    free(vals);
    free(plain);
    free(hyb);
    su_done(&ren);
}

/* Distance zero, one particle: the splat alone, against the reference's image of that
 * particle. Metric: RMSE and max abs error over RGBA; tolerance 1e-5 and 1e-4 (float
 * arithmetic and the shader's erf, |error| < 1.2e-7, against a reference at 1e-6). The
 * raycast holds no particle code (nothing near). */
static void single_splat_vs_reference(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 72, H = 56;
    size_t nv = (size_t)4 * W * H;
    float *img = malloc(sizeof(float) * nv), *ref = malloc(sizeof(float) * nv);
    const double kappas[3] = {0.5, 2.0, 8.0};
    const double where[3][4] = {{0.5, 0.5, 0.5, 0.2}, {0.3, 0.62, 0.41, 0.12}, {0.7, 0.35, 0.6, 0.05}};
    for (int k = 0; k < 3; ++k) {
        insitu__particle_set ps;
        pset_alloc(&ps, 1, kappas[k]);
        pset_set_q10(&ps, 0, where[k][0], where[k][1], where[k][2], where[k][3], 6.0 / where[k][3], 0.9, 0.5, 0.2);
        insitu__camera cam;
        su_camera(&cam, 0.5 + 0.3 * k, 0.6, 2.0, 0.5, 0.5, 0.5, 16.0, W, H);
        insitu__view v;
        insitu__camera_view(&cam, 0, &v);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_HIGH);
        rs.termination = 1.0;
        rs.far_field_distance = 0.0;
        upload(ren, &ps, &rs);
        draw(ren, &v, &rs, 0, img, NULL, NULL);
        bool has_p, has_s;
        program_has(&has_p, &has_s);
        CHECK(!has_p && has_s);
        CHECK_EQ_INT(insitu__renderer_last_splats(ren), 1);
        reference(NULL, NULL, &ps, &v, ref);
        su_metrics mt = su_compare(img, ref, nv);
        double peak = 0;
        for (size_t i = 3; i < nv; i += 4)
            peak = fmax(peak, ref[i]);
        printf("kappa %.1f: splat vs reference RMSE %.3g, max abs %.3g (peak opacity %.3f)\n", kappas[k], mt.rmse,
               mt.max_abs, peak);
        CHECK(peak > 0.5);
        CHECK_EQ_INT(mt.nonfinite, 0);
        CHECK_LE(mt.rmse, 1e-5);
        CHECK_LE(mt.max_abs, 1e-4);
        pset_free(&ps);
    }
    free(img);
    free(ref);
    su_done(&ren);
}

/* Particles at different distances, apart on screen, with the threshold between them: the
 * image matches the reference as the exact raycast of all of them does, so each particle is
 * drawn exactly once (a particle drawn twice or dropped changes its pixels by ~its opacity,
 * 0.3 or more here). Metric: max abs error over RGBA; tolerance: the plain exact raycast's own
 * error + 1e-4. */
static void near_far_split(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 96, H = 40;
    size_t nv = (size_t)4 * W * H;
    float *img = malloc(sizeof(float) * nv), *ref = malloc(sizeof(float) * nv), *plain = malloc(sizeof(float) * nv);
    insitu__particle_set ps;
    const int n = 8;
    pset_alloc(&ps, (size_t)n, 3.0);
    for (int i = 0; i < n; ++i)   /* a row along x, each one deeper than the last */
        pset_set_q10(&ps, (size_t)i, 0.1 + 0.8 * i / (n - 1.0), 0.5, 0.9 - 0.8 * i / (n - 1.0), 0.04, 40.0,
                 i % 2 ? 1.0 : 0.2, 0.6, i % 2 ? 0.1 : 1.0);
    insitu__camera cam;
    su_camera(&cam, 0.5, 0.5, 2.5, 0.5, 0.5, 0.5, 14.0, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    reference(NULL, NULL, &ps, &v, ref);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_HIGH);
    upload(ren, &ps, &rs);
    draw(ren, &v, &rs, 0, plain, NULL, NULL);
    su_metrics mp = su_compare(plain, ref, nv);
    double d[8];
    for (int i = 0; i < n; ++i)
        d[i] = dist3(&ps.pos[3 * i], v.eye);
    for (int cut = 1; cut < n; cut += 3) {
        rs.far_field_distance = 0.5 * (d[cut - 1] + d[cut]);
        size_t want_far = 0;
        for (int i = 0; i < n; ++i)
            want_far += d[i] > rs.far_field_distance;
        draw(ren, &v, &rs, 0, img, NULL, NULL);
        CHECK_EQ_INT(insitu__renderer_last_splats(ren), want_far);
        su_metrics mt = su_compare(img, ref, nv);
        printf("%zu far, %zu near: max abs to the reference %.3g (exact raycast of all: %.3g)\n", want_far,
               (size_t)n - want_far, mt.max_abs, mp.max_abs);
        CHECK_LE(mt.max_abs, mp.max_abs + 1e-4);
    }
    pset_free(&ps);
    free(img);
    free(ref);
    free(plain);
    su_done(&ren);
}

/* A ray that enters the octree's box through a face at a grazing angle, just where a particle's
 * sphere touches that face (the box is fitted to the spheres): the leaf lookup a hair past
 * the entry can still round to outside the box, and the raycast must not skip the box then.
 * Found with the near-field octree (a box fitted to a few near particles); checked here on the
 * plain raycast of those particles. Metric: max abs error over RGBA; bound 2x its figure, 2e-6. */
static void grazing_box_face(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 96, H = 40;
    size_t nv = (size_t)4 * W * H;
    float *img = malloc(sizeof(float) * nv), *ref = malloc(sizeof(float) * nv);
    insitu__particle_set ps;
    const int n = 4;
    pset_alloc(&ps, (size_t)n, 3.0);
    for (int i = 0; i < n; ++i)   /* the near half of near_far_split's row */
        pset_set_q10(&ps, (size_t)i, 0.1 + 0.8 * i / 7.0, 0.5, 0.9 - 0.8 * i / 7.0, 0.04, 40.0, i % 2 ? 1.0 : 0.2, 0.6,
                 i % 2 ? 0.1 : 1.0);
    insitu__camera cam;
    su_camera(&cam, 0.5, 0.5, 2.5, 0.5, 0.5, 0.5, 14.0, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    reference(NULL, NULL, &ps, &v, ref);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_HIGH);
    upload(ren, &ps, &rs);
    draw(ren, &v, &rs, 0, img, NULL, NULL);
    su_metrics mt = su_compare(img, ref, nv);
    printf("plain raycast, rays grazing the octree box's face: max abs to the reference %.3g\n", mt.max_abs);
    CHECK_FIGURE(mt.max_abs, 2.0e-6);
    pset_free(&ps);
    free(img);
    free(ref);
    su_done(&ren);
}

static double f_slab(double x, double y, double z)
{
    (void)x; (void)y;
    return z > 0.42 && z < 0.58 ? 1.0 : 0.0;
}

/* A far particle behind a grid slab and in front of it: the splat layer is composited at the
 * particle's depth, so the slab covers it or it covers the slab; checked against the
 * reference, with a fine grid step so that the rays are cut into several passes (the splat
 * must be added once, whichever pass reaches it). Metric: max abs error over RGBA; bound 2x its
 * figure, 1.3e-5; the two orderings differ by 0.69 (printed), so a wrong order fails.
 * Also: the grid and points layers sum to the image. */
static void ordering_grid_slab(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 48, H = 48;
    size_t nv = (size_t)4 * W * H;
    float *img = malloc(sizeof(float) * nv), *ref = malloc(sizeof(float) * nv);
    float *gl = malloc(sizeof(float) * nv), *pl = malloc(sizeof(float) * nv), *other = malloc(sizeof(float) * nv);
    insitu__grid_view g;
    double *vals = su_grid(&g, 16, 16, 64, f_slab);
    static const double A[3] = {0.2, 0.3, 1.0};
    const double t[2] = {0, 1}, xi[2] = {0, 8};
    insitu__transfer tf;
    su_transfer(&tf, A, A, 0, 1, 2, t, xi);
    insitu__msg m;
    CHECK(insitu__renderer_set_grid(ren, &g, &tf, NULL, &m) == INSITU_OK);
    insitu__camera cam;
    su_camera(&cam, 0.5, 0.5, 3.0, 0.5, 0.5, 0.5, 12.0, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    const double zs[2] = {0.25, 0.75};
    for (int k = 0; k < 2; ++k) {
        insitu__particle_set ps;
        pset_alloc(&ps, 1, 2.0);
        pset_set_q10(&ps, 0, 0.5, 0.5, zs[k], 0.15, 30.0, 1.0, 0.8, 0.1);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_HIGH);
        rs.termination = 1.0;
        rs.step_world = 1.0 / 4096;
        rs.far_field_distance = 0.0;
        upload(ren, &ps, &rs);
        /* llvmpipe's loop budget a pass (render_gl.c), pinned: several passes on a GPU too */
        insitu__renderer_set_budget(ren, 65535 / 16 - 64);
        draw(ren, &v, &rs, INSITU__LAYER_GRID | INSITU__LAYER_POINTS, img, gl, pl);
        int passes = insitu__renderer_last_passes(ren);
        CHECK_EQ_INT(insitu__renderer_last_splats(ren), 1);
        reference(&g, &tf, &ps, &v, ref);
        su_metrics mt = su_compare(img, ref, nv);
        double sum_err = 0;
        for (size_t i = 0; i < nv; ++i)
            sum_err = fmax(sum_err, fabs((double)gl[i] + pl[i] - img[i]));
        /* the other order: the same particle on the other side of the slab, mirrored in z */
        ps.pos[2] = 1.0 - zs[k];
        reference(&g, &tf, &ps, &v, other);
        su_metrics mo = su_compare(other, ref, nv);
        printf("particle %s the slab: %d passes, max abs to the reference %.3g (other order differs by %.3g), "
               "layers sum within %.3g\n", k == 0 ? "behind" : "in front of", passes, mt.max_abs, mo.max_abs, sum_err);
        CHECK(passes > 1);
        CHECK_FIGURE(mt.max_abs, 1.3e-5);
        CHECK(mo.max_abs > 0.1);
        CHECK_LE(sum_err, 1e-5);
        pset_free(&ps);
    }
    insitu__colormap_free(&tf.cmap);
    free(vals);
    free(img);
    free(ref);
    free(gl);
    free(pl);
    free(other);
    su_done(&ren);
}

/* Far splats that overlap on screen, one behind the other, in either index order: drawn far to
 * near ("over"), so the front one's colour wins, as in the reference; drawn in any other order
 * the back one would cover it (the two orders differ by far more than the bound, printed).
 * Metric: max abs error over RGBA against the reference; bound 2x the figure. */

static void splats_sorted(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 48, H = 40;
    size_t nv = (size_t)4 * W * H;
    float *img = malloc(sizeof(float) * nv), *ref = malloc(sizeof(float) * nv), *other = malloc(sizeof(float) * nv);
    insitu__camera cam;
    su_camera(&cam, 0.5, 0.5, 3.0, 0.5, 0.5, 0.5, 14.0, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    for (int order = 0; order < 2; ++order) {
        insitu__particle_set ps;
        pset_alloc(&ps, 2, 2.0);
        /* index 0 in front (z 0.7) or behind (z 0.3), offset so that both show */
        pset_set_q10(&ps, (size_t)order, 0.45, 0.5, 0.7, 0.15, 40.0, 1.0, 0.1, 0.1);
        pset_set_q10(&ps, (size_t)(1 - order), 0.55, 0.5, 0.3, 0.15, 40.0, 0.1, 0.2, 1.0);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_HIGH);
        rs.termination = 1.0;
        rs.far_field_distance = 0.0;
        upload(ren, &ps, &rs);
        draw(ren, &v, &rs, 0, img, NULL, NULL);
        CHECK_EQ_INT(insitu__renderer_last_splats(ren), 2);
        reference(NULL, NULL, &ps, &v, ref);
        su_metrics mt = su_compare(img, ref, nv);
        /* the other order: the front particle moved behind the back one */
        ps.pos[3 * (size_t)order + 2] = 0.1;
        reference(NULL, NULL, &ps, &v, other);
        su_metrics mo = su_compare(other, ref, nv);
        printf("two overlapping splats, front one at index %d: max abs to the reference %.3g (the other order "
               "differs by %.3g)\n", order, mt.max_abs, mo.max_abs);
        CHECK(mo.max_abs > 0.2);
        CHECK_FIGURE(mt.max_abs, 3.5e-5);
        pset_free(&ps);
    }
    free(img);
    free(ref);
    free(other);
    su_done(&ren);
}

CHECK_MAIN({"beyond_all_equals_raycast", beyond_all_equals_raycast}, {"splats_sorted", splats_sorted},
           {"single_splat_vs_reference", single_splat_vs_reference}, {"near_far_split", near_far_split},
           {"ordering_grid_slab", ordering_grid_slab}, {"grazing_box_face", grazing_box_face})
