/* scene_tradeoff.c -- insitu_bench --scene tradeoff: speed against accuracy.
 *
 *   insitu_bench --scene tradeoff --csv FILE [--plot FILE.png] [--quick] [--frames N] [--check]
 *                [--cpu-time] [--scenes paper|enzo|both]
 *
 * Two scenes:
 *   paper  the paper scene of bench.h (smooth 3D field, particles in blobs), 256x160 pixels,
 *          a 128^3 grid and 40,000 particles (--quick: 80x50, 32^3, 3,000);
 *   enzo   ../shared/data/enzo_moving7: the root grid's Density (16^3, log scaled) and every
 *          dark-matter particle of the output (all grids, ~9.2k), radius = distance to the
 *          32nd nearest neighbour, sigma = 0.4 / radius; 256x160 (--quick: 80x50, every
 *          fourth particle). Read with HDF5 directly (a minimal reader: the replay example's
 *          reader was not on main yet). Skipped, with a line on stderr, when the build has no
 *          HDF5 or the data are missing.
 * Each knob is swept alone from the balanced preset (step 0.25..6 voxels, the three point
 * modes, sort on/off, termination 0.95/0.99/0.999, leaf threshold 4..64, filter; and
 * particle_step, which balanced's project mode ignores, in exact mode: `exact+particle_step=V`), and each preset gets its own row `preset=NAME` (`reference` is the CPU reference
 * renderer at its default tolerance, 1e-5). CSV, one row per setting:
 *   scene,setting,ms_median,samples_per_pixel,rmse,max_abs_err,psnr,particle_gpu_bytes
 * ms_median: median over --frames timed rounds (default 5, after a warm-up frame; each round
 * draws every setting once, so a shared machine's load falls on all alike); preset=reference:
 * one frame. A timed draw that fails fails the run. --cpu-time: the process's CPU
 * time (every thread: llvmpipe's workers, the reference's) instead of wall time; on a machine
 * shared with other jobs the wall times of one setting spread threefold, CPU times by ~15%
 * (on a GPU CPU time misses the GPU's work: use wall time there).
 * samples_per_pixel: mean ray-march steps per pixel (0 for the CPU reference, which does not
 * count them). rmse, max_abs_err over RGBA and psnr = 10 log10(1 / MSE) (200 when MSE = 0)
 * against the reference renderer at tolerance 1e-6 (--quick too), the ground truth of the
 * run. particle_gpu_bytes: the octree and point data on the GPU a particle (the third cost:
 * leaf_threshold trades it for time). Rows whose settings equal another's (a knob at its balanced value, preset=balanced)
 * are one point, never said to dominate each other.
 * --plot: RMSE against time per scene, log-log, the Pareto front drawn and the presets
 * marked (gnuplot). Dominance of each preset (another row both faster and more accurate) is
 * reported on stderr by the raw medians and beyond the run's timing noise (the spread of the
 * rows that repeat balanced's settings); --check: exit 1 on the latter. */
#include "bench.h"
#include "util.h"
#include "colormap.h"
#include "transfer.h"
#include "camera.h"
#include "params.h"
#include "scene.h"
#include "reference.h"
#include "gl/egl_context.h"
#include "gl/renderer.h"
#include "testing.h"

#include <errno.h>
#include <time.h>

#ifdef INSITU_BENCH_HDF5
#include <hdf5.h>
#endif

#define MAX_ROWS 64

typedef struct row {
    char setting[64];
    double ms, spp, rmse, max_abs, psnr;
    double bpp;                /* GPU bytes a particle (octree and point data) */
    bool preset;
    int same_as;               /* 1 + index of an earlier row with identical settings, or 0 */
} row;

typedef struct result {
    const char *scene;
    row rows[MAX_ROWS];
    int n;
} result;

/* ------------------------------------------------------------------ the Enzo scene */

#ifdef INSITU_BENCH_HDF5
static double *read_dataset(hid_t file, const char *path, size_t *n, hsize_t dims[3], int *rank)
{
    *n = 0;
    if (H5Lexists(file, path, H5P_DEFAULT) <= 0)
        return NULL;
    hid_t ds = H5Dopen2(file, path, H5P_DEFAULT);
    if (ds < 0)
        return NULL;
    hid_t sp = H5Dget_space(ds);
    hsize_t d[8] = {0};
    int r = H5Sget_simple_extent_dims(sp, d, NULL);
    size_t count = 1;
    for (int i = 0; i < r; ++i)
        count *= (size_t)d[i];
    double *v = malloc((count ? count : 1) * sizeof(double));
    if (v && H5Dread(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v) < 0) {
        free(v);
        v = NULL;
    }
    H5Sclose(sp);
    H5Dclose(ds);
    if (v) {
        *n = count;
        if (rank)
            *rank = r;
        if (dims)
            for (int i = 0; i < r && i < 3; ++i)
                dims[i] = d[i];
    }
    return v;
}

