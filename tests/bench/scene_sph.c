/* scene_sph.c -- insitu_bench --scene sph: SPH-like particles, whose kernels overlap 32 to 64
 * deep by construction (issue 21 items 1 and 2), against the paper scene's balanced frame timed
 * in the same run. Particles only, no grid, the paper scene's camera, 830x520.
 *
 * Data. `sph`: generated here, deterministic: halos (Plummer spheres, a few large ones at the
 * nodes of a web and many small ones along it), filaments between each node and its two
 * nearest nodes (Gaussian cross-section), and a uniform background; every particle the same
 * mass, radius = distance to its k-th nearest neighbour (k = 32 and 64; replay_knn_radii of the
 * replay's readers, a k-d tree). `gadget4`: the shared Gadget-4 snapshot's 32,768 gas particles
 * with their own SmoothingLength (the run's DesNumNgb, 64, is the neighbours column) and mass,
 * scaled into the unit box (positions and radii over BoxSize); needs HDF5 in the readers, else
 * its rows are skipped with a message. Kernels are normalised as `[particles] normalize_by =
 * mass` does and exposed as `sigma = auto` does (the library's own insitu__normalize_particles
 * and insitu__auto_sigma, run on the bench's particle set; the picked sigma is printed; --sigma V
 * pins it instead); colour by log SPH density (viridis).
 *
 * One CSV row per data set and preset (balanced, high):
 *   scene,particles,neighbours,width,height,preset,ms_median,ms_min,ms_max,build_ms,
 *   entries_per_particle,gpu_bytes,rmse,max_abs_err
 * ms_* over --frames timed frames after one warm-up frame; build_ms: a full octree build and
 * upload (insitu__renderer_set_particles); entries_per_particle: leaf-list entries over
 * particles; gpu_bytes: all the renderer holds on the GPU; rmse and max_abs_err of RGBA against
 * the double-precision reference renderer. The paper scene's balanced frame is timed before and
 * after the rows (--frames each) and the ratios to the median of those frames are printed, with
 * the goals. A failed draw, timed or not, fails the run.
 *
 * Options: --particles N (default: 32768 and 1000000), --neighbours K (default: 32 and 64),
 * --preset NAME (balanced or high), --ref-tolerance V (the reference's, default 1e-5), --no-gadget, --only-gadget, --gadget FILE, --sigma V, --width W --height H,
 * --ref PREFIX (reference images kept in PREFIX.<key words>, keyed as bench_ref_key does: scene,
 * reference version, tolerance, size, content hash; read back on a later run whose key
 * matches), --build-only (the balanced build and upload alone, no reference or draw: a line
 * `build_only,...` on stdout), --study (where the time goes, on the first data set: point modes, leaf thresholds
 * 8 to 64, octree statistics, kernels crossed and list entries visited per ray).
 * --quick: 4096 particles, 160x100, the paper yardstick at its own quick size. */
#include "bench.h"
#include "util.h"
#include "camera.h"
#include "params.h"
#include "reference.h"
#include "extinction.h"
#include "context_int.h"
#include "octree/octree.h"
#include "gl/egl_context.h"
#include "gl/renderer.h"
#include "testing.h"
#ifdef INSITU_BENCH_READERS
#include "readers.h"
#endif

#ifndef INSITU_BENCH_READERS
int bench_scene_sph(const bench_args *a)
{
    (void)a;
    fprintf(stderr, "insitu_bench: scene sph needs the replay's readers (insitu_replay_readers: configure with "
                    "-DINSITU_BUILD_EXAMPLES=ON)\n");
    return 1;
}
#else

#define SPH_TOLERANCE 1e-5
#define NODES 12
#define SUBHALOS 48

typedef struct sph_data {
    char scene[16];
    int neighbours;
    insitu__particle_set ps;
    double *mass;
    double sigma; /* what sigma = auto picked (or --sigma) */
} sph_data;

static void sph_free(sph_data *d)
{
    free(d->ps.pos);
    free(d->ps.radius);
    free(d->ps.sigma);
    free(d->ps.rgb);
    free(d->mass);
    memset(d, 0, sizeof *d);
}

static void plummer(double *p, const double c[3], double a)
{
    for (;;) {
        double u = urand();
        if (u < 1e-12)
            continue;
        double r = a / sqrt(pow(u, -2.0 / 3.0) - 1.0);
        if (r > 8 * a)
            continue;
        double z = 2 * urand() - 1, ph = 2 * INSITU__PI * urand(), s = sqrt(1 - z * z);
        p[0] = c[0] + r * s * cos(ph);
        p[1] = c[1] + r * s * sin(ph);
        p[2] = c[2] + r * z;
        return;
    }
}

