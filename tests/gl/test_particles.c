/* test_particles.c -- particles in the GPU raycast: closed forms, seams, ordering with the
 * grid, every mode against the reference, edge cases, the GPU octree buffers, layers. */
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

typedef struct pset_store {
    insitu__particle_set ps;
} pset_store;

static uint64_t rng = 88172645463325252ull;
static double urand(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return (double)(rng >> 11) / 9007199254740992.0;
}

/* Closed form of DESIGN.md: optical depth of one particle at impact distance d. */
static double tau_closed(double sigma, double kappa, double r, double d)
{
    if (d >= r)
        return 0.0;
    return sigma * exp(-kappa * d * d / (r * r)) * r * sqrt(INSITU__PI / kappa) * erf(sqrt(kappa * (1 - d * d / (r * r))));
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
                      const insitu__view *v, float *rgba, float *grid)
{
    insitu__msg m = {{0}};
    insitu__ref_scene sc = {g, tf, ps, 1e-6};
    CHECK_MSG(insitu__reference_render(&sc, v, 0, rgba, grid, NULL, &m) == INSITU_OK, "%s", m.text);
}

static void upload(insitu__renderer *ren, const insitu__particle_set *ps, const insitu__render_settings *rs)
{
    insitu__msg m = {{0}};
    CHECK_MSG(insitu__renderer_set_particles(ren, ps, rs, &m) == INSITU_OK, "%s", m.text);
}

/* One particle, exact mode: opacity = 1 - exp(-tau(d)) at every impact distance. */
static void single_exact(void)
{
    insitu__renderer *ren = su_renderer();
    const double kappas[] = {0.5, 2.0, 8.0};
    const int W = 64, H = 64;
    float *img = malloc(sizeof(float) * 4 * W * H);
    insitu__camera cam;
    su_camera(&cam, 0.5, 0.5, 40.0, 0.5, 0.5, 0.5, 0.75, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    double worst = 0;
    int inside = 0, outside = 0;
    for (int k = 0; k < 3; ++k) {
        insitu__particle_set ps;
        pset_alloc(&ps, 1, kappas[k]);
        pset_set(&ps, 0, 0.5, 0.5, 0.5, 0.2, 6.0, 1, 1, 1);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_HIGH);
        rs.termination = 1.0;
        upload(ren, &ps, &rs);
        draw(ren, &v, &rs, 0, img, NULL, NULL);
        for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x) {
                double d[3], oc[3], tc = 0;
                insitu__view_ray(&v, x + 0.5, y + 0.5, d);
                for (int a = 0; a < 3; ++a) {
                    oc[a] = ps.pos[a] - v.eye[a];
                    tc += oc[a] * d[a];
                }
                double q = 0;
                for (int a = 0; a < 3; ++a)
                    q += (oc[a] - tc * d[a]) * (oc[a] - tc * d[a]);
                double dist = sqrt(q), want = 1 - exp(-tau_closed(6.0, kappas[k], 0.2, dist));
                double got = img[4 * (y * W + x) + 3];
                if (fabs(got - want) > worst)
                    worst = fabs(got - want);
                CHECK_NEAR(got, want, 1e-3);
                if (dist < 0.2) inside++; else outside++;
            }
        pset_free(&ps);
    }
    printf("single particle, exact mode: max |alpha - (1 - exp(-tau(d)))| = %.3g (%d pixels inside, %d outside)\n",
           worst, inside, outside);
    CHECK_FIGURE(worst, 2.2e-6);
    CHECK(inside > 1000 && outside > 100);
    free(img);
    su_done(&ren);
}

/* Many small particles force the tree to split; one big particle sits across the split
 * planes (paper Fig. 2). Its image must show no seam where the node boundaries project. */