static int cmp_desc(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? 1 : x > y ? -1 : 0;
}

/* Distance to the k-th nearest neighbour of every point, with a uniform bucket grid. */
static void knn_radius(const double *pos, size_t n, int k, double *out)
{
    int g = (int)fmax(1.0, cbrt((double)n / 8.0));
    size_t cells = (size_t)g * g * g;
    size_t *start = calloc(cells + 1, sizeof(size_t)), *order = malloc(n * sizeof(size_t));
    int *cell = malloc(n * sizeof(int));
    for (size_t i = 0; i < n; ++i) {
        int c[3];
        for (int a = 0; a < 3; ++a)
            c[a] = (int)fmin(g - 1, fmax(0, floor(pos[3 * i + a] * g)));
        cell[i] = c[0] + g * (c[1] + g * c[2]);
        start[cell[i] + 1]++;
    }
    for (size_t c = 0; c < cells; ++c)
        start[c + 1] += start[c];
    size_t *fill = malloc(cells * sizeof(size_t));
    memcpy(fill, start, cells * sizeof(size_t));
    for (size_t i = 0; i < n; ++i)
        order[fill[cell[i]]++] = i;
    double *best = malloc((size_t)k * sizeof(double));
    for (size_t i = 0; i < n; ++i) {
        int ci[3] = {cell[i] % g, (cell[i] / g) % g, cell[i] / (g * g)};
        for (int ring = 1;; ++ring) {
            int found = 0;
            for (int q = 0; q < k; ++q)
                best[q] = INFINITY;
            for (int dz = -ring; dz <= ring; ++dz)
                for (int dy = -ring; dy <= ring; ++dy)
                    for (int dx = -ring; dx <= ring; ++dx) {
                        int x = ci[0] + dx, y = ci[1] + dy, z = ci[2] + dz;
                        if (x < 0 || y < 0 || z < 0 || x >= g || y >= g || z >= g)
                            continue;
                        size_t c = (size_t)x + (size_t)g * ((size_t)y + (size_t)g * (size_t)z);
                        for (size_t e = start[c]; e < start[c + 1]; ++e) {
                            size_t j = order[e];
                            if (j == i)
                                continue;
                            double d2 = 0;
                            for (int a = 0; a < 3; ++a)
                                d2 += (pos[3 * i + a] - pos[3 * j + a]) * (pos[3 * i + a] - pos[3 * j + a]);
                            found++;
                            if (d2 < best[0]) { /* best[] is a max-first list of the k smallest */
                                best[0] = d2;
                                qsort(best, (size_t)k, sizeof(double), cmp_desc);
                            }
                        }
                    }
            /* the k-th distance is final once it is inside the searched cube */
            double reach = (double)ring / g;
            if ((found >= k && best[0] <= reach * reach) || ring > g) {
                out[i] = sqrt(best[0]);
                break;
            }
        }
    }
    free(best);
    free(fill);
    free(cell);
    free(order);
    free(start);
}