/* n positions of the cosmic-web-like set (see the top of the file), all inside the unit box. */
static void sph_positions(double *pos, size_t n)
{
    bench_seed(0x5157A7E5ull);
    double node[NODES][3], na[NODES], nw[NODES], wsum = 0;
    for (int i = 0; i < NODES; ++i) {
        for (int k = 0; k < 3; ++k)
            node[i][k] = 0.15 + 0.7 * urand();
        na[i] = 0.008 + 0.02 * urand();
        nw[i] = na[i] * na[i];
        wsum += nw[i];
    }
    int fil[2 * NODES][2], nf = 0;
    for (int i = 0; i < NODES; ++i) {
        int best[2] = {-1, -1};
        double bd[2] = {1e30, 1e30};
        for (int j = 0; j < NODES; ++j) {
            if (j == i)
                continue;
            double d = 0;
            for (int k = 0; k < 3; ++k)
                d += (node[i][k] - node[j][k]) * (node[i][k] - node[j][k]);
            if (d < bd[0]) {
                bd[1] = bd[0], best[1] = best[0];
                bd[0] = d, best[0] = j;
            } else if (d < bd[1])
                bd[1] = d, best[1] = j;
        }
        for (int b = 0; b < 2; ++b) {
            int lo = i < best[b] ? i : best[b], hi = i < best[b] ? best[b] : i, dup = 0;
            for (int f = 0; f < nf; ++f)
                dup |= fil[f][0] == lo && fil[f][1] == hi;
            if (!dup) {
                fil[nf][0] = lo;
                fil[nf][1] = hi;
                nf++;
            }
        }
    }
    double sub[SUBHALOS][3], sa[SUBHALOS];
    for (int s = 0; s < SUBHALOS; ++s) {
        int f = (int)(urand() * nf) % nf;
        double t = urand();
        for (int k = 0; k < 3; ++k)
            sub[s][k] = node[fil[f][0]][k] + t * (node[fil[f][1]][k] - node[fil[f][0]][k]) + 0.006 * nrand();
        sa[s] = 0.002 + 0.005 * urand();
    }
    for (size_t i = 0; i < n;) {
        double *p = pos + 3 * i, u = urand();
        if (u < 0.35) { /* node halos, weighted by their area */
            double w = urand() * wsum;
            int h = 0;
            while (h < NODES - 1 && w > nw[h])
                w -= nw[h++];
            plummer(p, node[h], na[h]);
        } else if (u < 0.50) {
            int s = (int)(urand() * SUBHALOS) % SUBHALOS;
            plummer(p, sub[s], sa[s]);
        } else if (u < 0.85) {
            int f = (int)(urand() * nf) % nf;
            double t = urand();
            for (int k = 0; k < 3; ++k)
                p[k] = node[fil[f][0]][k] + t * (node[fil[f][1]][k] - node[fil[f][0]][k]) + 0.012 * nrand();
        } else
            for (int k = 0; k < 3; ++k)
                p[k] = urand();
        if (p[0] > 0 && p[0] < 1 && p[1] > 0 && p[1] < 1 && p[2] > 0 && p[2] < 1)
            ++i; /* else drawn again */
    }
}

/* Normalised kernels (normalize_by = mass) and the exposure (sigma = auto, or `fixed` > 0), by
 * the library's own code on a context that holds only what those two read. */
static int sph_extinction(sph_data *d, double fixed)
{
    insitu_context *ctx = calloc(1, sizeof *ctx);
    if (!ctx)
        return 1;
    size_t n = d->ps.count;
    insitu_attribute at = {"mass", INSITU_FLOAT64, d->mass, 0};
    ctx->cfg.normalize = INSITU__NORMALIZE_ATTRIBUTE;
    strcpy(ctx->cfg.normalize_by, "mass");
    ctx->cfg.sigma = fixed > 0 ? fixed : 1.0;
    ctx->cfg.sigma_auto = !(fixed > 0);
    ctx->particles.count = n;
    ctx->particles.attribute_count = 1;
    ctx->particles.attributes = &at;
    ctx->pset = d->ps;
    for (size_t i = 0; i < n; ++i)
        d->ps.sigma[i] = ctx->cfg.sigma;
    int rc = insitu__normalize_particles(ctx) != INSITU_OK || insitu__auto_sigma(ctx, 0) != INSITU_OK;
    if (rc)
        fprintf(stderr, "insitu_bench: sph: normalising the kernels failed: %s\n", ctx->error);
    d->sigma = ctx->cfg.sigma;
    if (!rc && ctx->cfg.sigma_auto) {
        fprintf(stderr, "insitu_bench: sph: sigma = auto picked nothing\n");
        rc = 1;
    }
    free(ctx);
    return rc;
}

/* Colour: log SPH density (mass / r^3), viridis over its 1st to 99th percentile. */
static void sph_colours(sph_data *d)
{
    size_t n = d->ps.count;
    double *ld = malloc(n * sizeof *ld), *sorted = malloc(n * sizeof *sorted);
    for (size_t i = 0; i < n; ++i) {
        double r = d->ps.radius[i];
        ld[i] = sorted[i] = log(d->mass[i] / (r * r * r) + 1e-300);
    }
    qsort(sorted, n, sizeof *sorted, cmp_double);
    double lo = sorted[(size_t)(0.01 * (double)(n - 1))], hi = sorted[(size_t)(0.99 * (double)(n - 1))];
    insitu__colormap cm;
    insitu__msg m;
    insitu__colormap_load("viridis", "", &cm, &m);
    for (size_t i = 0; i < n; ++i) {
        double t = hi > lo ? (ld[i] - lo) / (hi - lo) : 0.5, rgb[3];
        insitu__colormap_eval(&cm, fmin(fmax(t, 0.0), 1.0), rgb);
        for (int k = 0; k < 3; ++k)
            d->ps.rgb[3 * i + k] = insitu__srgb_to_linear(rgb[k]);
    }
    insitu__colormap_free(&cm);
    free(ld);
    free(sorted);
}

static int sph_alloc(sph_data *d, size_t n)
{
    d->ps.count = n;
    d->ps.kappa = 4.0;
    d->ps.pos = malloc(3 * n * sizeof(double));
    d->ps.radius = malloc(n * sizeof(double));
    d->ps.sigma = malloc(n * sizeof(double));
    d->ps.rgb = malloc(3 * n * sizeof(double));
    d->mass = malloc(n * sizeof(double));
    return !d->ps.pos || !d->ps.radius || !d->ps.sigma || !d->ps.rgb || !d->mass;
}

