/* scene_soak.c -- insitu_bench --scene soak --steps N --csv FILE [--check]
 *
 * Many steps of a small grid + particles scene through the public API only, as a simulation
 * would drive it: every step due, a 16^3 float grid whose values change, particles that move
 * and whose count changes every step (from 0 to 600, the whole range within the first 100
 * steps, with a step of none now and then), handed over alternately as three arrays and as
 * one interleaved array, in float or double, with per-particle radii and a colour attribute.
 * Each frame is checked to exist and then deleted, so a long run needs no disk.
 *
 * CSV, one row every 100 steps (interface, keep it exactly):
 *   step,rss_kb,gl_objects
 * rss_kb: resident set size from /proc/self/statm; gl_objects: live GL objects the renderer
 * holds (insitu__renderer_gl_objects, counted where they are created and deleted).
 * --check (exit 1 on failure): RSS at the end at most 5% above RSS at step 100, GL objects at
 * the end not above those at step 100, and every step succeeded.
 * Scene option --no-rss-check: leave RSS out of --check (sanitizer builds, whose allocator
 * keeps freed memory in quarantine, so RSS grows without a leak; LeakSanitizer checks leaks).
 * Scene option --write background: [output] write = background, queue = 2; a frame is then
 * checked (and deleted) once the writer has it on disk, and after insitu_destroy every step's
 * frame must have been there.
 * Default 10000 steps. */
#include "bench.h"
#include "util.h"
#include "testing.h"

#include <unistd.h>

#define SOAK_GRID 16
#define SOAK_MAX_PARTICLES 600

static long rss_kb(void)
{
    FILE *f = fopen("/proc/self/statm", "r");
    if (!f)
        return -1;
    long size = 0, resident = 0;
    int n = fscanf(f, "%ld %ld", &size, &resident);
    fclose(f);
    if (n != 2)
        return -1;
    return resident * (sysconf(_SC_PAGESIZE) / 1024);
}

/* Particle count at step s: a sweep of period 37 over [0, max] plus jitter, none every 50th. */
static size_t particle_count(long s)
{
    if (s % 50 == 25)
        return 0;
    double phase = (double)(s % 37) / 37.0;
    double n = SOAK_MAX_PARTICLES * (0.5 - 0.5 * cos(2 * INSITU__PI * phase));
    n += 20.0 * (urand() - 0.5);
    if (n < 1)
        n = 1;
    if (n > SOAK_MAX_PARTICLES)
        n = SOAK_MAX_PARTICLES;
    return (size_t)n;
}

/* write = background: deletes the frames from `next` on that the writer has written (it
 * writes them in step order), up to step `last`; returns the first not there yet. */
static long take_frames(const char *out_dir, long next, long last)
{
    for (; next <= last; ++next) {
        char frame[4400];
        snprintf(frame, sizeof frame, "%s/soak_%06ld.exr", out_dir, next);
        if (unlink(frame) != 0)
            break;
    }
    return next;
}