static bool make_enzo(scene *s, bool quick, int W, int H)
{
    char path[4608];
    snprintf(path, sizeof path, "%s/enzo_moving7/moving7_0010.cpu0000", INSITU_DATA_DIR);
    H5Eset_auto2(H5E_DEFAULT, NULL, NULL);
    hid_t f = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
    if (f < 0) {
        fprintf(stderr, "tradeoff: cannot open %s: the enzo scene is skipped\n", path);
        return false;
    }
    size_t n = 0;
    hsize_t d[3] = {0, 0, 0};
    int rank = 0;
    double *rho = read_dataset(f, "/Grid00000001/Density", &n, d, &rank);
    if (!rho || rank != 3) {
        fprintf(stderr, "tradeoff: no 3D /Grid00000001/Density in %s\n", path);
        H5Fclose(f);
        free(rho);
        return false;
    }
    /* particles of every grid */
    size_t np = 0, cap = 0;
    double *pos = NULL;
    for (int gi = 1;; ++gi) {
        char grp[64], dx[96], dy[96], dz[96];
        snprintf(grp, sizeof grp, "/Grid%08d", gi);
        if (H5Lexists(f, grp, H5P_DEFAULT) <= 0)
            break;
        snprintf(dx, sizeof dx, "%s/particle_position_x", grp);
        snprintf(dy, sizeof dy, "%s/particle_position_y", grp);
        snprintf(dz, sizeof dz, "%s/particle_position_z", grp);
        size_t nx, ny, nz;
        double *x = read_dataset(f, dx, &nx, NULL, NULL), *y = read_dataset(f, dy, &ny, NULL, NULL),
               *z = read_dataset(f, dz, &nz, NULL, NULL);
        if (x && y && z && nx == ny && nx == nz) {
            if (np + nx > cap) {
                cap = 2 * (np + nx);
                pos = realloc(pos, 3 * cap * sizeof(double));
            }
            for (size_t i = 0; i < nx; ++i) {
                pos[3 * (np + i)] = x[i];
                pos[3 * (np + i) + 1] = y[i];
                pos[3 * (np + i) + 2] = z[i];
            }
            np += nx;
        }
        free(x);
        free(y);
        free(z);
    }
    H5Fclose(f);
    if (quick) { /* --quick: every fourth particle (radii then from the thinned set) */
        size_t k = 0;
        for (size_t i = 0; i < np; i += 4, ++k)
            memmove(&pos[3 * k], &pos[3 * i], 3 * sizeof(double));
        np = k;
    }
    /* HDF5 dims are [z][y][x], x fastest: the C array is already x fastest */
    s->grid_n = (int)d[2];
    s->grid = rho;
    s->gv.dims[0] = (int64_t)d[2];
    s->gv.dims[1] = (int64_t)d[1];
    s->gv.dims[2] = (int64_t)d[0];
    for (int a = 0; a < 3; ++a) {
        s->gv.spacing[a] = 1.0 / (double)s->gv.dims[a];
        s->gv.origin[a] = 0.5 * s->gv.spacing[a];
    }
    s->gv.dtype = INSITU_FLOAT64;
    s->gv.values = rho;
    memset(&s->tf, 0, sizeof s->tf);
    insitu__msg m;
    if (insitu__colormap_load("inferno", "", &s->tf.cmap, &m) != INSITU_OK) {
        fprintf(stderr, "colormap: %s\n", m.text);
        return false;
    }
    s->tf.log_scale = true;
    insitu__data_range(INSITU_FLOAT64, rho, n, 0, true, s->tf.range, NULL);
    s->tf.curve_count = 3;
    const double t[3] = {0.0, 0.5, 1.0}, xi[3] = {0.0, 0.6, 8.0};
    memcpy(s->tf.curve_t, t, sizeof t);
    memcpy(s->tf.curve_xi, xi, sizeof xi);
    s->tf.opacity_scale = 1.0;
    insitu__particle_set *ps = &s->ps;
    memset(ps, 0, sizeof *ps);
    ps->count = np;
    ps->pos = pos;
    ps->radius = malloc(np * sizeof(double));
    ps->sigma = malloc(np * sizeof(double));
    ps->rgb = malloc(3 * np * sizeof(double));
    ps->kappa = 4.0;
    knn_radius(pos, np, 32, ps->radius);
    double rmin = INFINITY, rmax = 0;
    for (size_t i = 0; i < np; ++i) {
        ps->sigma[i] = 0.4 / ps->radius[i];
        ps->rgb[3 * i] = 0.35;
        ps->rgb[3 * i + 1] = 0.75;
        ps->rgb[3 * i + 2] = 1.0;
        rmin = fmin(rmin, ps->radius[i]);
        rmax = fmax(rmax, ps->radius[i]);
    }
    fprintf(stderr, "enzo: root grid %lldx%lldx%lld, density [%.3g, %.3g] (log), %zu particles, radii (32nd "
                    "neighbour) %.3g .. %.3g\n",
            (long long)s->gv.dims[0], (long long)s->gv.dims[1], (long long)s->gv.dims[2], s->tf.range[0],
            s->tf.range[1], np, rmin, rmax);
    paper_camera(&s->cam, W, H);
    return true;
}
#endif

/* ------------------------------------------------------------------ measuring */

