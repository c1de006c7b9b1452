/* colormap.h -- colormaps: built-ins and ParaView JSON presets (colormap.c). Never installed. */
#ifndef INSITU_COLORMAP_H
#define INSITU_COLORMAP_H

#include "util.h"

/* A colormap: piecewise-linear in its control points, colours as stored by the source
 * (sRGB-encoded for the built-ins and for ParaView presets, which is how they are authored). */
typedef struct insitu__colormap {
    char name[128];
    int count;          /* control points, >= 2 */
    double *x;          /* count positions, strictly increasing, x[0] = 0, x[count-1] = 1 */
    double *rgb;        /* 3 * count, each in [0,1] */
} insitu__colormap;

/* Loads `spec`: a built-in name (viridis, inferno, magma, plasma, grayscale, cool-to-warm),
 * or a ParaView JSON preset file "path.json" (first preset with RGBPoints) or
 * "path.json:Preset Name". Relative paths are resolved against base_dir.
 * ParaView RGBPoints x values are rescaled to [0,1]. On failure returns INSITU_ERR_COLORMAP
 * or INSITU_ERR_IO with a message naming what is wrong; *out is left zeroed. */
insitu_result insitu__colormap_load(const char *spec, const char *base_dir,
                                    insitu__colormap *out, insitu__msg *m);
/* Parses a ParaView preset from memory (for fuzzing and tests). `preset` may be NULL. */
insitu_result insitu__colormap_parse_paraview(const char *json, size_t len, const char *preset,
                                              insitu__colormap *out, insitu__msg *m);
void insitu__colormap_free(insitu__colormap *cm);
/* Colour at t (clamped to [0,1]), as stored (sRGB-encoded). */
void insitu__colormap_eval(const insitu__colormap *cm, double t, double rgb[3]);
/* Index i with x[i] <= t <= x[i+1] among n increasing x, by bisection (the colormaps' points
 * and transfer.c's opacity curves). */
int insitu__bracket(const double *x, int n, double t);
/* sRGB transfer function decode, per component. */
double insitu__srgb_to_linear(double c);
/* Names of the built-ins, NULL-terminated, for messages and docs. */
extern const char *const insitu__builtin_colormaps[];

#endif /* INSITU_COLORMAP_H */
