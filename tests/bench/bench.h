/* bench.h -- what the scenes of insitu_bench share: arguments, a deterministic random
 * generator, the paper scene's field and particles, medians, peak memory.
 * Each scene lives in its own file, scene_NAME.c, with one entry point bench_scene_NAME. */
#ifndef INSITU_BENCH_H
#define INSITU_BENCH_H
#define _POSIX_C_SOURCE 200809L
#include "util.h"
#include "colormap.h"
#include "transfer.h"
#include "camera.h"
#include "scene.h"
#include "reference.h"

#include <math.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>

typedef struct bench_args {
    const char *scene; /* --scene NAME */
    const char *csv;   /* --csv FILE (required) */
    const char *plot;  /* --plot FILE.png, or NULL */
    bool quick;        /* --quick: a reduced run, under a minute */
    bool check;        /* --check: fail (exit 1) when the scene's own acceptance check fails */
    int frames;        /* --frames N (default 5): timed frames per case */
    long steps;        /* --steps N (default 0: the scene's own default) */
    int argc;          /* the arguments insitu_bench did not recognise, for the scene */
    char **argv;
} bench_args;

int bench_scene_paper(const bench_args *a);
int bench_scene_incremental(const bench_args *a);
int bench_scene_soak(const bench_args *a);
int bench_scene_farfield(const bench_args *a);
int bench_scene_tradeoff(const bench_args *a);
int bench_scene_host(const bench_args *a);
int bench_scene_sph(const bench_args *a);

static uint64_t rng_state = 0x9E3779B97F4A7C15ull;
static inline void bench_seed(uint64_t s)
{
    rng_state = s ? s : 0x9E3779B97F4A7C15ull;
}
static inline double urand(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return (double)(rng_state >> 11) / 9007199254740992.0;
}
static inline double nrand(void)
{
    double u = urand(), v = urand();
    return sqrt(-2.0 * log(u > 1e-300 ? u : 1e-300)) * cos(2 * INSITU__PI * v);
}

static inline int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

typedef struct scene {
    int grid_n;
    double *grid;
    insitu__grid_view gv;
    insitu__transfer tf;
    insitu__particle_set ps;
    insitu__camera cam;
} scene;

/* A smooth field with structure: a few large Gaussian over-densities, filaments from
 * low-frequency modes, a gentle gradient. Deterministic. */
static inline void make_grid(scene *s, int n)
{
    s->grid_n = n;
    size_t nn = (size_t)n * n * n;
    s->grid = malloc(nn * sizeof(double));
    double c[6][3], w[6];
    for (int i = 0; i < 6; ++i) {
        for (int a = 0; a < 3; ++a)
            c[i][a] = 0.2 + 0.6 * urand();
        w[i] = 0.01 + 0.03 * urand();
    }
    for (int k = 0; k < n; ++k)
        for (int j = 0; j < n; ++j)
            for (int i = 0; i < n; ++i) {
                double x = (i + 0.5) / n, y = (j + 0.5) / n, z = (k + 0.5) / n, v = 0.05;
                for (int b = 0; b < 6; ++b) {
                    double dx = x - c[b][0], dy = y - c[b][1], dz = z - c[b][2];
                    v += exp(-(dx * dx + dy * dy + dz * dz) / w[b]);
                }
                v += 0.25 * (1 + sin(9.0 * x + 2.0 * cos(7.0 * y)) * cos(8.0 * z + 1.5 * sin(6.0 * x)));
                s->grid[i + (size_t)n * (j + (size_t)n * k)] = v;
            }
    for (int a = 0; a < 3; ++a) {
        s->gv.dims[a] = n;
        s->gv.spacing[a] = 1.0 / n;
        s->gv.origin[a] = 0.5 / n;
    }
    s->gv.dtype = INSITU_FLOAT64;
    s->gv.values = s->grid;
    memset(&s->tf, 0, sizeof s->tf);
    insitu__msg m;
    if (insitu__colormap_load("cool-to-warm", "", &s->tf.cmap, &m) != INSITU_OK) {
        fprintf(stderr, "colormap: %s\n", m.text);
        exit(1);
    }
    s->tf.range[0] = 0.05;
    s->tf.range[1] = 1.6;
    s->tf.curve_count = 4;
    const double t[4] = {0.0, 0.3, 0.7, 1.0}, xi[4] = {0.0, 0.4, 2.5, 6.0};
    memcpy(s->tf.curve_t, t, sizeof t);
    memcpy(s->tf.curve_xi, xi, sizeof xi);
    s->tf.opacity_scale = 1.0;
}

