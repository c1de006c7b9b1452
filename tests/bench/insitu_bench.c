/* insitu_bench -- measured speed against measured accuracy. A program, not a test: CTest runs
 * it only in --quick form to keep it building and running.
 *
 *   insitu_bench --scene paper --csv FILE [--quick] [--frames N]
 *
 * paper: the paper's scene (Kaehler et al. Sec. 4): 830x520 pixels, a 256^3 grid and
 * 150,000 particles clustered in a few blobs with radii log-uniform in [0.004, 0.02] of the
 * box, a camera outside the box. One CSV row per particle mode and quality preset:
 *   scene,mode,preset,width,height,grid_n,particles,ms_median,ms_min,ms_max,build_ms,gpu_bytes,rmse,max_abs_err
 * ms_* over the frames after one warm-up frame; rmse and max_abs_err of RGBA against the
 * double-precision reference renderer (computed once per run). */
#define _POSIX_C_SOURCE 200809L
#include "internal.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>

static uint64_t rng_state = 0x9E3779B97F4A7C15ull;
static double urand(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return (double)(rng_state >> 11) / 9007199254740992.0;
}
static double nrand(void)
{
    double u = urand(), v = urand();
    return sqrt(-2.0 * log(u > 1e-300 ? u : 1e-300)) * cos(2 * INSITU__PI * v);
}

static int cmp_double(const void *a, const void *b)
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
static void make_grid(scene *s, int n)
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
static void make_particles(scene *s, size_t n)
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

static long peak_rss_kb(void)
{
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    return ru.ru_maxrss;
}