static void errors(const float *img, const float *ref, size_t n, row *r)
{
    double se = 0, mx = 0;
    for (size_t i = 0; i < n; ++i) {
        double d = (double)img[i] - ref[i];
        se += d * d;
        mx = fmax(mx, fabs(d));
    }
    double mse = se / (double)n;
    r->rmse = sqrt(mse);
    r->max_abs = mx;
    r->psnr = mse > 0 ? 10.0 * log10(1.0 / mse) : 200.0;
}

typedef struct knob {
    const char *name;
    void (*apply)(insitu__render_settings *rs, double v);
    double values[8];
    int count;
    const char *labels[8];
} knob;

static void k_step(insitu__render_settings *rs, double v) { rs->step_voxels = v; }
static void k_mode(insitu__render_settings *rs, double v) { rs->point_mode = (insitu__point_mode)(int)v; }
static void k_sort(insitu__render_settings *rs, double v) { rs->sort = v != 0; }
static void k_term(insitu__render_settings *rs, double v) { rs->termination = v; }
static void k_leaf(insitu__render_settings *rs, double v) { rs->leaf_threshold = (int)v; }
/* particle_step acts only where particles are integrated in steps (exact, sample): balanced's
 * project mode ignores it, so it is swept in exact mode, the mode high uses */
static void k_pstep(insitu__render_settings *rs, double v)
{
    rs->point_mode = INSITU__POINTS_EXACT;
    rs->particle_step = v;
}
static void k_filter(insitu__render_settings *rs, double v) { rs->exact_filter = v != 0; }

static const knob knobs[] = {
    {"step", k_step, {0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0}, 8, {0}},
    {"point_mode", k_mode, {0, 1, 2}, 3, {"exact", "project", "sample"}},
    {"sort", k_sort, {1, 0}, 2, {"on", "off"}},
    {"termination", k_term, {0.95, 0.99, 0.999}, 3, {0}},
    {"leaf_threshold", k_leaf, {4, 8, 16, 32, 64}, 5, {0}},
    {"exact+particle_step", k_pstep, {0.125, 0.25, 0.5}, 3, {0}},
    {"filter", k_filter, {0, 1}, 2, {"hardware", "exact"}},
};

static const char *const preset_names[4] = {"draft", "balanced", "high", "reference"};

/* One setting of the sweep. GL settings are timed in interleaved rounds (every setting one
 * frame per round, the median over the rounds), so that the load of a shared machine falls on
 * all of them alike; one renderer per leaf threshold holds its own octree. */
typedef struct setting {
    insitu__render_settings rs;
    int renderer;
} setting;

#define MAX_LEAF_RENDERERS 8

/* cpu_ms (bench.h): CPU time of the whole process, every llvmpipe thread's too. */

