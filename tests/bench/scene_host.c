/* scene_host.c -- insitu_bench --scene host --csv FILE [--frames N] [--quick]
 *                 [--compute-ms MS] [--sizes WxH,...] [--compressions zip,piz]
 *
 * What a step costs the simulation it lives in, with [output] write = foreground and
 * background: a host loop that does MS milliseconds of its own work a step (default 100, a
 * busy loop: the writer thread then has a core of the two to itself only while the host's
 * other thread is idle, as on a machine that runs one rank a core), then hands a 64^3 grid
 * and 5000 particles to insitu and calls insitu_step, through the public API only. One
 * warm-up step, then --frames timed steps (default 5) a case.
 *
 * CSV, one row a case (interface, keep it exactly):
 *   mode,width,height,compression,step_ms,render_ms,write_ms,blocked_ms
 * medians over the timed steps: step_ms: one whole host step (its own work + insitu's calls);
 * render_ms: upload + render + readback (insitu_step_stats upload_ms + render_ms);
 * write_ms: encoding and writing a frame (foreground: the step's write_ms; background: the
 * writer thread's time a frame, its mean); blocked_ms: the time insitu's calls kept the host
 * (insitu_set_grid + insitu_set_particles + insitu_step). With write = background a step
 * blocks for its render and readback and the hand-over of the frame's buffers; the write's
 * time is gone from blocked_ms unless the writer falls `queue` frames behind. */
#include "bench.h"
#include "insitu.h"
#include "testing.h"

#include <unistd.h>

#define HOST_GRID 64
#define HOST_PARTICLES 5000

static void busy_ms(double ms)
{
    double t0 = insitu__now_ms();
    volatile double x = 0;
    while (insitu__now_ms() - t0 < ms)
        for (int i = 0; i < 1000; ++i)
            x += 1e-9 * i;
}

static int run_case(FILE *csv, bool bg, int w, int h, const char *comp, int frames, double compute_ms,
                    const scene *sc, const char *out_dir)
{
    char text[8192];
    snprintf(text, sizeof text,
             "[output]\ndirectory = %s\npattern = host_{camera}_{step}.exr\ncompression = %s\nwrite = %s\nqueue = 2\n"
             "[camera main]\nposition = 1.95, 1.35, 2.35\nlook_at = 0.5, 0.5, 0.5\nfov = 32\nwidth = %d\nheight = %d\n"
             "[grid]\ncolormap = cool-to-warm\nrange = 0.05, 1.6\nopacity = 0:0, 0.3:0.4, 0.7:2.5, 1:6\n"
             "[particles]\nsigma = 60\n[render]\nquality = draft\n",
             out_dir, comp, bg ? "background" : "foreground", w, h);
    insitu_desc d = {0};
    d.params_text = text;
    d.params_name = "host.ini";
    insitu_context *ctx = NULL;
    if (insitu_create(&d, &ctx) != INSITU_OK) {
        fprintf(stderr, "host: %s\n", insitu_last_error(NULL));
        return 1;
    }
    insitu_grid g = {{HOST_GRID, HOST_GRID, HOST_GRID},
                     {sc->gv.origin[0], sc->gv.origin[1], sc->gv.origin[2]},
                     {sc->gv.spacing[0], sc->gv.spacing[1], sc->gv.spacing[2]},
                     INSITU_FLOAT64, sc->grid, "density"};
    insitu_particles p;
    memset(&p, 0, sizeof p);
    p.count = sc->ps.count;
    p.position_dtype = INSITU_FLOAT64;
    p.xyz = sc->ps.pos;
    p.radius_dtype = INSITU_FLOAT64;
    p.radius = sc->ps.radius;
    double *step_ms = calloc((size_t)frames, sizeof(double)), *render_ms = calloc((size_t)frames, sizeof(double));
    double *write_ms = calloc((size_t)frames, sizeof(double)), *blocked_ms = calloc((size_t)frames, sizeof(double));
    int rc = 0;
    double wms0 = 0;
    long wf0 = 0;
    for (int s = 0; s <= frames && rc == 0; ++s) {
        if (s == 1 && bg) {
            insitu__context_writer_drain(ctx); /* the warm-up's frame out of the way */
            insitu__context_writer_totals(ctx, &wms0, &wf0);
        }
        double t0 = insitu__now_ms();
        busy_ms(compute_ms);
        double t1 = insitu__now_ms();
        insitu_result r = insitu_set_grid(ctx, &g);
        if (r == INSITU_OK)
            r = insitu_set_particles(ctx, &p);
        if (r == INSITU_OK)
            r = insitu_step(ctx, s, 0.1 * s);
        double t2 = insitu__now_ms();
        insitu_step_stats st;
        insitu_get_step_stats(ctx, &st);
        if (r != INSITU_OK || st.frames_written != 1) {
            fprintf(stderr, "host: step %d: %s: %s\n", s, insitu_result_string(r), insitu_last_error(ctx));
            rc = 1;
        }
        if (s > 0) {
            step_ms[s - 1] = t2 - t0;
            blocked_ms[s - 1] = t2 - t1;
            render_ms[s - 1] = st.upload_ms + st.render_ms;
            write_ms[s - 1] = st.write_ms;
        }
    }
    if (bg) {
        insitu__context_writer_drain(ctx);
        double wms = 0;
        long wf = 0;
        insitu__context_writer_totals(ctx, &wms, &wf);
        double mean = wf > wf0 ? (wms - wms0) / (double)(wf - wf0) : 0;
        for (int i = 0; i < frames; ++i)
            write_ms[i] = mean;
    }
    insitu_destroy(&ctx);
    if (rc == 0) {
        double sm = median(step_ms, (size_t)frames), rm = median(render_ms, (size_t)frames);
        double wm = median(write_ms, (size_t)frames), bm = median(blocked_ms, (size_t)frames);
        fprintf(csv, "%s,%d,%d,%s,%.2f,%.2f,%.2f,%.2f\n", bg ? "background" : "foreground", w, h, comp, sm, rm, wm,
                bm);
        fflush(csv);
        printf("host: %-10s %4dx%-4d %-4s step %8.2f ms, render %7.2f ms, write %7.2f ms, blocked %7.2f ms\n",
               bg ? "background" : "foreground", w, h, comp, sm, rm, wm, bm);
    }
    free(step_ms);
    free(render_ms);
    free(write_ms);
    free(blocked_ms);
    return rc;
}

