/* transfer.c -- scalar scaling, value ranges and opacity curves; colours through the
 * colormap (colormap.c), sRGB-decoded. Both renderers map data through these functions; only
 * the integration differs. */
#include "transfer.h"

#include <math.h>
#include <string.h>

bool insitu__transfer_scale(const insitu__transfer *tf, double v, double *t)
{
    if (!isfinite(v)) {
        *t = 0.0;
        return false;
    }
    double lo = tf->range[0], hi = tf->range[1], x;
    if (tf->log_scale) {
        if (v <= 0.0) {
            *t = 0.0;
            return true;
        }
        double llo = log10(lo > 0 ? lo : 1e-300), lhi = log10(hi > 0 ? hi : 1e-300);
        x = lhi > llo ? (log10(v) - llo) / (lhi - llo) : 0.5;
    } else {
        /* halved, so that a range spanning +-1e308 does not overflow to inf (exact: halving
         * a double loses nothing above the subnormals) */
        x = hi > lo ? (0.5 * v - 0.5 * lo) / (0.5 * hi - 0.5 * lo) : 0.5;
    }
    if (!(x > 0.0)) x = 0.0;
    if (x > 1.0) x = 1.0;
    *t = x;
    return true;
}

static double curve_eval(const insitu__transfer *tf, double t)
{
    int n = tf->curve_count;
    if (n <= 0)
        return 0.0;
    if (n == 1 || t <= tf->curve_t[0])
        return tf->curve_xi[0];
    if (t >= tf->curve_t[n - 1])
        return tf->curve_xi[n - 1];
    int i = insitu__bracket(tf->curve_t, n, t);
    double dt = tf->curve_t[i + 1] - tf->curve_t[i];
    double w = dt > 0 ? (t - tf->curve_t[i]) / dt : 1.0;
    return tf->curve_xi[i] * (1.0 - w) + tf->curve_xi[i + 1] * w;
}

void insitu__transfer_eval(const insitu__transfer *tf, double t, double rgb[3], double *xi)
{
    double c[3];
    insitu__colormap_eval(&tf->cmap, t, c);
    for (int k = 0; k < 3; ++k)
        rgb[k] = insitu__srgb_to_linear(c[k]);
    if (xi)
        *xi = tf->opacity_scale * curve_eval(tf, t);
}

void insitu__transfer_lut(const insitu__transfer *tf, int n, float *rgba)
{
    for (int i = 0; i < n; ++i) {
        double t = n > 1 ? (double)i / (double)(n - 1) : 0.0, rgb[3], xi;
        insitu__transfer_eval(tf, t, rgb, &xi);
        rgba[4 * i + 0] = (float)rgb[0];
        rgba[4 * i + 1] = (float)rgb[1];
        rgba[4 * i + 2] = (float)rgb[2];
        rgba[4 * i + 3] = (float)xi;
    }
}

bool insitu__data_range(insitu_dtype dtype, const void *values, size_t n, size_t stride,
                        bool positive_only, double range[2], uint64_t *invalid)
{
    size_t es = dtype == INSITU_FLOAT64 ? sizeof(double) : sizeof(float);
    if (stride == 0)
        stride = es;
    double lo = INFINITY, hi = -INFINITY;
    uint64_t bad = 0;
    const char *p = values;
    for (size_t i = 0; i < n; ++i, p += stride) {
        double v;
        if (dtype == INSITU_FLOAT64) {
            memcpy(&v, p, sizeof v);
        } else {
            float f;
            memcpy(&f, p, sizeof f);
            v = f;
        }
        if (!isfinite(v)) {
            bad++;
            continue;
        }
        if (positive_only && !(v > 0.0))
            continue;
        if (v < lo) lo = v;
        if (v > hi) hi = v;
    }
    if (invalid)
        *invalid = bad;
    if (!(lo <= hi)) {
        range[0] = positive_only ? 1.0 : 0.0;
        range[1] = positive_only ? 10.0 : 1.0;
        return false;
    }
    range[0] = lo;
    range[1] = hi;
    return true;
}