static int run_scene(const char *name, scene *s, int frames, bool cpu_time, FILE *csv, result *res)
{
    double (*clock_ms)(void) = cpu_time ? cpu_ms : insitu__now_ms;
    insitu__view view;
    insitu__camera_view(&s->cam, 0, &view);
    int W = view.width, H = view.height;
    size_t px = (size_t)W * H;
    float *img = malloc(px * 4 * sizeof(float)), *ref = malloc(px * 4 * sizeof(float));
    insitu__msg m = {{0}};
    res->scene = name;
    res->n = 0;
    /* the ground truth, at tolerance 1e-6 (the reference preset renders at its own, 1e-5, and
     * is measured against it like every other row, --quick too) */
    double truth_tol = 1e-6;
    double t0 = clock_ms();
    insitu__ref_scene truth = {&s->gv, &s->tf, &s->ps, truth_tol};
    if (insitu__reference_render(&truth, &view, 0, ref, NULL, NULL, &m) != INSITU_OK) {
        fprintf(stderr, "reference: %s\n", m.text);
        return 1;
    }
    double truth_ms = clock_ms() - t0;
    fprintf(stderr, "%s: %dx%d, grid %lldx%lldx%lld, %zu particles; ground truth (reference, tolerance %g) %.1f s\n",
            name, W, H, (long long)s->gv.dims[0], (long long)s->gv.dims[1], (long long)s->gv.dims[2], s->ps.count,
            truth_tol, truth_ms / 1e3);
    /* the settings: every knob alone from balanced, then the presets */
    static setting set[MAX_ROWS];
    int ns = 0;
    for (size_t k = 0; k < sizeof knobs / sizeof knobs[0]; ++k)
        for (int v = 0; v < knobs[k].count; ++v) {
            row *r = &res->rows[ns];
            memset(r, 0, sizeof *r);
            memset(&set[ns], 0, sizeof set[ns]);
            insitu__render_preset(INSITU__QUALITY_BALANCED, &set[ns].rs);
            knobs[k].apply(&set[ns].rs, knobs[k].values[v]);
            if (knobs[k].labels[v])
                snprintf(r->setting, sizeof r->setting, "%s=%s", knobs[k].name, knobs[k].labels[v]);
            else
                snprintf(r->setting, sizeof r->setting, "%s=%g", knobs[k].name, knobs[k].values[v]);
            ns++;
        }
    for (int p = 0; p < 4; ++p) {
        row *r = &res->rows[ns];
        memset(r, 0, sizeof *r);
        memset(&set[ns], 0, sizeof set[ns]);
        insitu__render_preset((insitu__quality)p, &set[ns].rs);
        r->preset = true;
        snprintf(r->setting, sizeof r->setting, "preset=%s", preset_names[p]);
        ns++;
    }
    res->n = ns;
    /* a renderer per leaf threshold */
    insitu__gl *gl = NULL;
    insitu__renderer *ren[MAX_LEAF_RENDERERS] = {0};
    int leaf_of[MAX_LEAF_RENDERERS], nren = 0;
    if (insitu__gl_open(-1, &gl, &m) != INSITU_OK) {
        fprintf(stderr, "insitu_bench: %s\n", m.text);
        return 1;
    }
    /* leaf_threshold = auto (the presets'): resolved to what a renderer picks for this
     * scene, so that a preset and the sweep row of the same threshold share a renderer and
     * count as one point */
    int picked = 0, picked_depth = -1;
    double picked_mem = -1;
    for (int i = 0; i < ns; ++i) {
        insitu__render_settings *rs = &set[i].rs;
        if (rs->leaf_threshold != 0 || (rs->quality == INSITU__QUALITY_REFERENCE && res->rows[i].preset))
            continue;
        if (rs->max_depth != picked_depth || rs->particle_memory != picked_mem) {
            insitu__renderer *probe = NULL;
            insitu__particle_update u;
            if (insitu__renderer_create(&probe, &m) != INSITU_OK ||
                insitu__renderer_set_particles(probe, &s->ps, rs, &m) != INSITU_OK) {
                fprintf(stderr, "renderer: %s\n", m.text);
                return 1;
            }
            insitu__renderer_last_update(probe, &u);
            insitu__renderer_destroy(&probe);
            picked = u.leaf_threshold;
            picked_depth = rs->max_depth;
            picked_mem = rs->particle_memory;
            fprintf(stderr, "%s: leaf_threshold auto picks %d (within %zu bytes)\n", name, picked,
                    u.memory_budget);
        }
        rs->leaf_threshold = picked;
    }
    for (int i = 0; i < ns; ++i) {
        if (set[i].rs.quality == INSITU__QUALITY_REFERENCE && res->rows[i].preset)
            continue;
        int k = 0;
        while (k < nren && leaf_of[k] != set[i].rs.leaf_threshold)
            k++;
        if (k == nren) {
            if (nren == MAX_LEAF_RENDERERS || insitu__renderer_create(&ren[k], &m) != INSITU_OK ||
                insitu__renderer_set_grid(ren[k], &s->gv, &s->tf, NULL, &m) != INSITU_OK ||
                insitu__renderer_set_particles(ren[k], &s->ps, &set[i].rs, &m) != INSITU_OK) {
                fprintf(stderr, "renderer: %s\n", m.text);
                return 1;
            }
            leaf_of[k] = set[i].rs.leaf_threshold;
            nren++;
        }
        set[i].renderer = k;
    }
    /* a warm-up frame each (compiles its program): the error is measured on it */
    for (int i = 0; i < ns; ++i) {
        row *r = &res->rows[i];
        if (r->preset && set[i].rs.quality == INSITU__QUALITY_REFERENCE)
            continue;
        insitu__frame fr = {W, H, img, NULL, NULL, NULL};
        if (insitu__renderer_draw(ren[set[i].renderer], &view, &set[i].rs, 0, &fr, &m) != INSITU_OK) {
            fprintf(stderr, "draw (%s): %s\n", r->setting, m.text);
            return 1;
        }
        r->spp = insitu__renderer_last_samples(ren[set[i].renderer]);
        r->bpp = s->ps.count ? (double)insitu__renderer_particle_bytes(ren[set[i].renderer]) / (double)s->ps.count : 0.0;
        errors(img, ref, px * 4, r);
    }
    /* timed rounds */
    if (frames > 64)
        frames = 64;
    static double ms[MAX_ROWS][64];
    for (int f = 0; f < frames; ++f)
        for (int i = 0; i < ns; ++i) {
            if (res->rows[i].preset && set[i].rs.quality == INSITU__QUALITY_REFERENCE)
                continue;
            insitu__frame fr = {W, H, img, NULL, NULL, NULL};
            double f0 = clock_ms();
            insitu_result dr = insitu__renderer_draw(ren[set[i].renderer], &view, &set[i].rs, 0, &fr, &m);
            ms[i][f] = clock_ms() - f0;
            if (dr != INSITU_OK) { /* a failed draw is no fast frame: the run fails */
                fprintf(stderr, "insitu_bench: tradeoff: timed draw (%s, round %d) failed: %s\n",
                        res->rows[i].setting, f, m.text);
                return 1;
            }
        }
    for (int i = 0; i < ns; ++i)
        if (!(res->rows[i].preset && set[i].rs.quality == INSITU__QUALITY_REFERENCE))
            res->rows[i].ms = median(ms[i], (size_t)frames);
    for (int k = 0; k < nren; ++k)
        insitu__renderer_destroy(&ren[k]);
    insitu__gl_close(&gl);
    /* the reference preset: the CPU renderer at its tolerance, one frame */
    for (int i = 0; i < ns; ++i) {
        row *r = &res->rows[i];
        if (!(r->preset && set[i].rs.quality == INSITU__QUALITY_REFERENCE))
            continue;
        insitu__ref_scene sc = {&s->gv, &s->tf, &s->ps, set[i].rs.reference_tolerance};
        double r0 = clock_ms();
        if (insitu__reference_render(&sc, &view, 0, img, NULL, NULL, &m) != INSITU_OK) {
            fprintf(stderr, "reference: %s\n", m.text);
            return 1;
        }
        r->ms = clock_ms() - r0;
        errors(img, ref, px * 4, r);
    }
    for (int i = 0; i < res->n; ++i) {
        row *r = &res->rows[i];
        /* the same settings as another row (a knob at its balanced value): one point */
        for (int j = 0; j < i; ++j)
            if (!memcmp(&set[i].rs, &set[j].rs, sizeof set[i].rs)) {
                res->rows[i].same_as = j + 1;
                break;
            }
        fprintf(csv, "%s,%s,%.3f,%.2f,%.6g,%.6g,%.3f,%.1f\n", name, r->setting, r->ms, r->spp, r->rmse, r->max_abs,
                r->psnr, r->bpp);
        fprintf(stderr, "  %-22s %9.2f ms  %7.1f samples/px  RMSE %.3g  max %.3g  PSNR %.1f dB  %.0f B/particle\n",
                r->setting, r->ms, r->spp, r->rmse, r->max_abs, r->psnr, r->bpp);
    }
    fflush(csv);
    free(img);
    free(ref);
    return 0;
}

