/* transfer.h -- scalar scaling, ranges, opacity curves (transfer.c). Never installed. */
#ifndef INSITU_TRANSFER_H
#define INSITU_TRANSFER_H

#include "colormap.h"

#define INSITU__MAX_CURVE 64

/* Maps a scalar to (linear RGB colour, extinction per unit world length).
 * Scaling: t = (v - lo)/(hi - lo) (linear) or (log10 v - log10 lo)/(log10 hi - log10 lo)
 * (log), clamped to [0,1]. Under log scaling, values <= 0 map to t = 0 (the range's lower end).
 * NaN and +-Inf are invalid: transparent. Colour = sRGB-decoded colormap(t); extinction =
 * opacity_scale * curve(t), the curve piecewise linear in (t, xi) points, constant beyond. */
typedef struct insitu__transfer {
    insitu__colormap cmap;
    bool log_scale;
    bool range_auto;           /* range recomputed each step from the finite (positive) data */
    double range[2];           /* data-space range in use */
    int curve_count;           /* >= 1 */
    double curve_t[INSITU__MAX_CURVE];
    double curve_xi[INSITU__MAX_CURVE];
    double opacity_scale;      /* multiplies the curve (default 1) */
} insitu__transfer;

/* Scaled, clamped t of v; returns false (and t = 0) for NaN / Inf. */
bool insitu__transfer_scale(const insitu__transfer *tf, double v, double *t);
/* Colour (linear RGB) and extinction at t in [0,1], evaluated exactly (no table). */
void insitu__transfer_eval(const insitu__transfer *tf, double t, double rgb[3], double *xi);
/* Samples colour and extinction into n RGBA float entries (RGB colour, A extinction) at
 * t_i = i/(n-1), for a GL texture with linear filtering. */
void insitu__transfer_lut(const insitu__transfer *tf, int n, float *rgba);
/* Finite (for log: finite and > 0) min and max of n values; false if there are none.
 * Also counts NaN/Inf values into *invalid (may be NULL). */
bool insitu__data_range(insitu_dtype dtype, const void *values, size_t n, size_t stride,
                        bool positive_only, double range[2], uint64_t *invalid);

#endif /* INSITU_TRANSFER_H */