/* Particles clustered in a few blobs, radii log-uniform in [0.004, 0.02] of the box. */
static inline void make_particles(scene *s, size_t n)
{
    insitu__particle_set *ps = &s->ps;
    memset(ps, 0, sizeof *ps);
    ps->count = n;
    ps->pos = malloc(3 * n * sizeof(double));
    ps->radius = malloc(n * sizeof(double));
    ps->sigma = malloc(n * sizeof(double));
    ps->rgb = malloc(3 * n * sizeof(double));
    ps->kappa = 4.0;
    double c[5][3], sd[5];
    for (int b = 0; b < 5; ++b) {
        for (int a = 0; a < 3; ++a)
            c[b][a] = 0.2 + 0.6 * urand();
        sd[b] = 0.04 + 0.08 * urand();
    }
    insitu__colormap cm;
    insitu__msg m;
    insitu__colormap_load("viridis", "", &cm, &m);
    for (size_t i = 0; i < n; ++i) {
        int b = (int)(urand() * 5) % 5;
        for (int a = 0; a < 3; ++a) {
            double x = c[b][a] + sd[b] * nrand();
            ps->pos[3 * i + a] = fmin(fmax(x, 0.0), 1.0);
        }
        ps->radius[i] = 0.004 * pow(5.0, urand());
        ps->sigma[i] = 60.0;
        double rgb[3];
        insitu__colormap_eval(&cm, (b + 0.5) / 5.0, rgb);
        for (int k = 0; k < 3; ++k)
            ps->rgb[3 * i + k] = insitu__srgb_to_linear(rgb[k]);
    }
    insitu__colormap_free(&cm);
}

static inline long peak_rss_kb(void)
{
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    return ru.ru_maxrss;
}

/* CPU time of the whole process (every thread: llvmpipe's too), ms. On a shared machine it
 * moves less than wall-clock time when other jobs compete for the cores. */
static inline double cpu_ms(void)
{
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    return (ru.ru_utime.tv_sec + ru.ru_stime.tv_sec) * 1e3 + (ru.ru_utime.tv_usec + ru.ru_stime.tv_usec) / 1e3;
}