static void seam(void)
{
    insitu__renderer *ren = su_renderer();
    size_t n = 600;
    insitu__particle_set ps;
    pset_alloc(&ps, n, 3.0);
    for (size_t i = 1; i < n; ++i) /* a field of small particles around the box */
        pset_set(&ps, i, urand(), urand(), 0.05 + 0.1 * urand(), 0.01 + 0.01 * urand(), 20, 0.2, 0.4, 0.9);
    pset_set(&ps, 0, 0.5, 0.5, 0.5, 0.18, 8.0, 1.0, 0.5, 0.1);
    const int W = 96, H = 96;
    insitu__camera cam;
    su_camera(&cam, 0.5, 0.5, 3.0, 0.5, 0.5, 0.5, 9.0, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    float *gpu = malloc(sizeof(float) * 4 * W * H), *ref = malloc(sizeof(float) * 4 * W * H);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_HIGH);
    rs.leaf_threshold = 4;
    upload(ren, &ps, &rs);
    insitu__octree_stats st;
    insitu__octree_get_stats(insitu__renderer_octree(ren), &st);
    printf("tree: %zu leaves, depth %d, %zu entries for %zu particles\n", st.leaves, st.depth, st.point_entries, n);
    CHECK(st.depth >= 3);
    draw(ren, &v, &rs, 0, gpu, NULL, NULL);
    reference(NULL, NULL, &ps, &v, ref, NULL);
    /* the root's split planes x = 0.5 and y = 0.5 project to the middle column and row */
    double seam_max = 0, rest_max = 0;
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
            double e = 0;
            for (int c = 0; c < 4; ++c)
                e = fmax(e, fabs(gpu[4 * (y * W + x) + c] - ref[4 * (y * W + x) + c]));
            bool on_seam = abs(x - W / 2) <= 1 || abs(y - H / 2) <= 1;
            if (on_seam) seam_max = fmax(seam_max, e); else rest_max = fmax(rest_max, e);
        }
    su_metrics mt = su_compare(gpu, ref, (size_t)4 * W * H);
    printf("straddling particle: max |GL - reference| on the node boundaries %.3g, elsewhere %.3g, RMSE %.3g\n",
           seam_max, rest_max, mt.rmse);
    CHECK_FIGURE(seam_max, 3.8e-4);
    CHECK_LE(seam_max, 2 * rest_max + 1e-4); /* no worse on the seam than elsewhere */
    CHECK_FIGURE(mt.rmse, 8.9e-5);
    pset_free(&ps);
    free(gpu);
    free(ref);
    su_done(&ren);
}

static double f_slab(double x, double y, double z)
{
    (void)x; (void)y;
    return (z > 0.4 && z < 0.6) ? 1.0 : 0.0;
}

/* The paper's central claim: a red particle in front of a blue slab and behind it give the
 * two different colours the reference gives. */