/* A row is dominated when another is at least as fast and as accurate and better in one.
 * `margin`: the other must be faster by that fraction too (the timing noise; see noise()). */
static const row *dominated_by(const result *res, const row *r, double margin)
{
    for (int i = 0; i < res->n; ++i) {
        const row *o = &res->rows[i];
        if (o == r || o->same_as == (int)(r - res->rows) + 1 || r->same_as == i + 1 ||
            (o->same_as && o->same_as == r->same_as))
            continue; /* the same settings: the same point, whatever the timer said */
        if (o->ms <= r->ms * (1.0 - margin) && o->rmse <= r->rmse && (o->ms < r->ms || o->rmse < r->rmse))
            return o;
    }
    return NULL;
}

/* The timing noise of a run, measured: the rows with the balanced preset's very settings (a
 * knob at its balanced value) are timed separately; their spread (max - min) / min. */
static double noise(const result *res)
{
    double lo = INFINITY, hi = 0;
    int n = 0;
    for (int i = 0; i < res->n; ++i) {
        const row *r = &res->rows[i];
        int root = r->same_as ? r->same_as - 1 : i;
        bool balanced = !strcmp(res->rows[root].setting, "preset=balanced");
        for (int j = 0; j < res->n && !balanced; ++j)
            if (res->rows[j].same_as == root + 1 && !strcmp(res->rows[j].setting, "preset=balanced"))
                balanced = true;
        if (!balanced)
            continue;
        lo = fmin(lo, r->ms);
        hi = fmax(hi, r->ms);
        n++;
    }
    return n >= 2 ? (hi - lo) / lo : 0.0;
}