static int sph_generate(sph_data *d, size_t n, int k, double sigma)
{
    memset(d, 0, sizeof *d);
    strcpy(d->scene, "sph");
    d->neighbours = k;
    if (sph_alloc(d, n))
        return 1;
    double t0 = insitu__now_ms();
    sph_positions(d->ps.pos, n);
    char err[256];
    if (replay_knn_radii(d->ps.pos, n, k, d->ps.radius, err, sizeof err) != 0) {
        fprintf(stderr, "insitu_bench: sph: %s\n", err);
        return 1;
    }
    for (size_t i = 0; i < n; ++i)
        d->mass[i] = 1.0 / (double)n;
    sph_colours(d);
    fprintf(stderr, "sph data: %zu particles, radius = distance to neighbour %d, made in %.1f s\n", n, k,
            (insitu__now_ms() - t0) / 1e3);
    return sph_extinction(d, sigma);
}

static int sph_gadget(sph_data *d, const char *path, double sigma)
{
    memset(d, 0, sizeof *d);
    strcpy(d->scene, "gadget4");
    d->neighbours = 64; /* DesNumNgb in the run's parameters-usedvalues */
    replay_data rd;
    memset(&rd, 0, sizeof rd);
    char err[512];
    if (replay_read_gadget_hdf5(path, &rd, err, sizeof err) != 0) {
        fprintf(stderr, "insitu_bench: gadget4: %s\n", err);
        return 1;
    }
    const double *mass = NULL;
    for (size_t i = 0; i < rd.attr_count; ++i)
        if (!strcmp(rd.attr_name[i], "mass"))
            mass = rd.attr[i];
    if (!rd.radius || !mass || !rd.has_box || rd.count == 0) {
        fprintf(stderr, "insitu_bench: gadget4: %s has no smoothing lengths, masses or box\n", path);
        replay_data_free(&rd);
        return 1;
    }
    if (sph_alloc(d, rd.count)) {
        replay_data_free(&rd);
        return 1;
    }
    double L = 0;
    for (int k = 0; k < 3; ++k)
        L = fmax(L, rd.box_hi[k] - rd.box_lo[k]);
    for (size_t i = 0; i < rd.count; ++i) {
        for (int k = 0; k < 3; ++k)
            d->ps.pos[3 * i + k] = (rd.pos[3 * i + k] - rd.box_lo[k]) / L;
        d->ps.radius[i] = rd.radius[i] / L;
        d->mass[i] = mass[i];
    }
    replay_data_free(&rd);
    sph_colours(d);
    fprintf(stderr, "gadget4 data: %zu gas particles with their smoothing lengths, from %s\n", d->ps.count, path);
    return sph_extinction(d, sigma);
}

/* The reference image of d at view: from PREFIX.<words> (--ref PREFIX) when its key matches,
 * else rendered (and kept there with --ref). */
static int sph_reference(const bench_args *a, const sph_data *d, const insitu__view *view, float *ref,
                         size_t px, double *ref_s)
{
    const char *tol = bench_option(a, "--ref-tolerance");
    insitu__ref_scene rsc = {NULL, NULL, &d->ps, tol ? atof(tol) : SPH_TOLERANCE};
    char name[64], key[1024], path[1024];
    snprintf(name, sizeof name, "%s-n%zu-k%d", d->scene, d->ps.count, d->neighbours);
    bench_ref_key(key, sizeof key, name, &rsc, view);
    const char *prefix = bench_option(a, "--ref");
    if (prefix)
        snprintf(path, sizeof path, "%s.%s-%dx%d", prefix, name, view->width, view->height);
    *ref_s = 0;
    if (prefix && bench_read_floats(path, key, ref, 4 * px)) {
        fprintf(stderr, "reference image read from %s\n", path);
        return 0;
    }
    double t0 = insitu__now_ms();
    insitu__msg m = {{0}};
    if (insitu__reference_render(&rsc, view, 0, ref, NULL, NULL, &m) != INSITU_OK) {
        fprintf(stderr, "reference: %s\n", m.text);
        return 1;
    }
    *ref_s = (insitu__now_ms() - t0) / 1e3;
    if (prefix)
        bench_write_floats(path, key, ref, 4 * px);
    fprintf(stderr, "reference image (%s): %.1f s\n", name, *ref_s);
    return 0;
}

typedef struct timed {
    double med, mn, mx, build_ms, rmse, max_err;
    int passes;
    double samples;
} timed;

/* Builds (timed) and draws d with rs: a warm-up and `frames` timed frames; errors against ref. */
static int sph_time(insitu__renderer **renp, bool fresh, const insitu__particle_set *ps,
                    const insitu__render_settings *rs, const insitu__view *view, int frames, float *img,
                    const float *ref, const char *what, timed *t)
{
    insitu__msg m = {{0}};
    if (fresh) { /* a renderer of its own, so that no buffer sized for an earlier case is counted */
        insitu__renderer_destroy(renp);
        if (insitu__renderer_create(renp, &m) != INSITU_OK) {
            fprintf(stderr, "insitu_bench: %s: %s\n", what, m.text);
            return 1;
        }
        insitu__renderer_set_update_policy(*renp, INSITU__POLICY_REBUILD);
    }
    insitu__renderer *ren = *renp;
    double b0 = insitu__now_ms();
    if (insitu__renderer_set_particles(ren, ps, rs, &m) != INSITU_OK) {
        fprintf(stderr, "insitu_bench: %s: particles: %s\n", what, m.text);
        return 1;
    }
    t->build_ms = insitu__now_ms() - b0;
    insitu__frame fr = {view->width, view->height, img, NULL, NULL, NULL};
    if (insitu__renderer_draw(ren, view, rs, 0, &fr, &m) != INSITU_OK) {
        fprintf(stderr, "insitu_bench: %s: warm-up draw failed: %s\n", what, m.text);
        return 1;
    }
    double *ms = malloc(sizeof(double) * (size_t)frames);
    for (int f = 0; f < frames; ++f) {
        double f0 = insitu__now_ms();
        insitu_result dr = insitu__renderer_draw(ren, view, rs, 0, &fr, &m);
        ms[f] = insitu__now_ms() - f0;
        if (dr != INSITU_OK) { /* a failed draw is no fast frame: the run fails */
            fprintf(stderr, "insitu_bench: %s: timed draw %d failed: %s\n", what, f, m.text);
            free(ms);
            return 1;
        }
    }
    t->mn = t->mx = ms[0];
    for (int f = 0; f < frames; ++f) {
        t->mn = fmin(t->mn, ms[f]);
        t->mx = fmax(t->mx, ms[f]);
    }
    t->med = median(ms, (size_t)frames);
    free(ms);
    t->passes = insitu__renderer_last_passes(ren);
    t->samples = insitu__renderer_last_samples(ren);
    t->rmse = t->max_err = 0;
    if (ref) {
        size_t n = 4 * (size_t)view->width * (size_t)view->height;
        double se = 0;
        for (size_t i = 0; i < n; ++i) {
            double dd = (double)img[i] - ref[i];
            se += dd * dd;
            t->max_err = fmax(t->max_err, fabs(dd));
        }
        t->rmse = sqrt(se / (double)n);
    }
    return 0;
}

