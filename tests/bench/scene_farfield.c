/* scene_farfield.c -- insitu_bench --scene farfield: the paper's hybrid two-pass mode
 * (Kaehler et al. Sec. 3.2 end, Fig. 6-7) on the paper scene (bench.h): far particles as
 * splats, near ones raycast, at several far-field distances, against the reference.
 *
 *   insitu_bench --scene farfield --csv FILE [--quick] [--frames N] [--check] [--plot FILE.png]
 *                [--width W] [--height H] [--grid N] [--particles N] [--ref FILE]
 *
 * Distances: d_near + f * diagonal for f = 0, 0.25, 0.5, 1, where d_near is the distance from
 * the camera to the nearest point of the data box [0,1]^3 and diagonal its diagonal; then
 * off (inf). So f = 0 makes every particle far (all splats, the left of the paper's Fig. 7),
 * f = 0.5 splats roughly the far half of the box (the paper's hybrid measurement), and f = 1
 * reaches past the farthest corner: no particle is far, no splat pass runs, and the image
 * equals the plain raycast's ("off", the right of Fig. 7). One CSV row per distance:
 *   distance,ms_median,rmse,max_abs_err,far_field_ms_median,splats
 * distance: the far_field_distance used (world units; "inf" for off); ms_median over the
 * timed frames after one warm-up: what a step costs in situ, where the camera or the
 * particles change every step: the classification of the particles into near and far, the
 * far-to-near sort, the near particles' octree, the splat pass, the raycast and the readback
 * (the cases are timed round robin, frame by frame, so that they share the load; each draw
 * follows one at another distance, so it classifies and builds afresh, which the bench checks
 * on every timed draw); far_field_ms_median: the classification, sort and near build's share
 * of it; splats: the far particles drawn as splats; rmse and max_abs_err of RGBA against the
 * double-precision reference renderer. The full octree of all particles is built once by the
 * upload (stderr gives its time); in situ it is updated or rebuilt every step too, whatever
 * the distance. A draw that fails fails the run.
 * Settings: the balanced preset (project mode, sorted). The five images side by side go to
 * --plot FILE.png (default: the CSV's name with .png), written by gnuplot from a raw RGB
 * file beside it (premultiplied colour over black, sRGB-encoded).
 * --check: fail unless (a) every case's error against the reference is within twice its
 * figure (for the default and the --quick sizes: the README's table and the quick scene's
 * measured figures), so a splat pass or near/far split that goes wrong fails where the paths
 * differ; (b) f = 0 draws every particle as a splat, f = 0.5 some but not all, f = 1 and off
 * none; (c) the f = 1 image equals the off image bit for bit (no splat code, the same program).
 * Full size: 830x520, 256^3 grid, 150,000 particles; --quick: 208x130, 64^3, 15,000. The
 * reference of the full scene at 830x520 takes long on a few cores: --width/--height (and
 * --grid/--particles) pick a smaller run. */
#include "bench.h"
#include "util.h"
#include "camera.h"
#include "params.h"
#include "reference.h"
#include "gl/egl_context.h"
#include "gl/renderer.h"
#include "testing.h"

#include <stdint.h>

/* The quick scene's errors against the reference (f = 0, 0.25, 0.5, 1, off), measured on
 * llvmpipe: `insitu_bench --scene farfield --quick --frames 2 --csv FILE`. */
#define QUICK_RMSE 0.0131, 0.0131, 0.0029, 0.00070, 0.00070
#define QUICK_MAX 0.466, 0.466, 0.114, 0.022, 0.022

static int to_byte(double c)
{
    c = c <= 0 ? 0 : c >= 1 ? 1 : c;
    c = c <= 0.0031308 ? 12.92 * c : 1.055 * pow(c, 1 / 2.4) - 0.055;
    return (int)lround(c * 255.0);
}