static int bench_paper(const char *csv_path, bool quick, int frames)
{
    scene s;
    memset(&s, 0, sizeof s);
    int W = quick ? 208 : 830, H = quick ? 130 : 520;
    make_grid(&s, quick ? 64 : 256);
    make_particles(&s, quick ? 15000 : 150000);
    memset(&s.cam, 0, sizeof s.cam);
    strcpy(s.cam.name, "paper");
    double pos[3] = {1.95, 1.35, 2.35}, at[3] = {0.5, 0.5, 0.5};
    memcpy(s.cam.position, pos, sizeof pos);
    memcpy(s.cam.look_at, at, sizeof at);
    s.cam.up[1] = 1;
    s.cam.fov_deg = 32;
    s.cam.width = W;
    s.cam.height = H;
    insitu__view view;
    insitu__camera_view(&s.cam, 0, &view);

    insitu__gl *gl = NULL;
    insitu__renderer *ren = NULL;
    insitu__msg m = {{0}};
    if (insitu__gl_open(-1, &gl, &m) != INSITU_OK || insitu__renderer_create(&ren, &m) != INSITU_OK) {
        fprintf(stderr, "insitu_bench: %s\n", m.text);
        return 1;
    }
    fprintf(stderr, "GL: %s (%s platform)\n", insitu__gl_renderer(gl), insitu__gl_platform(gl));
    size_t px = (size_t)W * H;
    float *img = malloc(px * 4 * sizeof(float)), *ref = malloc(px * 4 * sizeof(float));
    double t0 = insitu__now_ms();
    insitu__ref_scene rsc = {&s.gv, &s.tf, &s.ps, 1e-5};
    if (insitu__reference_render(&rsc, &view, 0, ref, NULL, NULL, &m) != INSITU_OK) {
        fprintf(stderr, "reference: %s\n", m.text);
        return 1;
    }
    fprintf(stderr, "reference image: %.1f s\n", (insitu__now_ms() - t0) / 1e3);
    if (insitu__renderer_set_grid(ren, &s.gv, &s.tf, NULL, &m) != INSITU_OK) {
        fprintf(stderr, "grid: %s\n", m.text);
        return 1;
    }
    FILE *csv = fopen(csv_path, "w");
    if (!csv) {
        fprintf(stderr, "insitu_bench: cannot write %s\n", csv_path);
        return 1;
    }
    fprintf(csv, "scene,mode,preset,width,height,grid_n,particles,ms_median,ms_min,ms_max,build_ms,gpu_bytes,rmse,max_abs_err\n");
    const char *modes[3] = {"exact", "project", "sample"};
    const char *presets[3] = {"draft", "balanced", "high"};
    double *ms = malloc(sizeof(double) * (size_t)frames);
    for (int p = 0; p < 3; ++p)
        for (int mo = 0; mo < 3; ++mo) {
            insitu__render_settings rs;
            memset(&rs, 0, sizeof rs);
            insitu__render_preset((insitu__quality)p, &rs);
            rs.point_mode = (insitu__point_mode)mo;
            double b0 = insitu__now_ms();
            if (insitu__renderer_set_particles(ren, &s.ps, &rs, &m) != INSITU_OK) {
                fprintf(stderr, "particles: %s\n", m.text);
                return 1;
            }
            double build_ms = insitu__now_ms() - b0;
            insitu__frame fr = {W, H, img, NULL, NULL, NULL};
            if (insitu__renderer_draw(ren, &view, &rs, 0, &fr, &m) != INSITU_OK) { /* warm-up */
                fprintf(stderr, "draw: %s\n", m.text);
                return 1;
            }
            for (int f = 0; f < frames; ++f) {
                double f0 = insitu__now_ms();
                insitu__renderer_draw(ren, &view, &rs, 0, &fr, &m);
                ms[f] = insitu__now_ms() - f0;
            }
            double se = 0, mx = 0;
            for (size_t i = 0; i < 4 * px; ++i) {
                double d = (double)img[i] - ref[i];
                se += d * d;
                mx = fmax(mx, fabs(d));
            }
            double mn = ms[0], mxs = ms[0];
            for (int f = 0; f < frames; ++f) {
                mn = fmin(mn, ms[f]);
                mxs = fmax(mxs, ms[f]);
            }
            qsort(ms, (size_t)frames, sizeof *ms, cmp_double);
            double med = frames % 2 ? ms[frames / 2] : 0.5 * (ms[frames / 2 - 1] + ms[frames / 2]);
            insitu__octree_stats st;
            insitu__octree_get_stats(insitu__renderer_octree(ren), &st);
            fprintf(csv, "paper,%s,%s,%d,%d,%d,%zu,%.2f,%.2f,%.2f,%.2f,%zu,%.6g,%.6g\n", modes[mo], presets[p], W, H,
                    s.grid_n, s.ps.count, med, mn, mxs, build_ms, insitu__renderer_gpu_bytes(ren), sqrt(se / (4.0 * px)),
                    mx);
            fflush(csv);
            fprintf(stderr, "%-7s %-8s %8.1f ms (%.2f frames/s), build %.1f ms, duplication %.2f, particle GPU bytes %.1f "
                            "per particle, RMSE %.3g\n",
                    modes[mo], presets[p], med, 1e3 / med, build_ms, (double)st.point_entries / (double)s.ps.count,
                    (double)insitu__renderer_particle_bytes(ren) / (double)s.ps.count, sqrt(se / (4.0 * px)));
        }
    fclose(csv);
    fprintf(stderr, "peak host memory: %.1f MB\n", peak_rss_kb() / 1024.0);
    free(ms);
    free(img);
    free(ref);
    insitu__renderer_destroy(&ren);
    insitu__gl_close(&gl);
    return 0;
}

static void usage(void)
{
    fprintf(stderr, "usage: insitu_bench --scene paper --csv FILE [--quick] [--frames N]\n");
}

int main(int argc, char **argv)
{
    const char *scene_name = NULL, *csv = NULL;
    bool quick = false;
    int frames = 5;
    for (int i = 1; i < argc; ++i) {
        if (!strcmp(argv[i], "--scene") && i + 1 < argc)
            scene_name = argv[++i];
        else if (!strcmp(argv[i], "--csv") && i + 1 < argc)
            csv = argv[++i];
        else if (!strcmp(argv[i], "--quick"))
            quick = true;
        else if (!strcmp(argv[i], "--frames") && i + 1 < argc)
            frames = atoi(argv[++i]);
        else {
            usage();
            return 2;
        }
    }
    if (!scene_name || !csv || frames < 1) {
        usage();
        return 2;
    }
    if (!strcmp(scene_name, "paper"))
        return bench_paper(csv, quick, frames);
    fprintf(stderr, "insitu_bench: unknown scene '%s' (scenes: paper)\n", scene_name);
    return 2;
}