/* The paper scene's balanced frame (its own preset, point mode included): `frames` timed
 * frames after a warm-up, appended to ms[*n]. */
static int paper_yardstick(insitu__renderer *ren, bool quick, int frames, double *ms, int *n)
{
    scene s;
    memset(&s, 0, sizeof s);
    bench_seed(0);
    int W = quick ? 208 : 830, H = quick ? 130 : 520;
    make_grid(&s, quick ? 64 : 256);
    make_particles(&s, quick ? 15000 : 150000);
    paper_camera(&s.cam, W, H);
    insitu__view view;
    insitu__camera_view(&s.cam, 0, &view);
    insitu__msg m = {{0}};
    insitu__render_settings rs;
    memset(&rs, 0, sizeof rs);
    insitu__render_preset(INSITU__QUALITY_BALANCED, &rs);
    float *img = malloc((size_t)W * H * 4 * sizeof(float));
    int rc = 0;
    if (insitu__renderer_set_grid(ren, &s.gv, &s.tf, NULL, &m) != INSITU_OK) {
        fprintf(stderr, "insitu_bench: paper yardstick: grid: %s\n", m.text);
        rc = 1;
    }
    timed t;
    double *all = malloc(sizeof(double) * (size_t)frames);
    if (!rc) {
        /* sph_time's median sorts; keep each frame: time them one at a time */
        rc = sph_time(&ren, false, &s.ps, &rs, &view, 1, img, NULL, "paper yardstick", &t);
        all[0] = t.med;
        insitu__frame fr = {W, H, img, NULL, NULL, NULL};
        for (int f = 1; f < frames && !rc; ++f) {
            double f0 = insitu__now_ms();
            if (insitu__renderer_draw(ren, &view, &rs, 0, &fr, &m) != INSITU_OK) {
                fprintf(stderr, "insitu_bench: paper yardstick: timed draw failed: %s\n", m.text);
                rc = 1;
            }
            all[f] = insitu__now_ms() - f0;
        }
    }
    for (int f = 0; f < frames && !rc; ++f)
        ms[(*n)++] = all[f];
    free(all);
    free(img);
    free_scene(&s);
    return rc;
}

/* ------------------------------------------------------------------ --study */

typedef struct leafbox {
    double lo[3], hi[3];
    size_t count;
    const uint32_t *idx;
} leafbox;
typedef struct leafset {
    leafbox *v;
    size_t n, cap;
    double root[3], size;
} leafset;

static void collect_leaf(void *user, const insitu__octree_leaf *l)
{
    leafset *s = user;
    if (s->n == s->cap) {
        s->cap = s->cap ? 2 * s->cap : 1024;
        s->v = realloc(s->v, s->cap * sizeof *s->v);
    }
    leafbox *b = &s->v[s->n++];
    double w = s->size / (double)(1u << l->depth);
    for (int k = 0; k < 3; ++k) {
        b->lo[k] = s->root[k] + w * l->coord[k];
        b->hi[k] = b->lo[k] + w;
    }
    b->count = l->count;
    b->idx = l->particles;
}

/* The ray's parameter interval in the box, or false when it misses. */
static bool ray_box(const double o[3], const double inv[3], const double lo[3], const double hi[3], double *tin,
                    double *tout)
{
    double t0 = 0, t1 = INFINITY;
    for (int k = 0; k < 3; ++k) {
        double a = (lo[k] - o[k]) * inv[k], b = (hi[k] - o[k]) * inv[k];
        if (a > b) {
            double x = a;
            a = b;
            b = x;
        }
        t0 = fmax(t0, a);
        t1 = fmin(t1, b);
    }
    *tin = t0;
    *tout = t1;
    return t0 < t1;
}

typedef struct crossed {
    double tin, tout;
    size_t leaf;
} crossed;
static int cmp_crossed(const void *a, const void *b)
{
    double x = ((const crossed *)a)->tin, y = ((const crossed *)b)->tin;
    return x < y ? -1 : x > y;
}

/* Whether the ray meets the sphere; *tc: its closest approach to the centre. */
static bool ray_sphere(const double o[3], const double dir[3], const double c[3], double r, double *tc)
{
    double oc[3] = {c[0] - o[0], c[1] - o[1], c[2] - o[2]};
    double t = oc[0] * dir[0] + oc[1] * dir[1] + oc[2] * dir[2];
    double d2 = oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2] - t * t;
    *tc = t;
    return t > -r && d2 < r * r;
}

/* Over rays every `stride` pixels: kernels each ray crosses (exact ray-sphere tests), leaves it
 * crosses and the list entries in them (what the shader walks), for the tree built at
 * `leaf` (the renderer's own build rules: insitu__octree_build with the preset's depth). */