/* Median of n values (sorts them). */
static inline double median(double *v, size_t n)
{
    qsort(v, n, sizeof *v, cmp_double);
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

/* The paper scene's camera: outside the unit box, looking at its centre. */
static inline void paper_camera(insitu__camera *cam, int w, int h)
{
    memset(cam, 0, sizeof *cam);
    strcpy(cam->name, "paper");
    const double pos[3] = {1.95, 1.35, 2.35}, at[3] = {0.5, 0.5, 0.5};
    memcpy(cam->position, pos, sizeof pos);
    memcpy(cam->look_at, at, sizeof at);
    cam->up[1] = 1;
    cam->fov_deg = 32;
    cam->width = w;
    cam->height = h;
}

/* The value of a scene option "--NAME VALUE" among the arguments insitu_bench left, or NULL. */
static inline const char *bench_option(const bench_args *a, const char *name)
{
    for (int i = 0; i + 1 < a->argc; ++i)
        if (!strcmp(a->argv[i], name))
            return a->argv[i + 1];
    return NULL;
}

/* FNV-1a over bytes, for the reference cache's key. */
static inline uint64_t bench_hash(uint64_t h, const void *p, size_t n)
{
    const unsigned char *b = p;
    for (size_t i = 0; i < n; ++i)
        h = (h ^ b[i]) * 1099511628211ull;
    return h;
}

/* The key of a reference image: the scene's name, the reference renderer's version
 * (INSITU__REFERENCE_VERSION), its tolerance, the image size, and a hash of everything the
 * image depends on: the grid's values and geometry, the transfer function, the particles and
 * the view. A cache under another key is never read. */
static inline void bench_ref_key(char *key, size_t cap, const char *scene, const insitu__ref_scene *rsc,
                                 const insitu__view *v)
{
    uint64_t h = 1469598103934665603ull;
    const insitu__grid_view *g = rsc->grid;
    if (g) {
        h = bench_hash(h, g->dims, sizeof g->dims);
        h = bench_hash(h, g->origin, sizeof g->origin);
        h = bench_hash(h, g->spacing, sizeof g->spacing);
        size_t cells = (size_t)g->dims[0] * (size_t)g->dims[1] * (size_t)g->dims[2];
        size_t es = g->dtype == INSITU_FLOAT64 ? 8 : g->dtype == INSITU_FLOAT32 ? 4 : 1;
        h = bench_hash(h, &g->dtype, sizeof g->dtype);
        h = bench_hash(h, g->values, cells * es);
    }
    const insitu__transfer *tf = rsc->grid_tf;
    if (tf) {
        h = bench_hash(h, &tf->cmap.count, sizeof tf->cmap.count);
        h = bench_hash(h, tf->cmap.x, (size_t)tf->cmap.count * sizeof(double));
        h = bench_hash(h, tf->cmap.rgb, (size_t)tf->cmap.count * 3 * sizeof(double));
        h = bench_hash(h, &tf->log_scale, sizeof tf->log_scale);
        h = bench_hash(h, tf->range, sizeof tf->range);
        h = bench_hash(h, &tf->curve_count, sizeof tf->curve_count);
        h = bench_hash(h, tf->curve_t, (size_t)tf->curve_count * sizeof(double));
        h = bench_hash(h, tf->curve_xi, (size_t)tf->curve_count * sizeof(double));
        h = bench_hash(h, &tf->opacity_scale, sizeof tf->opacity_scale);
    }
    const insitu__particle_set *ps = rsc->particles;
    size_t np = ps ? ps->count : 0;
    if (np) {
        h = bench_hash(h, ps->pos, 3 * np * sizeof(double));
        h = bench_hash(h, ps->radius, np * sizeof(double));
        h = bench_hash(h, ps->sigma, np * sizeof(double));
        h = bench_hash(h, ps->rgb, 3 * np * sizeof(double));
        h = bench_hash(h, &ps->kappa, sizeof ps->kappa);
    }
    h = bench_hash(h, v->eye, sizeof v->eye);
    h = bench_hash(h, v->right, sizeof v->right);
    h = bench_hash(h, v->up, sizeof v->up);
    h = bench_hash(h, v->forward, sizeof v->forward);
    h = bench_hash(h, &v->tan_half_fov, sizeof v->tan_half_fov);
    snprintf(key, cap, "insitu_bench reference image: scene %s, reference version %d, tolerance %.17g, %dx%d, "
             "grid %lldx%lldx%lld, %zu particles, content hash %016llx\n", scene, INSITU__REFERENCE_VERSION,
             rsc->tolerance, v->width, v->height, g ? (long long)g->dims[0] : 0LL, g ? (long long)g->dims[1] : 0LL,
             g ? (long long)g->dims[2] : 0LL, np, (unsigned long long)h);
}

/* A cache of n floats (a reference image) after its key line: read only when the file's key
 * is `key` and it holds exactly n floats after it. */
static inline bool bench_read_floats(const char *path, const char *key, float *v, size_t n)
{
    FILE *f = fopen(path, "rb");
    if (!f)
        return false;
    char line[1024];
    bool ok = fgets(line, sizeof line, f) && !strcmp(line, key);
    if (!ok)
        fprintf(stderr, "reference cache %s: another scene, parameters or reference version (or an old cache): "
                        "rendering the reference again\n", path);
    ok = ok && fread(v, sizeof *v, n, f) == n && fgetc(f) == EOF;
    fclose(f);
    return ok;
}
static inline void bench_write_floats(const char *path, const char *key, const float *v, size_t n)
{
    FILE *f = fopen(path, "wb");
    if (!f)
        return;
    bool ok = fputs(key, f) >= 0 && fwrite(v, sizeof *v, n, f) == n;
    if (fclose(f) != 0 || !ok)
        remove(path);
}

/* The reference image of a view (RGBA, px pixels) of scene `name`: read from the cache
 * `--ref FILE` when its key (bench_ref_key) matches, else rendered and, with --ref, kept
 * there under that key. 0 or 1 (failed). */
static inline int bench_reference(const bench_args *a, const char *name, const insitu__ref_scene *rsc,
                                  const insitu__view *view, float *ref, size_t px)
{
    double t0 = insitu__now_ms();
    const char *cache = bench_option(a, "--ref");
    char key[1024];
    bench_ref_key(key, sizeof key, name, rsc, view);
    if (cache && bench_read_floats(cache, key, ref, 4 * px)) {
        fprintf(stderr, "reference image read from %s\n", cache);
        return 0;
    }
    insitu__msg m = {{0}};
    if (insitu__reference_render(rsc, view, 0, ref, NULL, NULL, &m) != INSITU_OK) {
        fprintf(stderr, "reference: %s\n", m.text);
        return 1;
    }
    if (cache)
        bench_write_floats(cache, key, ref, 4 * px);
    fprintf(stderr, "reference image: %.1f s\n", (insitu__now_ms() - t0) / 1e3);
    return 0;
}

/* Frees what make_grid and make_particles allocated. */
static inline void free_scene(scene *s)
{
    free(s->grid);
    free(s->ps.pos);
    free(s->ps.radius);
    free(s->ps.sigma);
    free(s->ps.rgb);
    insitu__colormap_free(&s->tf.cmap);
    memset(s, 0, sizeof *s);
}

#endif