static int cmp_row_ms(const void *a, const void *b)
{
    const row *x = *(const row *const *)a, *y = *(const row *const *)b;
    return x->ms < y->ms ? -1 : x->ms > y->ms;
}

/* Data files and a gnuplot script next to the PNG (kept when gnuplot fails); gnuplot
 * renders it. */
static int plot(const char *png, const result *res, int nres, bool cpu_time)
{
    char dat[4200], gp[4200];
    snprintf(gp, sizeof gp, "%s.gp", png);
    FILE *g = fopen(gp, "w");
    if (!g) {
        fprintf(stderr, "tradeoff: cannot write %s: %s\n", gp, strerror(errno));
        return 1;
    }
    fprintf(g, "set terminal pngcairo size %d,520 font 'sans,10' noenhanced\nset output '%s'\n", 560 * nres, png);
    fprintf(g, "set multiplot layout 1,%d\nset logscale xy\nset grid\nset key bottom left\nset rmargin 7\n", nres);
    fprintf(g, "set xlabel '%s per frame (median)'\n", cpu_time ? "CPU ms" : "ms");
    fprintf(g, "set ylabel 'RMSE against the reference (RGBA; below 1e-7 drawn at 1e-7)'\n");
    for (int s = 0; s < nres; ++s) {
        const result *r = &res[s];
        snprintf(dat, sizeof dat, "%s.%s.dat", png, r->scene);
        FILE *d = fopen(dat, "w");
        if (!d) {
            fclose(g);
            return 1;
        }
        /* block 0: sweep rows; block 1: presets; block 2: the Pareto front (sorted by time) */
        for (int i = 0; i < r->n; ++i)
            if (!r->rows[i].preset)
                fprintf(d, "%g %g \"%s\"\n", r->rows[i].ms, fmax(r->rows[i].rmse, 1e-7), r->rows[i].setting);
        fprintf(d, "\n\n");
        for (int i = 0; i < r->n; ++i)
            if (r->rows[i].preset)
                fprintf(d, "%g %g \"%s\"\n", r->rows[i].ms, fmax(r->rows[i].rmse, 1e-7), r->rows[i].setting + 7);
        fprintf(d, "\n\n");
        const row *sorted[MAX_ROWS];
        for (int i = 0; i < r->n; ++i)
            sorted[i] = &r->rows[i];
        qsort(sorted, (size_t)r->n, sizeof sorted[0], cmp_row_ms);
        double best = INFINITY;
        for (int i = 0; i < r->n; ++i)
            if (sorted[i]->rmse < best) {
                best = sorted[i]->rmse;
                fprintf(d, "%g %g \"%s\"\n", sorted[i]->ms, fmax(best, 1e-7),
                        sorted[i]->preset ? "" : sorted[i]->setting);
            }
        fclose(d);
        fprintf(g, "set title '%s scene: error against time'\n", r->scene);
        fprintf(g,
                "plot '%s' index 0 using 1:2 with points pt 7 ps 0.8 lc rgb '#7f7f7f' title 'one knob from balanced', \\\n"
                "     '' index 2 using 1:2 with steps lw 2 lc rgb '#1f77b4' title 'Pareto front', \\\n"
                "     '' index 2 using 1:2:3 with labels font 'sans,8' offset 0.6,0.5 left tc rgb '#1f77b4' notitle, \\\n"
                "     '' index 1 using 1:2 with points pt 5 ps 1.6 lc rgb '#d62728' title 'presets', \\\n"
                "     '' index 1 using 1:2:3 with labels font 'sans,10' offset 0.8,-0.7 left tc rgb '#d62728' notitle\n",
                dat);
    }
    fprintf(g, "unset multiplot\n");
    fclose(g);
    char cmd[8600];
    snprintf(cmd, sizeof cmd, "gnuplot '%s'", gp);
    int rc = system(cmd);
    if (rc != 0) {
        fprintf(stderr, "tradeoff: gnuplot failed (%d) on %s\n", rc, gp);
        return 1;
    }
    /* the script and its data were only the means */
    remove(gp);
    for (int s = 0; s < nres; ++s) {
        snprintf(dat, sizeof dat, "%s.%s.dat", png, res[s].scene);
        remove(dat);
    }
    fprintf(stderr, "plot: %s\n", png);
    return 0;
}