static void ray_census(const sph_data *d, const insitu__view *view, int leaf, int max_depth, int stride)
{
    insitu__octree *t = NULL;
    insitu__msg m = {{0}};
    if (insitu__octree_build(&d->ps, leaf, max_depth, &t, &m) != INSITU_OK) {
        fprintf(stderr, "study: octree build: %s\n", m.text);
        return;
    }
    leafset ls = {0};
    insitu__octree_root(t, ls.root, &ls.size);
    insitu__octree_for_each_leaf(t, collect_leaf, &ls);
    uint32_t *stamp = calloc(d->ps.count, sizeof *stamp);
    crossed *cr = malloc(ls.n * sizeof *cr);
    double *tcs = malloc((d->ps.count + 64) * sizeof *tcs);
    double rays = 0, hit_rays = 0, kernels = 0, leaves = 0, entries = 0, hits_in_lists = 0, kmax = 0;
    double walks = 0, reads = 0;
    uint32_t ray_id = 0;
    for (int y = stride / 2; y < view->height; y += stride)
        for (int x = stride / 2; x < view->width; x += stride) {
            double o[3], dir[3], inv[3];
            memcpy(o, view->eye, sizeof o);
            insitu__view_ray(view, x + 0.5, y + 0.5, dir);
            for (int k = 0; k < 3; ++k)
                inv[k] = 1.0 / dir[k];
            ++ray_id;
            double kc = 0, ec = 0, hl = 0;
            size_t nc = 0;
            for (size_t b = 0; b < ls.n; ++b) {
                const leafbox *lb = &ls.v[b];
                double tin, tout;
                if (!ray_box(o, inv, lb->lo, lb->hi, &tin, &tout))
                    continue;
                cr[nc++] = (crossed){tin, tout, b};
                ec += (double)lb->count;
                for (size_t e = 0; e < lb->count; ++e) {
                    uint32_t p = lb->idx[e];
                    double tc;
                    if (!ray_sphere(o, dir, d->ps.pos + 3 * (size_t)p, d->ps.radius[p], &tc))
                        continue;
                    hl += 1;
                    if (stamp[p] != ray_id) {
                        stamp[p] = ray_id;
                        kc += 1;
                    }
                }
            }
            rays += 1;
            if (kc == 0)
                continue;
            /* The shader's chunked walk (shaders/raycast_frag.glsl, walk()), emulated: from t,
             * read the leaves in ray order whole, keeping the hits whose closest approach lies in
             * the leaf and after t, until more than LOCAL_MAX (32) are kept; the next walk starts
             * at the 33rd and reads that leaf again. The walks counted are those overflow cuts;
             * the shader also ends a walk every CHUNK_LEAVES leaves, at a leaf's end, which reads
             * nothing twice. Early termination is left out. */
            qsort(cr, nc, sizeof *cr, cmp_crossed);
            double t = 0;
            size_t first = 0;
            for (;;) {
                walks += 1;
                size_t nt = 0;
                while (first < nc && cr[first].tout <= t)
                    first++;
                bool over = false;
                for (size_t c = first; c < nc && !over; ++c) {
                    const leafbox *lb = &ls.v[cr[c].leaf];
                    reads += (double)lb->count;
                    double lo = fmax(t, cr[c].tin);
                    for (size_t e = 0; e < lb->count; ++e) {
                        uint32_t p = lb->idx[e];
                        double tc;
                        if (ray_sphere(o, dir, d->ps.pos + 3 * (size_t)p, d->ps.radius[p], &tc) && tc >= lo &&
                            tc < cr[c].tout)
                            tcs[nt++] = tc;
                    }
                    over = nt > 32;
                }
                if (!over)
                    break;
                qsort(tcs, nt, sizeof *tcs, cmp_double);
                t = tcs[32];
            }
            hit_rays += 1;
            kernels += kc;
            leaves += (double)nc;
            entries += ec;
            hits_in_lists += hl;
            kmax = fmax(kmax, kc);
        }
    free(cr);
    free(tcs);
    insitu__octree_stats st;
    insitu__octree_get_stats(t, &st);
    fprintf(stderr,
            "study: rays (every %d pixels) at leaf %d: %.0f rays, %.0f meet a kernel; per such ray: %.1f kernels "
            "crossed (max %.0f), %.1f leaves crossed, %.1f list entries in them (%.2f a kernel crossed), each "
            "crossed kernel listed in %.2f of the crossed leaves; the shader's walk emulated: %.1f walks a ray (cut by overflow), "
            "%.1f entries read (%.2f a kernel crossed); tree: %zu leaves, depth %d, largest leaf %zu, %.2f entries "
            "a particle\n",
            stride, leaf, rays, hit_rays, kernels / fmax(hit_rays, 1), kmax, leaves / fmax(hit_rays, 1),
            entries / fmax(hit_rays, 1), entries / fmax(kernels, 1), hits_in_lists / fmax(kernels, 1),
            walks / fmax(hit_rays, 1), reads / fmax(hit_rays, 1), reads / fmax(kernels, 1), st.leaves, st.depth, st.max_leaf_count,
            (double)st.point_entries / (double)d->ps.count);
    printf("study_rays,%s,%zu,%d,%d,%.1f,%.0f,%.1f,%.1f,%.3f,%.3f,%.1f,%.1f,%.3f,%zu,%d,%zu,%.3f\n", d->scene,
           d->ps.count, d->neighbours, leaf, kernels / fmax(hit_rays, 1), kmax, leaves / fmax(hit_rays, 1),
           entries / fmax(hit_rays, 1), entries / fmax(kernels, 1), hits_in_lists / fmax(kernels, 1),
           walks / fmax(hit_rays, 1), reads / fmax(hit_rays, 1), reads / fmax(kernels, 1), st.leaves,
           st.depth, st.max_leaf_count, (double)st.point_entries / (double)d->ps.count);
    free(stamp);
    free(ls.v);
    insitu__octree_free(&t);
}