/* The five images side by side, labelled, as PNG through gnuplot. */
static int write_plot(const char *png, float *const *imgs, const char *const *labels, int n, int W, int H)
{
    char raw[4096], gp[4096];
    snprintf(raw, sizeof raw, "%s.rgb", png);
    snprintf(gp, sizeof gp, "%s.gp", png);
    FILE *f = fopen(raw, "wb");
    if (!f) {
        fprintf(stderr, "insitu_bench: cannot write %s\n", raw);
        return 1;
    }
    unsigned char *row = malloc((size_t)3 * W * n);
    for (int y = 0; y < H; ++y) {
        for (int k = 0; k < n; ++k)
            for (int x = 0; x < W; ++x)
                for (int c = 0; c < 3; ++c)
                    row[3 * ((size_t)k * W + x) + c] = (unsigned char)to_byte(imgs[k][4 * ((size_t)y * W + x) + c]);
        fwrite(row, 1, (size_t)3 * W * n, f);
    }
    free(row);
    if (fclose(f) != 0) {
        fprintf(stderr, "insitu_bench: cannot write %s\n", raw);
        return 1;
    }
    f = fopen(gp, "w");
    if (!f) {
        fprintf(stderr, "insitu_bench: cannot write %s\n", gp);
        return 1;
    }
    int top = 34;
    fprintf(f, "set terminal png truecolor small size %d,%d background '#000000'\n", W * n, H + top);
    fprintf(f, "set output '%s'\n", png);
    fprintf(f, "unset border; unset tics; unset key\n");
    fprintf(f, "set lmargin at screen 0; set rmargin at screen 1\n");
    fprintf(f, "set bmargin at screen 0; set tmargin at screen %.6f\n", (double)H / (H + top));
    fprintf(f, "set xrange [0:%d]; set yrange [0:%d]\n", W * n, H);
    for (int k = 0; k < n; ++k)
        fprintf(f, "set label %d \"%s\" at first %d, graph 1 offset 0,1.4 center textcolor rgb '#ffffff'\n", k + 1,
                labels[k], k * W + W / 2);
    fprintf(f, "plot '%s' binary array=(%d,%d) flipy format='%%uchar%%uchar%%uchar' with rgbimage\n", raw, W * n, H);
    fclose(f);
    char cmd[8400];
    snprintf(cmd, sizeof cmd, "gnuplot '%s'", gp);
    int rc = system(cmd);
    if (rc != 0) {
        fprintf(stderr, "insitu_bench: gnuplot failed (%d) on %s; the raw image is %s (%dx%d RGB)\n", rc, gp, raw,
                W * n, H);
        return 1;
    }
    fprintf(stderr, "images: %s\n", png);
    return 0;
}