int bench_scene_tradeoff(const bench_args *a)
{
    const bool quick = a->quick;
    bool cpu_time = false;
    for (int i = 0; i < a->argc; ++i) {
        if (!strcmp(a->argv[i], "--cpu-time")) {
            cpu_time = true;
        } else if (!strcmp(a->argv[i], "--scenes") && i + 1 < a->argc &&
                   (!strcmp(a->argv[i + 1], "paper") || !strcmp(a->argv[i + 1], "enzo") ||
                    !strcmp(a->argv[i + 1], "both"))) {
            ++i;
        } else {
            fprintf(stderr, "tradeoff: unknown option '%s' (scene options: --cpu-time, --scenes paper|enzo|both)\n",
                    a->argv[i]);
            return 2;
        }
    }
    const int W = quick ? 80 : 256, H = quick ? 50 : 160;
    FILE *csv = fopen(a->csv, "w");
    if (!csv) {
        fprintf(stderr, "insitu_bench: cannot write %s\n", a->csv);
        return 1;
    }
    fprintf(csv, "scene,setting,ms_median,samples_per_pixel,rmse,max_abs_err,psnr,particle_gpu_bytes\n");
    static result res[2];
    int nres = 0, rc = 0;
    const char *only = bench_option(a, "--scenes");   /* paper, enzo or (default) both */
    bool want_paper = !only || !strcmp(only, "paper") || !strcmp(only, "both");
    bool want_enzo = !only || !strcmp(only, "enzo") || !strcmp(only, "both");
    if (want_paper) {
        scene s;
        memset(&s, 0, sizeof s);
        bench_seed(0);
        make_grid(&s, quick ? 32 : 128);
        make_particles(&s, quick ? 3000 : 40000);
        paper_camera(&s.cam, W, H);
        rc = run_scene("paper", &s, a->frames, cpu_time, csv, &res[nres]);
        if (rc == 0)
            nres++;
        free(s.grid);
        free(s.ps.pos); free(s.ps.radius); free(s.ps.sigma); free(s.ps.rgb);
        insitu__colormap_free(&s.tf.cmap);
    }
#ifdef INSITU_BENCH_HDF5
    if (rc == 0 && want_enzo) {
        scene s;
        memset(&s, 0, sizeof s);
        if (make_enzo(&s, quick, W, H)) {
            rc = run_scene("enzo", &s, a->frames, cpu_time, csv, &res[nres]);
            if (rc == 0)
                nres++;
            free(s.grid);
            free(s.ps.pos); free(s.ps.radius); free(s.ps.sigma); free(s.ps.rgb);
            insitu__colormap_free(&s.tf.cmap);
        }
    }
#else
    fprintf(stderr, "tradeoff: built without HDF5: the enzo scene is skipped\n");
#endif
    fclose(csv);
    if (rc != 0)
        return rc;
    /* No preset may be dominated. Reported twice: by the raw medians, and beyond the run's
     * measured timing noise (the dominating row faster by more than the spread of the rows
     * that repeat balanced's settings); --check fails on the latter. */
    int dominated = 0;
    for (int s = 0; s < nres; ++s) {
        double nz = noise(&res[s]);
        fprintf(stderr, "%s: timing noise (spread of the rows repeating balanced's settings) %.1f%%\n", res[s].scene,
                100 * nz);
        for (int i = 0; i < res[s].n; ++i) {
            const row *r = &res[s].rows[i];
            if (!r->preset)
                continue;
            const row *o = dominated_by(&res[s], r, 0.0), *o2 = dominated_by(&res[s], r, nz);
            if (o2) {
                dominated++;
                o = o2;   /* name the row that dominates beyond the noise */
            }
            if (o)
                fprintf(stderr, "%s: %s (%.2f ms, RMSE %.3g, %.0f B/particle) is dominated by %s (%.2f ms, RMSE %.3g, "
                                "%.0f B/particle)%s%s\n",
                        res[s].scene, r->setting, r->ms, r->rmse, r->bpp, o->setting, o->ms, o->rmse, o->bpp,
                        o2 ? " beyond the timing noise" : ", within the timing noise",
                        o->bpp > r->bpp * 1.001 ? ", with more GPU memory" : "");
            else
                fprintf(stderr, "%s: %s is on the Pareto front\n", res[s].scene, r->setting);
        }
    }
    if (a->plot && plot(a->plot, res, nres, cpu_time) != 0)
        return 1;
    fprintf(stderr, "peak host memory: %.1f MB\n", peak_rss_kb() / 1024.0);
    return a->check && dominated ? 1 : 0;
}