static int sph_study(const bench_args *a, insitu__renderer **renp, const sph_data *d, const insitu__view *view,
                     const float *ref, float *img)
{
    const char *modes[3] = {"exact", "project", "sample"};
    insitu__render_settings rs;
    memset(&rs, 0, sizeof rs);
    insitu__render_preset(INSITU__QUALITY_BALANCED, &rs);
    size_t px = (size_t)view->width * view->height;
    fprintf(stderr, "study: %s, %zu particles, neighbours %d, %dx%d, balanced (point mode %s, leaf_threshold %d "
                    "(0 = auto), max_depth %d, termination %g)\n", d->scene, d->ps.count, d->neighbours, view->width,
            view->height, modes[rs.point_mode], rs.leaf_threshold, rs.max_depth, rs.termination);
    printf("study_render,scene,particles,neighbours,mode,leaf_threshold,ms_median,build_ms,passes,samples_per_pixel,"
           "leaves,depth,max_leaf,entries_per_particle,particle_gpu_bytes,rmse\n");
    int auto_leaf = 0;
    for (int pass = 0; pass < 2; ++pass)
        for (int v = 0; v < (pass ? 4 : 3); ++v) {
            insitu__render_settings r = rs;
            int leaf_set = 0;
            if (pass == 0)
                r.point_mode = (insitu__point_mode)v;
            else {
                leaf_set = 8 << v;
                r.leaf_threshold = leaf_set;
            }
            timed t;
            if (sph_time(renp, true, &d->ps, &r, view, a->frames, img, ref, "study", &t))
                return 1;
            insitu__octree_stats st;
            const insitu__octree *tr = insitu__renderer_octree(*renp);
            insitu__octree_get_stats(tr, &st);
            int leaf = insitu__octree_threshold(tr);
            if (pass == 0 && v == (int)rs.point_mode)
                auto_leaf = leaf;
            fprintf(stderr, "study: %-7s leaf %2d%s: %8.1f ms, build %6.1f ms, %d passes, %.1f steps a pixel, %zu leaves, "
                            "depth %d, largest leaf %zu, %.2f entries a particle, %.1f particle GPU bytes a particle, "
                            "RMSE %.3g\n", modes[r.point_mode], leaf, r.leaf_threshold ? "" : " (auto)", t.med,
                    t.build_ms, t.passes, t.samples, st.leaves, st.depth, st.max_leaf_count,
                    (double)st.point_entries / (double)d->ps.count,
                    (double)insitu__renderer_particle_bytes(*renp) / (double)d->ps.count, t.rmse);
            printf("study_render,%s,%zu,%d,%s,%d,%.2f,%.2f,%d,%.2f,%zu,%d,%zu,%.3f,%zu,%.6g\n", d->scene, d->ps.count,
                   d->neighbours, modes[r.point_mode], leaf, t.med, t.build_ms, t.passes, t.samples, st.leaves, st.depth,
                   st.max_leaf_count, (double)st.point_entries / (double)d->ps.count,
                   insitu__renderer_particle_bytes(*renp), t.rmse);
            fflush(stdout);
        }
    (void)px;
    printf("study_rays,scene,particles,neighbours,leaf_threshold,kernels_per_ray,max_kernels,leaves_per_ray,"
           "entries_per_ray,entries_per_kernel_crossed,listings_per_kernel_crossed,walks_per_ray,reads_per_ray,"
           "reads_per_kernel_crossed,leaves,depth,max_leaf,"
           "entries_per_particle\n");
    int stride = view->width >= 400 ? 8 : 4;
    int leaves[5] = {auto_leaf, 8, 16, 32, 64};
    for (int i = 0; i < 5; ++i)
        if (i == 0 || leaves[i] != auto_leaf)
            ray_census(d, view, leaves[i], rs.max_depth, stride);
    return 0;
}

/* --build-only: the balanced preset's build and upload alone (no reference, no draw), the
 * median of 3 on fresh renderers. */
static int sph_build_only(insitu__renderer **renp, const sph_data *d)
{
    insitu__render_settings rs;
    memset(&rs, 0, sizeof rs);
    insitu__render_preset(INSITU__QUALITY_BALANCED, &rs);
    double ms[3];
    insitu__msg m = {{0}};
    for (int i = 0; i < 3; ++i) {
        insitu__renderer_destroy(renp);
        if (insitu__renderer_create(renp, &m) != INSITU_OK) {
            fprintf(stderr, "insitu_bench: %s\n", m.text);
            return 1;
        }
        insitu__renderer_set_update_policy(*renp, INSITU__POLICY_REBUILD);
        double b0 = insitu__now_ms();
        if (insitu__renderer_set_particles(*renp, &d->ps, &rs, &m) != INSITU_OK) {
            fprintf(stderr, "insitu_bench: build-only: %s\n", m.text);
            return 1;
        }
        ms[i] = insitu__now_ms() - b0;
    }
    insitu__octree_stats st;
    const insitu__octree *t = insitu__renderer_octree(*renp);
    insitu__octree_get_stats(t, &st);
    double med = median(ms, 3);
    fprintf(stderr, "build only: %s %zu k%d balanced: build and upload %.1f ms (median of 3; min %.1f), leaf %d, %zu leaves, "
                    "depth %d, largest leaf %zu, %.2f entries a particle, %.1f GPU bytes a particle\n", d->scene,
            d->ps.count, d->neighbours, med, ms[0], insitu__octree_threshold(t), st.leaves, st.depth, st.max_leaf_count,
            (double)st.point_entries / (double)d->ps.count,
            (double)insitu__renderer_gpu_bytes(*renp) / (double)d->ps.count);
    printf("build_only,%s,%zu,%d,%.2f,%d,%zu,%d,%zu,%.3f,%zu\n", d->scene, d->ps.count, d->neighbours, med,
           insitu__octree_threshold(t), st.leaves, st.depth, st.max_leaf_count,
           (double)st.point_entries / (double)d->ps.count, insitu__renderer_gpu_bytes(*renp));
    fflush(stdout);
    return 0;
}