static void ordering(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__grid_view g;
    double *vals = su_grid(&g, 20, 20, 20, f_slab);
    static const double BLUE[3] = {0.1, 0.2, 1.0};
    const double t[2] = {0, 1}, xi[2] = {0, 6};
    insitu__transfer tf;
    su_transfer(&tf, BLUE, BLUE, 0, 1, 2, t, xi);
    insitu__msg m;
    CHECK(insitu__renderer_set_grid(ren, &g, &tf, NULL, &m) == INSITU_OK);
    const int W = 32, H = 32;
    insitu__camera cam;
    su_camera(&cam, 0.5, 0.5, 3.0, 0.5, 0.5, 0.5, 10.0, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    float *gpu = malloc(sizeof(float) * 4 * W * H), *ref = malloc(sizeof(float) * 4 * W * H);
    float centre[2][4];
    for (int mode = 0; mode < 3; ++mode)
        for (int side = 0; side < 2; ++side) {
            insitu__particle_set ps;
            pset_alloc(&ps, 1, 2.0);
            pset_set(&ps, 0, 0.5, 0.5, side == 0 ? 0.82 : 0.18, 0.15, 12.0, 1.0, 0.05, 0.02);
            insitu__render_settings rs;
            su_settings(&rs, INSITU__QUALITY_HIGH);
            rs.point_mode = (insitu__point_mode)mode;
            upload(ren, &ps, &rs);
            draw(ren, &v, &rs, 0, gpu, NULL, NULL);
            reference(&g, &tf, &ps, &v, ref, NULL);
            int c = 4 * ((H / 2) * W + W / 2);
            memcpy(centre[side], gpu + c, sizeof centre[side]);
            printf("mode %d, particle %s the slab: GL (%.4f %.4f %.4f %.4f), reference (%.4f %.4f %.4f %.4f)\n", mode,
                   side == 0 ? "in front of" : "behind", gpu[c], gpu[c + 1], gpu[c + 2], gpu[c + 3], ref[c], ref[c + 1],
                   ref[c + 2], ref[c + 3]);
            double worst = 0;
            for (int k = 0; k < 4; ++k)
                worst = fmax(worst, fabs(gpu[c + k] - ref[c + k]));
            CHECK_FIGURE(worst, 4.0e-4); /* every mode: 1e-4 to 4e-4 in the blue channel */
            pset_free(&ps);
        }
    /* (checked on the last mode; every mode matched the reference above) */
    CHECK(centre[0][0] > centre[0][2]); /* red in front: red wins */
    CHECK(centre[1][2] > centre[1][0]); /* red behind: blue wins */
    insitu__colormap_free(&tf.cmap);
    free(vals);
    free(gpu);
    free(ref);
    su_done(&ren);
}

static double f_smooth(double x, double y, double z)
{
    return exp(-((x - 0.5) * (x - 0.5) + (y - 0.45) * (y - 0.45) + (z - 0.5) * (z - 0.5)) / 0.05) + 0.2 * y;
}

/* A mixed scene: each mode's error against the reference, printed; exact within 2e-3. */
/* The mixed scenes' grid: a smooth 32^3 field, a blue-to-white map, handed to `ren`. */
static double *mixed_grid(insitu__renderer *ren, insitu__grid_view *g, insitu__transfer *tf)
{
    double *vals = su_grid(g, 32, 32, 32, f_smooth);
    static const double A[3] = {0.1, 0.1, 0.4}, B[3] = {0.9, 0.9, 1.0};
    const double t[3] = {0, 0.5, 1}, xi[3] = {0, 0.8, 3};
    su_transfer(tf, A, B, 0, 1.2, 3, t, xi);
    insitu__msg m;
    CHECK(insitu__renderer_set_grid(ren, g, tf, NULL, &m) == INSITU_OK);
    return vals;
}

static void modes_vs_reference(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__grid_view g;
    insitu__transfer tf;
    double *vals = mixed_grid(ren, &g, &tf);
    size_t n = 3000;
    insitu__particle_set ps;
    pset_alloc(&ps, n, 3.0);
    for (size_t i = 0; i < n; ++i) {
        int cl = (int)(i % 3);
        double cx = 0.3 + 0.2 * cl, cy = 0.4 + 0.1 * cl, cz = 0.5;
        double r = 0.004 * pow(5.0, urand()) * 2.5;
        pset_set(&ps, i, cx + 0.08 * (urand() - 0.5) * 2, cy + 0.08 * (urand() - 0.5) * 2, cz + 0.08 * (urand() - 0.5) * 2,
                 r, 150.0, cl == 0 ? 1.0 : 0.2, cl == 1 ? 1.0 : 0.3, cl == 2 ? 1.0 : 0.1);
    }
    const int W = 100, H = 80;
    insitu__camera cam;
    su_camera(&cam, 1.6, 1.1, 2.2, 0.5, 0.5, 0.5, 28.0, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    size_t nv = (size_t)4 * W * H;
    float *gpu = malloc(sizeof(float) * nv), *ref = malloc(sizeof(float) * nv);
    reference(&g, &tf, &ps, &v, ref, NULL);
    const char *names[3] = {"exact", "project", "sample"};
    for (int mode = 0; mode < 3; ++mode)
        for (int sort = 1; sort >= 0; --sort) {
            insitu__render_settings rs;
            su_settings(&rs, INSITU__QUALITY_HIGH);
            rs.point_mode = (insitu__point_mode)mode;
            rs.sort = sort;
            upload(ren, &ps, &rs);
            draw(ren, &v, &rs, 0, gpu, NULL, NULL);
            su_metrics mt = su_compare(gpu, ref, nv);
            printf("mode %-7s sort %-3s: RMSE %.3g, max abs %.3g\n", names[mode], sort ? "on" : "off", mt.rmse, mt.max_abs);
            CHECK_EQ_INT(mt.nonfinite, 0);
            /* figures by mode (exact, project, sample) and sort (on, off) */
            static const double fig_rmse[3][2] = {{6.2e-5, 6.2e-5}, {1.8e-3, 1.5e-3}, {7.1e-5, 7.1e-5}};
            static const double fig_max[3][2] = {{1.2e-3, 1.2e-3}, {8.8e-2, 8.7e-2}, {8.8e-4, 8.8e-4}};
            CHECK_FIGURE(mt.rmse, fig_rmse[mode][1 - sort]);
            CHECK_FIGURE(mt.max_abs, fig_max[mode][1 - sort]);
        }
    pset_free(&ps);
    insitu__colormap_free(&tf.cmap);
    free(vals);
    free(gpu);
    free(ref);
    su_done(&ren);
}

static void edge_cases(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 48, H = 40;
    size_t nv = (size_t)4 * W * H;
    float *gpu = malloc(sizeof(float) * nv), *ref = malloc(sizeof(float) * nv), *plain = malloc(sizeof(float) * nv);
    insitu__camera cam;
    su_camera(&cam, 1.8, 1.2, 2.5, 0.5, 0.5, 0.5, 30.0, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    insitu__grid_view g;
    double *vals = su_grid(&g, 24, 24, 24, f_smooth);
    static const double A[3] = {0.1, 0.1, 0.4}, B[3] = {0.9, 0.9, 1.0};
    const double t[2] = {0, 1}, xi[2] = {0, 2};
    insitu__transfer tf;
    su_transfer(&tf, A, B, 0, 1.2, 2, t, xi);
    insitu__msg m;
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_HIGH);
    CHECK(insitu__renderer_set_grid(ren, &g, &tf, NULL, &m) == INSITU_OK);
    /* zero particles: the grid alone, identical to a grid-only render */
    insitu__particle_set ps;
    pset_alloc(&ps, 0, 2.0);
    upload(ren, &ps, &rs);
    draw(ren, &v, &rs, 0, plain, NULL, NULL);
    reference(&g, &tf, NULL, &v, ref, NULL);
    su_metrics mt = su_compare(plain, ref, nv);
    printf("zero particles: RMSE vs reference %.3g\n", mt.rmse);
    CHECK_FIGURE(mt.rmse, 6.8e-6);
    pset_free(&ps);
    /* one particle */
    pset_alloc(&ps, 1, 2.0);
    pset_set(&ps, 0, 0.6, 0.5, 0.55, 0.1, 30, 1, 0.2, 0.1);
    upload(ren, &ps, &rs);
    draw(ren, &v, &rs, 0, gpu, NULL, NULL);
    reference(&g, &tf, &ps, &v, ref, NULL);
    mt = su_compare(gpu, ref, nv);
    printf("one particle: RMSE %.3g, max abs %.3g\n", mt.rmse, mt.max_abs);
    CHECK_FIGURE(mt.rmse, 2.0e-5);
    CHECK_FIGURE(mt.max_abs, 3.2e-4);
    pset_free(&ps);
    /* 100,000 coincident particles */
    size_t nc = 100000;
    pset_alloc(&ps, nc, 2.0);
    for (size_t i = 0; i < nc; ++i)
        pset_set(&ps, i, 0.45, 0.5, 0.5, 0.05, 0.02, 1, 0.8, 0.1);
    upload(ren, &ps, &rs);
    insitu__octree_stats st;
    insitu__octree_get_stats(insitu__renderer_octree(ren), &st);
    printf("100000 coincident: %zu nodes, %zu entries, depth %d\n", st.nodes, st.point_entries, st.depth);
    draw(ren, &v, &rs, 0, gpu, NULL, NULL);
    reference(&g, &tf, &ps, &v, ref, NULL);
    mt = su_compare(gpu, ref, nv);
    printf("100000 coincident particles: RMSE %.3g, max abs %.3g\n", mt.rmse, mt.max_abs);
    CHECK_EQ_INT(mt.nonfinite, 0);
    CHECK_FIGURE(mt.rmse, 2.8e-5);
    CHECK_FIGURE(mt.max_abs, 1.2e-3);
    pset_free(&ps);
    /* particles all outside the grid */
    pset_alloc(&ps, 50, 2.0);
    for (size_t i = 0; i < 50; ++i)
        pset_set(&ps, i, 1.3 + 0.3 * urand(), 0.2 + 0.6 * urand(), 0.2 + 0.6 * urand(), 0.03, 40, 0.2, 1, 0.3);
    upload(ren, &ps, &rs);
    draw(ren, &v, &rs, 0, gpu, NULL, NULL);
    reference(&g, &tf, &ps, &v, ref, NULL);
    mt = su_compare(gpu, ref, nv);
    printf("particles outside the grid: RMSE %.3g, max abs %.3g\n", mt.rmse, mt.max_abs);
    CHECK_FIGURE(mt.rmse, 7.6e-6);
    CHECK_FIGURE(mt.max_abs, 2.8e-4);
    su_metrics diff = su_compare(gpu, plain, nv);
    CHECK(diff.max_abs > 0.05); /* they are there */
    pset_free(&ps);
    insitu__colormap_free(&tf.cmap);
    free(vals);
    free(gpu);
    free(ref);
    free(plain);
    su_done(&ren);
}

typedef struct leafset {
    size_t n, cap;
    struct leafrec {
        int depth;
        uint32_t c[3];
        size_t count;
        uint64_t hash;
    } *v;
} leafset;

static void collect(void *user, const insitu__octree_leaf *l)
{
    leafset *s = user;
    if (s->n == s->cap) {
        s->cap = s->cap ? 2 * s->cap : 256;
        s->v = realloc(s->v, s->cap * sizeof *s->v);
    }
    uint64_t h = 1469598103934665603ull;
    for (size_t i = 0; i < l->count; ++i)
        h = (h ^ l->particles[i]) * 1099511628211ull;
    struct leafrec r = {l->depth, {l->coord[0], l->coord[1], l->coord[2]}, l->count, h};
    s->v[s->n++] = r;
}

static int cmp_leaf(const void *a, const void *b)
{
    const struct leafrec *x = a, *y = b;
    if (x->depth != y->depth) return x->depth - y->depth;
    for (int i = 0; i < 3; ++i)
        if (x->c[i] != y->c[i]) return x->c[i] < y->c[i] ? -1 : 1;
    return 0;
}

/* The octree buffers read back from GL decode to the CPU tree. */
static void gpu_buffers_decode(void)
{
    insitu__renderer *ren = su_renderer();
    size_t n = 20000;
    insitu__particle_set ps;
    pset_alloc(&ps, n, 2.0);
    for (size_t i = 0; i < n; ++i)
        pset_set(&ps, i, urand(), urand() * urand(), urand(), 0.002 + 0.01 * urand(), 10, 1, 1, 1);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    upload(ren, &ps, &rs);
    uint32_t *nodes = NULL, *entries = NULL;
    size_t nw = 0, ne = 0;
    insitu__msg m = {{0}};
    CHECK_MSG(insitu__renderer_read_octree(ren, &nodes, &nw, &entries, &ne, &m) == INSITU_OK, "%s", m.text);
    leafset a = {0}, b = {0};
    CHECK_MSG(insitu__octree_gpu_for_each_leaf(nodes, nw, entries, ne, collect, &a, &m) == INSITU_OK, "%s", m.text);
    insitu__octree_for_each_leaf(insitu__renderer_octree(ren), collect, &b);
    printf("GPU buffers: %zu node words, %zu entries; %zu leaves decoded, %zu in the CPU tree; %.1f bytes/particle\n",
           nw, ne, a.n, b.n, (double)insitu__renderer_particle_bytes(ren) / (double)n);
    CHECK_EQ_INT(a.n, b.n);
    qsort(a.v, a.n, sizeof *a.v, cmp_leaf);
    qsort(b.v, b.n, sizeof *b.v, cmp_leaf);
    int mismatches = 0;
    for (size_t i = 0; i < a.n && i < b.n; ++i)
        if (cmp_leaf(&a.v[i], &b.v[i]) || a.v[i].count != b.v[i].count || a.v[i].hash != b.v[i].hash)
            mismatches++;
    CHECK_EQ_INT(mismatches, 0);
    CHECK_LE((double)insitu__renderer_particle_bytes(ren) / (double)n, 64.0);
    free(a.v);
    free(b.v);
    free(nodes);
    free(entries);
    pset_free(&ps);
    su_done(&ren);
}

/* grid.RGBA + points.RGBA = RGBA, and the grid's share matches the reference's. */
static void layers_sum(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__grid_view g;
    double *vals = su_grid(&g, 24, 24, 24, f_smooth);
    static const double A[3] = {0.1, 0.1, 0.4}, B[3] = {0.9, 0.9, 1.0};
    const double t[2] = {0, 1}, xi[2] = {0, 2};
    insitu__transfer tf;
    su_transfer(&tf, A, B, 0, 1.2, 2, t, xi);
    insitu__msg m;
    CHECK(insitu__renderer_set_grid(ren, &g, &tf, NULL, &m) == INSITU_OK);
    insitu__particle_set ps;
    pset_alloc(&ps, 200, 2.0);
    for (size_t i = 0; i < 200; ++i)
        pset_set(&ps, i, 0.2 + 0.6 * urand(), 0.2 + 0.6 * urand(), 0.2 + 0.6 * urand(), 0.03, 60, 1, 0.3, 0.1);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_HIGH);
    upload(ren, &ps, &rs);
    const int W = 40, H = 32;
    insitu__camera cam;
    su_camera(&cam, 1.8, 1.2, 2.5, 0.5, 0.5, 0.5, 30.0, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    size_t nv = (size_t)4 * W * H;
    float *rgba = malloc(sizeof(float) * nv), *gl = malloc(sizeof(float) * nv), *pt = malloc(sizeof(float) * nv);
    float *ref = malloc(sizeof(float) * nv), *refg = malloc(sizeof(float) * nv);
    draw(ren, &v, &rs, INSITU__LAYER_GRID | INSITU__LAYER_POINTS, rgba, gl, pt);
    double worst = 0, pts = 0;
    for (size_t i = 0; i < nv; ++i) {
        worst = fmax(worst, fabs((double)gl[i] + pt[i] - rgba[i]));
        pts += pt[i];
    }
    printf("layers: max |grid + points - RGBA| = %.3g, points' total %.1f\n", worst, pts);
    CHECK_LE(worst, 1e-5);
    CHECK(pts > 1.0);
    reference(&g, &tf, &ps, &v, ref, refg);
    su_metrics mt = su_compare(gl, refg, nv);
    printf("grid layer vs reference's grid share: RMSE %.3g\n", mt.rmse);
    CHECK_FIGURE(mt.rmse, 9.0e-6);
    pset_free(&ps);
    insitu__colormap_free(&tf.cmap);
    free(vals);
    free(rgba); free(gl); free(pt); free(ref); free(refg);
    su_done(&ren);
}

#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>

/* What the program in use holds: is there a particle buffer, a grid sampler? */
static void program_has(bool *particles, bool *grid)
{
    GLint prog = 0;
    glGetIntegerv(GL_CURRENT_PROGRAM, &prog);
    *particles = glGetUniformLocation((GLuint)prog, "u_tb_nodes") >= 0;
    *grid = glGetUniformLocation((GLuint)prog, "u_grid") >= 0;
}

/* Model only what the scene requires: no particle code without particles, no grid code
 * without a grid (checked on the linked program's active resources). */
static void shader_features(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 16, H = 16;
    float img[16 * 16 * 4];
    insitu__camera cam;
    su_camera(&cam, 0.5, 0.5, 3, 0.5, 0.5, 0.5, 30, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    insitu__grid_view g;
    double *vals = su_grid(&g, 8, 8, 8, f_smooth);
    static const double A[3] = {0.1, 0.1, 0.4};
    const double t[1] = {0}, xi[1] = {1};
    insitu__transfer tf;
    su_transfer(&tf, A, A, 0, 1, 1, t, xi);
    insitu__msg m;
    bool has_p, has_g;
    CHECK(insitu__renderer_set_grid(ren, &g, &tf, NULL, &m) == INSITU_OK);
    draw(ren, &v, &rs, 0, img, NULL, NULL);
    program_has(&has_p, &has_g);
    CHECK(!has_p && has_g);
    insitu__particle_set ps;
    pset_alloc(&ps, 3, 2.0);
    for (int i = 0; i < 3; ++i)
        pset_set(&ps, (size_t)i, 0.3 + 0.2 * i, 0.5, 0.5, 0.1, 10, 1, 1, 1);
    upload(ren, &ps, &rs);
    draw(ren, &v, &rs, 0, img, NULL, NULL);
    program_has(&has_p, &has_g);
    CHECK(has_p && has_g);
    insitu__renderer_clear_grid(ren);
    draw(ren, &v, &rs, 0, img, NULL, NULL);
    program_has(&has_p, &has_g);
    CHECK(has_p && !has_g);
    printf("grid-only, mixed and particle-only programs hold only their own code\n");
    pset_free(&ps);
    insitu__colormap_free(&tf.cmap);
    free(vals);
    su_done(&ren);
}

/* More particles on a ray than the shader's per-ray list holds (LOCAL_MAX, 32), all in one
 * leaf: a column of 150 along the view axis, and 48 sharing one centre with distinct radii
 * (equal projections on every ray: the list fills with ties and the project loop merges
 * them). Alpha is order-free: 1 - exp(-sum of each particle's tau(d)), pixel by pixel; every mode (sample mode too,
 * which samples the kernels in steps) against it. */

static void list_overflow(void)
{
    insitu__renderer *ren = su_renderer();
    const int W = 48, H = 48;
    float *img = malloc(sizeof(float) * 4 * W * H);
    insitu__camera cam;
    su_camera(&cam, 0.5, 0.5, 40.0, 0.5, 0.5, 0.5, 0.75, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    const size_t n1 = 150, n2 = 48, n = n1 + n2;
    const double kappa = 2.0;
    insitu__particle_set ps;
    pset_alloc(&ps, n, kappa);
    for (size_t i = 0; i < n1; ++i)
        pset_set(&ps, i, 0.5 + 0.01 * sin((double)i), 0.5 + 0.01 * cos((double)i), 0.2 + 0.6 * (double)i / (double)n1,
                 0.15, 0.02, 1, 0.2, 0.2);
    for (size_t i = 0; i < n2; ++i)
        pset_set(&ps, n1 + i, 0.5, 0.5, 0.45, 0.05 + 0.002 * (double)i, 0.05, 0.2, 0.2, 1);
    double *want = malloc(sizeof(double) * W * H);
    double amax = 0;
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
            double d[3], tau = 0;
            insitu__view_ray(&v, x + 0.5, y + 0.5, d);
            for (size_t i = 0; i < n; ++i) {
                double oc[3], tc = 0, q = 0;
                for (int a = 0; a < 3; ++a) {
                    oc[a] = ps.pos[3 * i + a] - v.eye[a];
                    tc += oc[a] * d[a];
                }
                for (int a = 0; a < 3; ++a)
                    q += (oc[a] - tc * d[a]) * (oc[a] - tc * d[a]);
                tau += tau_closed(ps.sigma[i], kappa, ps.radius[i], sqrt(q));
            }
            want[y * W + x] = 1 - exp(-tau);
            amax = fmax(amax, want[y * W + x]);
        }
    CHECK(amax > 0.3 && amax < 0.95);   /* translucent: every particle counts */
    const char *names[3] = {"exact", "project", "sample"};
    for (int mode = 0; mode < 3; ++mode)
        for (int sort = 0; sort < 2; ++sort) {
            insitu__render_settings rs;
            su_settings(&rs, INSITU__QUALITY_HIGH);
            rs.point_mode = (insitu__point_mode)mode;
            rs.sort = sort;
            rs.termination = 1.0;
            rs.leaf_threshold = 100000;   /* one leaf holds them all */
            upload(ren, &ps, &rs);
            draw(ren, &v, &rs, 0, img, NULL, NULL);
            double worst = 0;
            int bad = 0;
            for (int k = 0; k < W * H; ++k) {
                worst = fmax(worst, fabs(img[4 * k + 3] - want[k]));
                for (int c = 0; c < 4; ++c)
                    bad += !isfinite(img[4 * k + c]);
            }
            printf("%d particles on a ray in one leaf, %s, sort %s: max |alpha - (1 - exp(-sum tau(d)))| = %.3g "
                   "(peak alpha %.3f)\n", (int)n, names[mode], sort ? "on" : "off", worst, amax);
            CHECK_EQ_INT(bad, 0);
            CHECK_FIGURE(worst, mode == 0 ? 1.2e-6 : mode == 1 ? 3.7e-6 : 1.6e-4); /* sample: kernel steps */
        }
    pset_free(&ps);
    free(want);
    free(img);
    su_done(&ren);
}

/* Rays that need several passes (llvmpipe's loop budget, pinned on any device; gl/raycast.c): fine
 * steps through a
 * grid and clustered particles, project and exact mode. Resuming must neither drop nor
 * repeat a particle: the image equals the one-pass-per-ray coarse rendering's accuracy
 * against the reference, and the pass count shows the resumption ran. */
static void multipass(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__grid_view g;
    insitu__transfer tf;
    double *vals = mixed_grid(ren, &g, &tf);
    size_t n = 2000;
    insitu__particle_set ps;
    pset_alloc(&ps, n, 3.0);
    for (size_t i = 0; i < n; ++i)
        pset_set(&ps, i, 0.5 + 0.3 * (urand() - 0.5), 0.5 + 0.3 * (urand() - 0.5), 0.5 + 0.3 * (urand() - 0.5),
                 0.01 + 0.03 * urand(), 20.0, urand(), urand(), urand());
    const int W = 40, H = 32;
    insitu__camera cam;
    su_camera(&cam, 1.6, 1.1, 2.2, 0.5, 0.5, 0.5, 28.0, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    size_t nv = (size_t)4 * W * H;
    float *gpu = malloc(sizeof(float) * nv), *ref = malloc(sizeof(float) * nv);
    reference(&g, &tf, &ps, &v, ref, NULL);
    float *one = malloc(sizeof(float) * nv);
    for (int mode = 0; mode < 2; ++mode) {
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_HIGH);
        rs.point_mode = mode == 0 ? INSITU__POINTS_PROJECT : INSITU__POINTS_EXACT;
        rs.termination = 1.0;
        upload(ren, &ps, &rs);
        /* llvmpipe's loop budget a pass (render_gl.c: 65535 / 16 - 64 iterations), pinned, so
         * that a GPU (4,000,000) cuts these rays into passes too and the resumption runs */
        insitu__renderer_set_budget(ren, 65535 / 16 - 64);
        /* alpha = 1 - exp(-(all the optical depth)) whatever the order: a particle dropped or
         * counted twice at a resumption shows against the one-pass image's */
        rs.step_voxels = mode == 0 ? 0.05 : 0.25;
        draw(ren, &v, &rs, 0, one, NULL, NULL);
        int passes1 = insitu__renderer_last_passes(ren);
        rs.step_voxels = 0.005;   /* ~10,000 grid steps a ray: several passes */
        draw(ren, &v, &rs, 0, gpu, NULL, NULL);
        int passes = insitu__renderer_last_passes(ren);
        su_metrics mt = su_compare(gpu, ref, nv);
        double da = 0;
        for (size_t k = 3; k < nv; k += 4)
            da = fmax(da, fabs(gpu[k] - one[k]));
        printf("%s, 0.005-voxel steps: %d passes, RMSE %.3g, max abs %.3g; max |alpha - alpha in %d pass(es)| %.3g\n",
               mode == 0 ? "project" : "exact", passes, mt.rmse, mt.max_abs, passes1, da);
        CHECK(passes > passes1);
        CHECK_EQ_INT(mt.nonfinite, 0);
        CHECK_FIGURE(mt.rmse, mode == 0 ? 3.7e-3 : 2.7e-5);
        CHECK_FIGURE(da, 4.4e-5);
    }
    free(one);
    pset_free(&ps);
    insitu__colormap_free(&tf.cmap);
    free(vals);
    free(gpu);
    free(ref);
    su_done(&ren);
}

CHECK_MAIN({"shader_features", shader_features}, {"single_exact", single_exact}, {"seam", seam}, {"ordering", ordering},
           {"modes_vs_reference", modes_vs_reference}, {"edge_cases", edge_cases},
           {"gpu_buffers_decode", gpu_buffers_decode}, {"layers_sum", layers_sum},
           {"list_overflow", list_overflow}, {"multipass", multipass})