int bench_scene_soak(const bench_args *a)
{
    long steps = a->steps > 0 ? a->steps : 10000;
    bool rss_check = true, background = false;
    for (int i = 0; i < a->argc; ++i) {
        if (!strcmp(a->argv[i], "--no-rss-check")) {
            rss_check = false;
        } else if (!strcmp(a->argv[i], "--write") && i + 1 < a->argc &&
                   (!strcmp(a->argv[i + 1], "background") || !strcmp(a->argv[i + 1], "foreground"))) {
            background = !strcmp(a->argv[++i], "background");
        } else {
            fprintf(stderr, "soak: unknown option '%s'\n", a->argv[i]);
            return 2;
        }
    }
    FILE *csv = fopen(a->csv, "w");
    if (!csv) {
        fprintf(stderr, "soak: cannot write %s\n", a->csv);
        return 1;
    }
    char out_dir[4200];
    snprintf(out_dir, sizeof out_dir, "%s.frames", a->csv);
    char text[8192];
    snprintf(text, sizeof text,
             "[output]\ndirectory = %s\npattern = soak_{step}.exr\nstep_digits = 6\nlayers = Z\n%s"
             "[camera main]\nposition = 0.5, 0.6, 2.6\nlook_at = 0.5, 0.5, 0.5\nwidth = 32\nheight = 24\n"
             "orbit = 3\n"
             "[grid]\nopacity = 0:0, 1:6\n"
             "[particles]\nsigma = 30\ncolor_by = temperature\n"
             "[render]\nquality = draft\n",
             out_dir, background ? "write = background\nqueue = 2\n" : "");
    insitu_desc d = {0};
    d.params_text = text;
    d.params_name = "soak.ini";
    insitu_context *ctx = NULL;
    if (insitu_create(&d, &ctx) != INSITU_OK) {
        fprintf(stderr, "soak: %s\n", insitu_last_error(NULL));
        fclose(csv);
        return 1;
    }
    float *field = malloc(sizeof(float) * SOAK_GRID * SOAK_GRID * SOAK_GRID);
    double *x = malloc(sizeof(double) * SOAK_MAX_PARTICLES * 3);
    double *y = x + SOAK_MAX_PARTICLES, *z = y + SOAK_MAX_PARTICLES;
    float *xyz = malloc(sizeof(float) * SOAK_MAX_PARTICLES * 4); /* stride of 4 floats */
    float *radius = malloc(sizeof(float) * SOAK_MAX_PARTICLES);
    double *temperature = malloc(sizeof(double) * SOAK_MAX_PARTICLES);
    if (!field || !x || !xyz || !radius || !temperature) {
        fprintf(stderr, "soak: out of memory\n");
        return 1;
    }
    bench_seed(8);
    fprintf(csv, "step,rss_kb,gl_objects\n");
    long rss100 = -1, gl100 = -1, rss_end = -1, gl_end = -1, failures = 0, next_frame = 1;
    double t0 = insitu__now_ms();
    for (long s = 1; s <= steps; ++s) {
        for (int k = 0; k < SOAK_GRID; ++k)
            for (int j = 0; j < SOAK_GRID; ++j)
                for (int i = 0; i < SOAK_GRID; ++i)
                    field[i + SOAK_GRID * (j + SOAK_GRID * k)] =
                        (float)(0.5 + 0.5 * sin(0.6 * i + 0.05 * (double)s) * cos(0.4 * j - 0.3 * k));
        insitu_grid g = {{SOAK_GRID, SOAK_GRID, SOAK_GRID},
                         {0.5 / SOAK_GRID, 0.5 / SOAK_GRID, 0.5 / SOAK_GRID},
                         {1.0 / SOAK_GRID, 1.0 / SOAK_GRID, 1.0 / SOAK_GRID},
                         INSITU_FLOAT32, field, "density"};
        size_t n = particle_count(s);
        bool interleaved = s % 2 == 0;
        for (size_t i = 0; i < n; ++i) {
            double t = 0.37 * (double)i + 0.02 * (double)s;
            double px = 0.5 + 0.35 * cos(t) * (0.6 + 0.4 * urand());
            double py = 0.5 + 0.35 * sin(1.3 * t);
            double pz = 0.5 + 0.3 * cos(0.7 * t + 0.1 * urand());
            if (interleaved) {
                xyz[4 * i] = (float)px;
                xyz[4 * i + 1] = (float)py;
                xyz[4 * i + 2] = (float)pz;
                xyz[4 * i + 3] = 0.0f;
            } else {
                x[i] = px;
                y[i] = py;
                z[i] = pz;
            }
            radius[i] = (float)(0.02 + 0.04 * urand());
            temperature[i] = 1e3 * (1.0 + urand());
        }
        insitu_attribute attr = {"temperature", INSITU_FLOAT64, temperature, 0};
        insitu_particles p;
        memset(&p, 0, sizeof p);
        p.count = n;
        if (interleaved) {
            p.position_dtype = INSITU_FLOAT32;
            p.xyz = xyz;
            p.stride = 4 * sizeof(float);
        } else {
            p.position_dtype = INSITU_FLOAT64;
            p.x = x;
            p.y = y;
            p.z = z;
        }
        p.radius_dtype = INSITU_FLOAT32;
        p.radius = radius;
        p.attribute_count = 1;
        p.attributes = &attr;
        insitu_result r = insitu_set_grid(ctx, &g);
        if (r == INSITU_OK)
            r = insitu_set_particles(ctx, &p);
        if (r == INSITU_OK)
            r = insitu_step(ctx, s, 0.01 * (double)s);
        insitu_step_stats st;
        if (r == INSITU_OK && (insitu_get_step_stats(ctx, &st) != INSITU_OK || st.frames_written != 1))
            r = INSITU_ERR_INTERNAL;
        if (r != INSITU_OK) {
            if (failures++ < 5)
                fprintf(stderr, "soak: step %ld: %s: %s\n", s, insitu_result_string(r), insitu_last_error(ctx));
        }
        char frame[4400];
        snprintf(frame, sizeof frame, "%s/soak_%06ld.exr", out_dir, s);
        if (background)
            next_frame = take_frames(out_dir, next_frame, s);
        else if (r == INSITU_OK && unlink(frame) != 0 && failures++ < 5)
            fprintf(stderr, "soak: step %ld: frame %s missing\n", s, frame);
        if (s % 100 == 0) {
            long rss = rss_kb();
            long glo = insitu__renderer_gl_objects(insitu__context_renderer(ctx));
            fprintf(csv, "%ld,%ld,%ld\n", s, rss, glo);
            fflush(csv);
            if (s == 100) {
                rss100 = rss;
                gl100 = glo;
            }
            rss_end = rss;
            gl_end = glo;
        }
    }
    double ms = insitu__now_ms() - t0;
    insitu_destroy(&ctx);
    if (background) {
        next_frame = take_frames(out_dir, next_frame, steps);
        if (next_frame <= steps) {
            fprintf(stderr, "soak: the background writer left frames %ld to %ld unwritten\n", next_frame, steps);
            failures += steps - next_frame + 1;
        }
    }
    rmdir(out_dir);
    free(field);
    free(x);
    free(xyz);
    free(radius);
    free(temperature);
    fclose(csv);
    printf("soak: %ld steps in %.1f s (%.2f ms/step), rss_kb at step 100: %ld, at the end: %ld (%+.2f%%), "
           "gl_objects at step 100: %ld, at the end: %ld, failed steps: %ld\n",
           steps, ms / 1000, ms / (double)steps, rss100, rss_end,
           rss100 > 0 ? 100.0 * (double)(rss_end - rss100) / (double)rss100 : 0.0, gl100, gl_end, failures);
    if (!a->check)
        return 0;
    bool ok = true;
    if (steps < 100 || rss100 <= 0) {
        fprintf(stderr, "soak --check: needs at least 100 steps\n");
        ok = false;
    } else {
        if (rss_check && (double)rss_end > 1.05 * (double)rss100) {
            fprintf(stderr, "soak --check: RSS grew from %ld kB (step 100) to %ld kB (step %ld), more than 5%%\n",
                    rss100, rss_end, steps);
            ok = false;
        }
        if (gl_end > gl100) {
            fprintf(stderr, "soak --check: GL objects grew from %ld (step 100) to %ld\n", gl100, gl_end);
            ok = false;
        }
    }
    if (failures) {
        fprintf(stderr, "soak --check: %ld failed steps\n", failures);
        ok = false;
    }
    return ok ? 0 : 1;
}