/* ------------------------------------------------------------------ the scene */

int bench_scene_sph(const bench_args *a)
{
    const bool quick = a->quick;
    const int frames = a->frames;
    int W = quick ? 160 : 830, H = quick ? 100 : 520;
    if (bench_option(a, "--width"))
        W = atoi(bench_option(a, "--width"));
    if (bench_option(a, "--height"))
        H = atoi(bench_option(a, "--height"));
    size_t counts[2] = {32768, 1000000};
    int ncounts = 2, neigh[2] = {32, 64}, nneigh = 2;
    if (quick) {
        counts[0] = 4096;
        ncounts = 1;
    }
    if (bench_option(a, "--particles")) {
        counts[0] = (size_t)atol(bench_option(a, "--particles"));
        ncounts = 1;
    }
    if (bench_option(a, "--neighbours")) {
        neigh[0] = atoi(bench_option(a, "--neighbours"));
        nneigh = 1;
    }
    const char *only_preset = bench_option(a, "--preset");
    double sigma = bench_option(a, "--sigma") ? atof(bench_option(a, "--sigma")) : 0;
    bool gadget = true, study = false, build_only = false, only_gadget = false;
    for (int i = 0; i < a->argc; ++i) {
        build_only = build_only || !strcmp(a->argv[i], "--build-only");
        only_gadget = only_gadget || !strcmp(a->argv[i], "--only-gadget");
        gadget = gadget && strcmp(a->argv[i], "--no-gadget");
        study = study || !strcmp(a->argv[i], "--study");
    }
    const char *gpath = bench_option(a, "--gadget");
#ifdef INSITU_BENCH_SPH_DATA
    if (!gpath)
        gpath = INSITU_BENCH_SPH_DATA "/gadget4_lcdm_gas/snapshot_002.hdf5";
#endif
    if (W < 1 || H < 1 || counts[0] < 2 || neigh[0] < 1) {
        fprintf(stderr, "insitu_bench: sph: bad --width, --height, --particles or --neighbours\n");
        return 2;
    }

    insitu__gl *gl = NULL;
    insitu__renderer *ren = NULL;
    insitu__msg m = {{0}};
    if (insitu__gl_open(-1, &gl, &m) != INSITU_OK || insitu__renderer_create(&ren, &m) != INSITU_OK) {
        fprintf(stderr, "insitu_bench: %s\n", m.text);
        return 1;
    }
    insitu__renderer_set_update_policy(ren, INSITU__POLICY_REBUILD);
    fprintf(stderr, "GL: %s (%s platform)\n", insitu__gl_renderer(gl), insitu__gl_platform(gl));
    FILE *csv = fopen(a->csv, "w");
    if (!csv) {
        fprintf(stderr, "insitu_bench: cannot write %s\n", a->csv);
        return 1;
    }
    fprintf(csv, "scene,particles,neighbours,width,height,preset,ms_median,ms_min,ms_max,build_ms,"
                 "entries_per_particle,gpu_bytes,rmse,max_abs_err\n");
    double t_run = insitu__now_ms();
    double *paper_ms = malloc(sizeof(double) * 2 * (size_t)frames);
    int npaper = 0;
    if (paper_yardstick(ren, quick, frames, paper_ms, &npaper))
        return 1;
    {
        double first[64];
        int nf = npaper < 64 ? npaper : 64;
        memcpy(first, paper_ms, sizeof(double) * (size_t)nf);
        fprintf(stderr, "paper scene balanced frame, before the rows: median %.1f ms of %d frames\n",
                median(first, (size_t)nf), nf);
    }
    /* the sph rows have no grid: a renderer of their own */
    insitu__renderer_destroy(&ren);
    if (insitu__renderer_create(&ren, &m) != INSITU_OK) {
        fprintf(stderr, "insitu_bench: %s\n", m.text);
        return 1;
    }
    insitu__renderer_set_update_policy(ren, INSITU__POLICY_REBUILD);

    insitu__camera cam;
    paper_camera(&cam, W, H);
    insitu__view view;
    insitu__camera_view(&cam, 0, &view);
    size_t px = (size_t)W * H;
    float *img = malloc(px * 4 * sizeof(float)), *ref = malloc(px * 4 * sizeof(float));
    const char *presets[2] = {"balanced", "high"};
    const insitu__quality pq[2] = {INSITU__QUALITY_BALANCED, INSITU__QUALITY_HIGH};
    typedef struct row {
        char scene[16];
        size_t n;
        int k, preset;
        timed t;
        double gpu_pp;
    } row;
    row rows[16];
    int nrows = 0, sets = ncounts * nneigh + 1, rc = 0;
    bool studied = !study;
    for (int ds = 0; ds < sets && !rc; ++ds) {
        sph_data d;
        if (only_gadget && ds < sets - 1)
            continue;
        if (ds == sets - 1) {
            if (!gadget)
                continue;
            if (!replay_have_hdf5()) {
                fprintf(stderr, "insitu_bench: sph: the readers were built without HDF5: gadget4 rows skipped\n");
                continue;
            }
            if (!gpath) {
                fprintf(stderr, "insitu_bench: sph: no data folder known (--gadget FILE): gadget4 rows skipped\n");
                continue;
            }
            if (sph_gadget(&d, gpath, sigma)) {
                rc = 1;
                break;
            }
        } else if (sph_generate(&d, counts[ds / nneigh], neigh[ds % nneigh], sigma)) {
            rc = 1;
            break;
        }
        if (build_only) {
            rc = sph_build_only(&ren, &d);
            sph_free(&d);
            continue;
        }
        double ref_s;
        if (sph_reference(a, &d, &view, ref, px, &ref_s)) {
            rc = 1;
            sph_free(&d);
            break;
        }
        double alpha = 0, full = 0;
        for (size_t i = 0; i < px; ++i) {
            alpha += ref[4 * i + 3];
            full += ref[4 * i + 3] > 0.99;
        }
        fprintf(stderr, "%s: sigma %.6g; reference: mean alpha %.3f, %.1f%% of pixels above alpha 0.99\n", d.scene,
                d.sigma, alpha / (double)px, 100.0 * full / (double)px);
        for (int p = 0; p < 2 && !rc; ++p) {
            if (only_preset && strcmp(only_preset, presets[p]))
                continue;
            insitu__render_settings rs;
            memset(&rs, 0, sizeof rs);
            insitu__render_preset(pq[p], &rs);
            char what[96];
            snprintf(what, sizeof what, "%s %zu k%d %s", d.scene, d.ps.count, d.neighbours, presets[p]);
            timed t;
            if (sph_time(&ren, true, &d.ps, &rs, &view, frames, img, ref, what, &t)) {
                rc = 1;
                break;
            }
            insitu__octree_stats st;
            insitu__octree_get_stats(insitu__renderer_octree(ren), &st);
            size_t gb = insitu__renderer_gpu_bytes(ren);
            double epp = (double)st.point_entries / (double)d.ps.count;
            fprintf(csv, "%s,%zu,%d,%d,%d,%s,%.2f,%.2f,%.2f,%.2f,%.3f,%zu,%.6g,%.6g\n", d.scene, d.ps.count,
                    d.neighbours, W, H, presets[p], t.med, t.mn, t.mx, t.build_ms, epp, gb, t.rmse, t.max_err);
            fflush(csv);
            fprintf(stderr, "%-7s %7zu k%-2d %-8s %9.1f ms, build %7.1f ms, leaf %d, %zu leaves, depth %d, %.2f entries "
                            "a particle, %.1f GPU bytes a particle, RMSE %.3g, max %.3g, %d passes, %.1f steps a pixel\n",
                    d.scene, d.ps.count, d.neighbours, presets[p], t.med, t.build_ms,
                    insitu__octree_threshold(insitu__renderer_octree(ren)), st.leaves, st.depth, epp,
                    (double)gb / (double)d.ps.count, t.rmse, t.max_err, t.passes, t.samples);
            if (nrows < 16) {
                row *r = &rows[nrows++];
                snprintf(r->scene, sizeof r->scene, "%s", d.scene);
                r->n = d.ps.count;
                r->k = d.neighbours;
                r->preset = p;
                r->t = t;
                r->gpu_pp = (double)gb / (double)d.ps.count;
            }
        }
        if (!rc && !studied) {
            studied = true;
            rc = sph_study(a, &ren, &d, &view, ref, img);
        }
        sph_free(&d);
    }
    if (!rc) {
        insitu__renderer_destroy(&ren);
        if (insitu__renderer_create(&ren, &m) != INSITU_OK) {
            fprintf(stderr, "insitu_bench: %s\n", m.text);
            rc = 1;
        } else
            rc = paper_yardstick(ren, quick, frames, paper_ms, &npaper);
    }
    if (!rc) {
        double pm = median(paper_ms, (size_t)npaper);
        fprintf(stderr, "\npaper scene balanced frame (%s): median %.1f ms of %d frames (before and after the rows)\n",
                quick ? "quick size, 208x130" : "830x520", pm, npaper);
        fprintf(stderr, "goals (issue 21, 2 cores): 32,768 kernels <= 2x the paper frame, 1,000,000 <= 8x, RMSE "
                        "<= 1e-3, GPU bytes a particle <= 64 (balanced), build of 1M <= 200 ms\n");
        for (int i = 0; i < nrows; ++i) {
            const row *r = &rows[i];
            double ratio = r->t.med / pm, goal = r->n >= 1000000 ? 8.0 : r->n == 32768 ? 2.0 : 0.0;
            if (quick || W != 830 || H != 520)
                goal = 0; /* the goals are for 830x520 against the full paper frame */
            fprintf(stderr, "%-7s %7zu k%-2d %-8s %9.1f ms = %7.2fx the paper frame%s%s; RMSE %.3g%s; %.1f GPU bytes a "
                            "particle%s; build %.1f ms%s\n",
                    r->scene, r->n, r->k, presets[r->preset], r->t.med, ratio,
                    goal > 0 ? (ratio <= goal ? " (goal met)" : " (goal missed)") : "",
                    goal > 0 ? (goal == 2.0 ? " [goal 2x]" : " [goal 8x]") : "", r->t.rmse,
                    r->t.rmse <= 1e-3 ? "" : " (above 1e-3)", r->gpu_pp,
                    r->preset == 0 ? (r->gpu_pp <= 64 ? "" : " (above 64)") : "", r->t.build_ms,
                    r->n >= 1000000 ? (r->t.build_ms <= 200 ? " (goal met)" : " (goal 200 ms missed)") : "");
        }
        fprintf(stderr, "whole run: %.1f s\n", (insitu__now_ms() - t_run) / 1e3);
    }
    fclose(csv);
    free(paper_ms);
    free(img);
    free(ref);
    insitu__renderer_destroy(&ren);
    insitu__gl_close(&gl);
    return rc;
}
#endif