int bench_scene_host(const bench_args *a)
{
    int frames = a->frames;
    double compute_ms = 100;
    const char *sizes = a->quick ? "320x200" : "1920x1080,830x520";
    const char *comps = a->quick ? "zip" : "zip,piz";
    for (int i = 0; i < a->argc; ++i) {
        if (i + 1 < a->argc && !strcmp(a->argv[i], "--compute-ms"))
            compute_ms = atof(a->argv[++i]);
        else if (i + 1 < a->argc && !strcmp(a->argv[i], "--sizes"))
            sizes = a->argv[++i];
        else if (i + 1 < a->argc && !strcmp(a->argv[i], "--compressions"))
            comps = a->argv[++i];
        else {
            fprintf(stderr, "host: unknown option '%s'\n", a->argv[i]);
            return 2;
        }
    }
    FILE *csv = fopen(a->csv, "w");
    if (!csv) {
        fprintf(stderr, "host: cannot write %s\n", a->csv);
        return 1;
    }
    fprintf(csv, "mode,width,height,compression,step_ms,render_ms,write_ms,blocked_ms\n");
    char out_dir[4200];
    snprintf(out_dir, sizeof out_dir, "%s.frames", a->csv);
    scene sc;
    bench_seed(26);
    make_grid(&sc, HOST_GRID);
    make_particles(&sc, HOST_PARTICLES);
    int rc = 0;
    char sbuf[256], cbuf[128];
    snprintf(sbuf, sizeof sbuf, "%s", sizes);
    char *s1 = NULL;
    for (char *sz = strtok_r(sbuf, ",", &s1); sz && rc == 0; sz = strtok_r(NULL, ",", &s1)) {
        int w = 0, h = 0;
        if (sscanf(sz, "%dx%d", &w, &h) != 2 || w < 1 || h < 1) {
            fprintf(stderr, "host: --sizes: expected WxH, got '%s'\n", sz);
            rc = 2;
            break;
        }
        snprintf(cbuf, sizeof cbuf, "%s", comps);
        char *s2 = NULL;
        for (char *c = strtok_r(cbuf, ",", &s2); c && rc == 0; c = strtok_r(NULL, ",", &s2))
            for (int bg = 0; bg < 2 && rc == 0; ++bg)
                rc = run_case(csv, bg, w, h, c, frames, compute_ms, &sc, out_dir);
    }
    /* the frames are not kept: every case writes the same names, removed here */
    for (int st = 0; st <= frames; ++st) {
        char f[4400];
        snprintf(f, sizeof f, "%s/host_main_%06d.exr", out_dir, st);
        unlink(f);
    }
    rmdir(out_dir);
    free_scene(&sc);
    fclose(csv);
    return rc;
}
