/*
 * replay_check.c -- checks the frames insitu_replay wrote (tests/cmake/adapters.cmake).
 *
 *   replay_check frame PATH [--layers] [--step N]
 *     The frame is sensible: it reads back with OpenEXRCore (insitu__exr_read), has R G B A,
 *     every value of every channel is finite, alpha within [0, 1 + 1e-3], the image is not
 *     empty (at least 1% of the pixels have A > 0.01), and the header's step is N. With
 *     --layers: the grid.R/G/B/A and points.R/G/B/A layers are there, each non-empty, and
 *     they sum to RGBA within 2e-3 per value (half precision of both shares plus the GL
 *     path's float rounding).
 *   replay_check compare GOT.exr WANT.exr RMSE_TOL
 *     RMSE over all RGBA values of GOT against WANT (the reference renderer's frame) <= TOL;
 *     prints the RMSE and the largest difference either way.
 */
#include "util.h"
#include "exr_read.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char *const rgba[4] = {"R", "G", "B", "A"};

static int read_frame(const char *path, insitu__exr_readback *rb)
{
    insitu__msg m = {{0}};
    if (insitu__exr_read(path, rb, &m) != INSITU_OK) {
        fprintf(stderr, "%s: cannot read back: %s\n", path, m.text);
        return -1;
    }
    return 0;
}

static int check_frame(const char *path, int layers, long long step)
{
    insitu__exr_readback rb;
    if (read_frame(path, &rb))
        return 1;
    int bad = 0;
    size_t n = (size_t)rb.width * (size_t)rb.height;
    for (int c = 0; c < rb.channel_count; ++c) {
        size_t nonfinite = 0;
        for (size_t i = 0; i < n; ++i)
            nonfinite += !isfinite(rb.channel_data[c][i]);
        if (nonfinite) {
            fprintf(stderr, "%s: channel %s has %zu NaN/Inf values, want 0\n", path,
                    rb.channel_names[c], nonfinite);
            bad = 1;
        }
    }
    const float *ch[4];
    for (int k = 0; k < 4; ++k)
        if (!(ch[k] = insitu__exr_find(&rb, rgba[k]))) {
            fprintf(stderr, "%s: no channel %s\n", path, rgba[k]);
            insitu__exr_readback_free(&rb);
            return 1;
        }
    size_t covered = 0;
    float amax = 0;
    for (size_t i = 0; i < n; ++i) {
        covered += ch[3][i] > 0.01f;
        amax = ch[3][i] > amax ? ch[3][i] : amax;
        if (ch[3][i] < 0 || ch[3][i] > 1.001f) {
            fprintf(stderr, "%s: pixel %zu alpha %g outside [0, 1]\n", path, i, ch[3][i]);
            bad = 1;
            break;
        }
    }
    double coverage = (double)covered / (double)n;
    printf("%s: %d x %d, %d channels, step %lld, coverage %.3f (A > 0.01), max A %.3f\n", path,
           rb.width, rb.height, rb.channel_count, (long long)rb.step, coverage, amax);
    if (coverage < 0.01) {
        fprintf(stderr, "%s: coverage %.4f, want >= 0.01 (an empty frame)\n", path, coverage);
        bad = 1;
    }
    if (step >= 0 && rb.step != step) {
        fprintf(stderr, "%s: header step %lld, want %lld\n", path, (long long)rb.step, step);
        bad = 1;
    }
    if (layers) {
        const char *prefix[2] = {"grid", "points"};
        const float *part[2][4];
        for (int l = 0; l < 2; ++l) {
            double amax_l = 0;
            for (int k = 0; k < 4; ++k) {
                char name[32];
                snprintf(name, sizeof name, "%s.%s", prefix[l], rgba[k]);
                part[l][k] = insitu__exr_find(&rb, name);
                if (!part[l][k]) {
                    fprintf(stderr, "%s: no channel %s\n", path, name);
                    insitu__exr_readback_free(&rb);
                    return 1;
                }
            }
            for (size_t i = 0; i < n; ++i)
                amax_l = fmax(amax_l, part[l][3][i]);
            printf("  layer %s: max A %.3f\n", prefix[l], amax_l);
            if (!(amax_l > 0.01)) {
                fprintf(stderr, "%s: layer %s is empty (max A %g, want > 0.01)\n", path, prefix[l], amax_l);
                bad = 1;
            }
        }
        double worst = 0;
        for (int k = 0; k < 4; ++k)
            for (size_t i = 0; i < n; ++i)
                worst = fmax(worst, fabs((double)part[0][k][i] + part[1][k][i] - ch[k][i]));
        printf("  grid + points - RGBA: max |diff| %.3g (tolerance 2e-3)\n", worst);
        if (!(worst <= 2e-3)) {
            fprintf(stderr, "%s: grid + points differ from RGBA by %.3g, want <= 2e-3\n", path, worst);
            bad = 1;
        }
    }
    insitu__exr_readback_free(&rb);
    return bad;
}