int bench_scene_farfield(const bench_args *a)
{
    const bool quick = a->quick;
    int W = quick ? 208 : 830, H = quick ? 130 : 520, gn = quick ? 64 : 256;
    long np = quick ? 15000 : 150000;
    for (int i = 0; i < a->argc; ++i) {
        const char *o = a->argv[i];
        bool has = i + 1 < a->argc;
        if (!strcmp(o, "--width") && has)
            W = atoi(a->argv[++i]);
        else if (!strcmp(o, "--height") && has)
            H = atoi(a->argv[++i]);
        else if (!strcmp(o, "--grid") && has)
            gn = atoi(a->argv[++i]);
        else if (!strcmp(o, "--particles") && has)
            np = atol(a->argv[++i]);
        else if (!strcmp(o, "--ref") && has)
            ++i;   /* the reference cache: bench_reference reads it */
        else {
            fprintf(stderr, "insitu_bench: farfield: unknown option '%s' (scene options: --width W --height H --ref FILE "
                            "--grid N --particles N)\n", o);
            return 2;
        }
    }
    if (W < 1 || H < 1 || W > 16384 || H > 16384 || gn < 2 || gn > 2048 || np < 1) {
        fprintf(stderr, "insitu_bench: farfield: bad size (width %d, height %d, grid %d, particles %ld)\n", W, H, gn, np);
        return 2;
    }
    char png[4096];
    if (a->plot) {
        snprintf(png, sizeof png, "%s", a->plot);
    } else {
        snprintf(png, sizeof png, "%s", a->csv);
        char *dot = strrchr(png, '.'), *slash = strrchr(png, '/');
        if (dot && (!slash || dot > slash))
            *dot = 0;
        strncat(png, ".png", sizeof png - strlen(png) - 1);
    }
    scene s;
    memset(&s, 0, sizeof s);
    make_grid(&s, gn);
    make_particles(&s, (size_t)np);
    paper_camera(&s.cam, W, H);
    insitu__view view;
    insitu__camera_view(&s.cam, 0, &view);

    insitu__gl *gl = NULL;
    insitu__renderer *ren = NULL;
    insitu__msg m = {{0}};
    if (insitu__gl_open(-1, &gl, &m) != INSITU_OK || insitu__renderer_create(&ren, &m) != INSITU_OK) {
        fprintf(stderr, "insitu_bench: %s\n", m.text);
        return 1;
    }
    fprintf(stderr, "GL: %s (%s platform); %dx%d, %d^3 grid, %ld particles\n", insitu__gl_renderer(gl),
            insitu__gl_platform(gl), W, H, gn, np);
    size_t px = (size_t)W * H;
    enum { NCASE = 5 };
    float *ref = malloc(px * 4 * sizeof(float)), *imgs[NCASE];
    for (int k = 0; k < NCASE; ++k)
        imgs[k] = malloc(px * 4 * sizeof(float));
    insitu__ref_scene rsc = {&s.gv, &s.tf, &s.ps, 1e-5};
    if (bench_reference(a, "paper", &rsc, &view, ref, px) != 0) /* the paper scene's image: one cache for both */
        return 1;
    insitu__render_settings rs;
    memset(&rs, 0, sizeof rs);
    insitu__render_preset(INSITU__QUALITY_BALANCED, &rs);
    double u0 = insitu__now_ms();
    if (insitu__renderer_set_grid(ren, &s.gv, &s.tf, NULL, &m) != INSITU_OK ||
        (u0 = insitu__now_ms(), insitu__renderer_set_particles(ren, &s.ps, &rs, &m)) != INSITU_OK) {
        fprintf(stderr, "upload: %s\n", m.text);
        return 1;
    }
    fprintf(stderr, "particle upload (merge, full octree build, buffers): %.1f ms\n", insitu__now_ms() - u0);
    /* distances from the camera to the data box [0,1]^3: nearest point, and its diagonal */
    double dn2 = 0;
    for (int k = 0; k < 3; ++k) {
        double e = view.eye[k], q = e < 0 ? -e : e > 1 ? e - 1 : 0;
        dn2 += q * q;
    }
    const double d_near = sqrt(dn2), diag = sqrt(3.0);
    const double fr[NCASE] = {0.0, 0.25, 0.5, 1.0, INFINITY};
    FILE *csv = fopen(a->csv, "w");
    if (!csv) {
        fprintf(stderr, "insitu_bench: cannot write %s\n", a->csv);
        return 1;
    }
    fprintf(csv, "distance,ms_median,rmse,max_abs_err,far_field_ms_median,splats\n");
    /* Timed round robin (frame f of every case, then frame f + 1), so that a load that comes
     * and goes on a shared machine weighs on every case alike. */
    double *ms = malloc(sizeof(double) * (size_t)a->frames * NCASE);
    double *ffms = malloc(sizeof(double) * (size_t)a->frames * NCASE);
    double med[NCASE], ffmed[NCASE];
    size_t splats[NCASE];
    insitu__render_settings rsk[NCASE];
    for (int k = 0; k < NCASE; ++k) {
        rsk[k] = rs;
        rsk[k].far_field_distance = isinf(fr[k]) ? INFINITY : d_near + fr[k] * diag;
    }
    for (int f = -1; f < a->frames; ++f) /* f = -1: warm-up */
        for (int k = 0; k < NCASE; ++k) {
            insitu__frame frm = {W, H, imgs[k], NULL, NULL, NULL};
            double f0 = insitu__now_ms();
            if (insitu__renderer_draw(ren, &view, &rsk[k], 0, &frm, &m) != INSITU_OK) {
                fprintf(stderr, "insitu_bench: farfield: draw (distance %g, frame %d) failed: %s\n",
                        rsk[k].far_field_distance, f, m.text);
                return 1;
            }
            double t = insitu__now_ms() - f0, ff = insitu__renderer_last_far_field_ms(ren);
            /* the draw before was at another distance: one that draws splats must have
             * classified afresh, else the frame time would leave out what a step pays */
            if (f >= 0 && insitu__renderer_last_splats(ren) > 0 && !(ff > 0)) {
                fprintf(stderr, "insitu_bench: farfield: the timed draw at distance %g reused the last "
                                "classification (far-field time %g ms): the frame time would leave it out\n",
                        rsk[k].far_field_distance, ff);
                return 1;
            }
            if (f >= 0) {
                ms[(size_t)k * a->frames + f] = t;
                ffms[(size_t)k * a->frames + f] = ff;
            }
            splats[k] = insitu__renderer_last_splats(ren);
        }
    char labels[NCASE][96];
    const char *lab[NCASE];
    double rmses[NCASE], maxes[NCASE];
    for (int k = 0; k < NCASE; ++k) {
        double se = 0, mx = 0;
        for (size_t i = 0; i < 4 * px; ++i) {
            double d = (double)imgs[k][i] - ref[i];
            se += d * d;
            mx = fmax(mx, fabs(d));
        }
        med[k] = median(ms + (size_t)k * a->frames, (size_t)a->frames);
        ffmed[k] = median(ffms + (size_t)k * a->frames, (size_t)a->frames);
        double rmse = sqrt(se / (4.0 * px));
        rmses[k] = rmse;
        maxes[k] = mx;
        double dist = rsk[k].far_field_distance;
        if (isinf(fr[k]))
            fprintf(csv, "inf,%.2f,%.6g,%.6g,%.3f,%zu\n", med[k], rmse, mx, ffmed[k], splats[k]);
        else
            fprintf(csv, "%.6g,%.2f,%.6g,%.6g,%.3f,%zu\n", dist, med[k], rmse, mx, ffmed[k], splats[k]);
        if (isinf(fr[k]))
            snprintf(labels[k], sizeof labels[k], "off (raycast): %.0f ms\\nRMSE %.2g", med[k], rmse);
        else
            snprintf(labels[k], sizeof labels[k], "%s%g diag: %.0f ms\\nRMSE %.2g", k == 0 ? "all splats, " : "", fr[k],
                     med[k], rmse);
        lab[k] = labels[k];
        fprintf(stderr, "distance %-8.4g (f = %-4g) %8.1f ms (%.2f frames/s), %zu of %zu particles as splats, "
                        "RMSE %.3g, max abs %.3g; classify + sort + near octree %.1f ms of it\n",
                dist, fr[k], med[k], 1e3 / med[k], splats[k], s.ps.count, rmse, mx, ffmed[k]);
    }
    fclose(csv);
    fprintf(stderr, "ratios to the full raycast (off): all splats %.2f, hybrid (f = 0.5) %.2f, f = 0.25 %.2f "
                    "(paper: 6.3 / 2.1 = 3.0 and 3.3 / 2.1 = 1.57)\n",
            med[4] / med[0], med[4] / med[2], med[4] / med[1]);
    int rc = write_plot(png, imgs, lab, NCASE, W, H);
    if (a->check) {
        /* (a) each case's RMSE and max |error| against the reference, for the sizes whose
         * figures are known: the full scene's (README, "Far-field splats": measured again with
         * this version, `--frames 1 --check`) and the quick one's (measured on llvmpipe, the
         * same way) */
        static const double full_rmse[NCASE] = {0.0168, 0.0168, 0.0021, 0.00031, 0.00031};
        static const double full_max[NCASE] = {0.420, 0.420, 0.120, 0.030, 0.030};
        static const double quick_rmse[NCASE] = {QUICK_RMSE};
        static const double quick_max[NCASE] = {QUICK_MAX};
        const double *fig_rmse = NULL, *fig_max = NULL;
        if (W == 830 && H == 520 && gn == 256 && np == 150000) {
            fig_rmse = full_rmse;
            fig_max = full_max;
        } else if (W == 208 && H == 130 && gn == 64 && np == 15000) {
            fig_rmse = quick_rmse;
            fig_max = quick_max;
        } else {
            fprintf(stderr, "insitu_bench: farfield: --check: no error figures for this size: errors not checked\n");
        }
        for (int k = 0; fig_rmse && k < NCASE; ++k) {
            /* twice each figure; 1.25 times a max of 0.1 or more (twice would be no bound on
             * pixels in [0, 1]) */
            double brmse = 2 * fig_rmse[k], bmax = (fig_max[k] >= 0.1 ? 1.25 : 2) * fig_max[k];
            bool ok = rmses[k] <= brmse && maxes[k] <= bmax;
            fprintf(stderr, "%s f = %g: RMSE %.3g (bound %.3g), max abs %.3g (bound %.3g)\n",
                    ok ? "check:" : "insitu_bench: farfield: check FAILED:", fr[k], rmses[k], brmse, maxes[k], bmax);
            if (!ok)
                rc = 1;
        }
        /* (b) what each distance draws as splats */
        if (splats[0] != s.ps.count || splats[2] == 0 || splats[2] >= s.ps.count || splats[3] != 0 || splats[4] != 0) {
            fprintf(stderr, "insitu_bench: farfield: check failed: splats %zu, %zu, %zu, %zu, %zu of %zu particles "
                            "(want all at f = 0, some but not all at f = 0.5, none at f = 1 and off)\n",
                    splats[0], splats[1], splats[2], splats[3], splats[4], s.ps.count);
            rc = 1;
        }
        /* (c) nothing beyond the distance: the plain raycast, bit for bit */
        if (memcmp(imgs[3], imgs[4], px * 4 * sizeof(float)) != 0) {
            fprintf(stderr, "insitu_bench: farfield: check failed: with no particle beyond the distance the image "
                            "differs from the plain raycast\n");
            rc = 1;
        }
    }
    fprintf(stderr, "peak host memory: %.1f MB\n", peak_rss_kb() / 1024.0);
    free(ms);
    free(ffms);
    for (int k = 0; k < NCASE; ++k)
        free(imgs[k]);
    free(ref);
    insitu__renderer_destroy(&ren);
    insitu__gl_close(&gl);
    free_scene(&s);
    return rc;
}