static int compare(const char *got_path, const char *want_path, double tol)
{
    insitu__exr_readback got, want;
    if (read_frame(got_path, &got))
        return 1;
    if (read_frame(want_path, &want)) {
        insitu__exr_readback_free(&got);
        return 1;
    }
    int bad = 0;
    if (got.width != want.width || got.height != want.height) {
        fprintf(stderr, "sizes differ: %d x %d and %d x %d\n", got.width, got.height, want.width, want.height);
        bad = 1;
    }
    double sum = 0, worst = 0, want_max = 0;
    size_t n = (size_t)got.width * (size_t)got.height, count = 0;
    for (int k = 0; k < 4 && !bad; ++k) {
        const float *a = insitu__exr_find(&got, rgba[k]), *b = insitu__exr_find(&want, rgba[k]);
        if (!a || !b) {
            fprintf(stderr, "channel %s missing\n", rgba[k]);
            bad = 1;
            break;
        }
        for (size_t i = 0; i < n; ++i) {
            double d = (double)a[i] - b[i];
            if (!isfinite(d)) {
                fprintf(stderr, "channel %s pixel %zu not finite\n", rgba[k], i);
                bad = 1;
                break;
            }
            sum += d * d;
            worst = fmax(worst, fabs(d));
            want_max = fmax(want_max, b[i]);
            ++count;
        }
    }
    if (!bad) {
        double rmse = sqrt(sum / (double)count);
        printf("%s vs reference %s: RMSE %.3g (tolerance %.3g), max |diff| %.3g, reference max %.3f\n",
               got_path, want_path, rmse, tol, worst, want_max);
        if (!(rmse <= tol)) {
            fprintf(stderr, "RMSE %.4g, want <= %.4g\n", rmse, tol);
            bad = 1;
        }
        if (!(want_max > 0.05)) {
            fprintf(stderr, "the reference frame is nearly empty (max %.3g): the comparison shows nothing\n", want_max);
            bad = 1;
        }
    }
    insitu__exr_readback_free(&got);
    insitu__exr_readback_free(&want);
    return bad;
}

int main(int argc, char **argv)
{
    if (argc >= 3 && strcmp(argv[1], "frame") == 0) {
        int layers = 0;
        long long step = -1;
        for (int i = 3; i < argc; ++i) {
            if (strcmp(argv[i], "--layers") == 0)
                layers = 1;
            else if (strcmp(argv[i], "--step") == 0 && i + 1 < argc)
                step = atoll(argv[++i]);
            else {
                fprintf(stderr, "replay_check: unknown argument '%s'\n", argv[i]);
                return 2;
            }
        }
        return check_frame(argv[2], layers, step);
    }
    if (argc == 5 && strcmp(argv[1], "compare") == 0)
        return compare(argv[2], argv[3], atof(argv[4]));
    fprintf(stderr, "usage: replay_check frame PATH [--layers] [--step N] | compare GOT WANT RMSE_TOL\n");
    return 2;
}
