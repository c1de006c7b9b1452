/* colormap.c -- built-in colormaps and ParaView JSON presets (cJSON), evaluated at t.
 *
 * Colours stay sRGB-encoded, as authored; transfer.c decodes them (insitu__srgb_to_linear).
 * Presets whose ColorSpace is "Diverging" (Moreland's Msh interpolation, what ParaView does
 * for "Cool to Warm") or "Lab" are resampled here into enough RGB points that linear
 * interpolation between them follows ParaView's curve; the built-in cool-to-warm is made the
 * same way from its two endpoints. Other colour spaces (RGB, HSV, Step, ...) are
 * interpolated linearly in RGB. */
#include "colormap.h"
#include "colormap_tables.h"
#include "util.h"

#include <cjson/cJSON.h>
#include <ctype.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Canonical names. Matching ignores case, spaces, '-' and '_' ("Cool to Warm" and
 * "cool_to_warm" are cool-to-warm); "gray", "grey" and "greyscale" are grayscale. */
const char *const insitu__builtin_colormaps[] = {
    "viridis", "inferno", "magma", "plasma", "grayscale", "cool-to-warm", NULL};

enum { SPACE_RGB, SPACE_LAB, SPACE_MSH };

/* Resampling limits: sub-segments per control-point interval, and points in all. */
#define SUBDIV_PER_SEGMENT 32
#define SUBDIV_MAX_POINTS 65536

/* ------------------------------------------------------------------ colour spaces */

/* sRGB <-> CIE XYZ (D65) <-> L*a*b*, with VTK's constants (vtkMath), so that the resampled
 * maps match ParaView's. */
static const double ref_white[3] = {0.9505, 1.000, 1.089};

static double lab_f(double t)
{
    return t > 0.008856 ? cbrt(t) : 7.787 * t + 16.0 / 116.0;
}

static double lab_finv(double f)
{
    double f3 = f * f * f;
    return f3 > 0.008856 ? f3 : (f - 16.0 / 116.0) / 7.787;
}

static double srgb_encode(double c)
{
    return c > 0.0031308 ? 1.055 * pow(c, 1.0 / 2.4) - 0.055 : 12.92 * c;
}

static void rgb_to_lab(const double rgb[3], double lab[3])
{
    double r = insitu__srgb_to_linear(rgb[0]), g = insitu__srgb_to_linear(rgb[1]),
           b = insitu__srgb_to_linear(rgb[2]);
    double x = (0.4124 * r + 0.3576 * g + 0.1805 * b) / ref_white[0];
    double y = (0.2126 * r + 0.7152 * g + 0.0722 * b) / ref_white[1];
    double z = (0.0193 * r + 0.1192 * g + 0.9505 * b) / ref_white[2];
    double fx = lab_f(x), fy = lab_f(y), fz = lab_f(z);
    lab[0] = 116.0 * fy - 16.0;
    lab[1] = 500.0 * (fx - fy);
    lab[2] = 200.0 * (fy - fz);
}

static void lab_to_rgb(const double lab[3], double rgb[3])
{
    double fy = (lab[0] + 16.0) / 116.0, fx = lab[1] / 500.0 + fy, fz = fy - lab[2] / 200.0;
    double x = ref_white[0] * lab_finv(fx), y = ref_white[1] * lab_finv(fy),
           z = ref_white[2] * lab_finv(fz);
    double c[3] = {3.2406 * x - 1.5372 * y - 0.4986 * z,
                   -0.9689 * x + 1.8758 * y + 0.0415 * z,
                   0.0557 * x - 0.2040 * y + 1.0570 * z};
    double mx = 0.0;
    for (int k = 0; k < 3; ++k) {
        c[k] = srgb_encode(c[k]);
        if (c[k] > mx)
            mx = c[k];
    }
    /* Out of gamut: scale down like vtkMath::XYZToRGB, then clip below. */
    for (int k = 0; k < 3; ++k) {
        if (mx > 1.0)
            c[k] /= mx;
        rgb[k] = c[k] > 0.0 ? (c[k] < 1.0 ? c[k] : 1.0) : 0.0;
    }
}

static void lab_to_msh(const double lab[3], double msh[3])
{
    double mag = sqrt(lab[0] * lab[0] + lab[1] * lab[1] + lab[2] * lab[2]);
    msh[0] = mag;
    msh[1] = mag > 0.0 ? acos(fmax(-1.0, fmin(1.0, lab[0] / mag))) : 0.0;
    msh[2] = atan2(lab[2], lab[1]);
}

static void msh_to_lab(const double msh[3], double lab[3])
{
    lab[0] = msh[0] * cos(msh[1]);
    lab[1] = msh[0] * sin(msh[1]) * cos(msh[2]);
    lab[2] = msh[0] * sin(msh[1]) * sin(msh[2]);
}

static double angle_diff(double a, double b)
{
    double d = fabs(a - b);
    d = fmod(d, 2.0 * INSITU__PI);
    return d > INSITU__PI ? 2.0 * INSITU__PI - d : d;
}

/* Hue for an unsaturated endpoint of magnitude m_unsat next to the saturated `msh`
 * (Moreland 2009, section 6, "AdjustHue"). */
static double adjust_hue(const double msh[3], double m_unsat)
{
    if (msh[0] >= m_unsat - 0.1)
        return msh[2];
    double spin = msh[1] * sqrt(m_unsat * m_unsat - msh[0] * msh[0]) / (msh[0] * sin(msh[1]));
    return msh[2] > -0.3 * INSITU__PI ? msh[2] + spin : msh[2] - spin;
}

/* Moreland's diverging interpolation, as vtkColorTransferFunction does it: two saturated
 * endpoints of distant hue pass through an unsaturated midpoint of magnitude
 * max(M1, M2, 88). */
static void interp_msh(const double c1[3], const double c2[3], double s, double out[3])
{
    double lab1[3], lab2[3], m1[3], m2[3], lab[3], mm[3];
    rgb_to_lab(c1, lab1);
    rgb_to_lab(c2, lab2);
    lab_to_msh(lab1, m1);
    lab_to_msh(lab2, m2);
    if (m1[1] > 0.05 && m2[1] > 0.05 && angle_diff(m1[2], m2[2]) > 0.33 * INSITU__PI) {
        double mid = fmax(fmax(m1[0], m2[0]), 88.0);
        if (s < 0.5) {
            m2[0] = mid;
            m2[1] = m2[2] = 0.0;
            s = 2.0 * s;
        } else {
            m1[0] = mid;
            m1[1] = m1[2] = 0.0;
            s = 2.0 * s - 1.0;
        }
    }
    if (m1[1] < 0.05 && m2[1] > 0.05)
        m1[2] = adjust_hue(m2, m1[0]);
    else if (m2[1] < 0.05 && m1[1] > 0.05)
        m2[2] = adjust_hue(m1, m2[0]);
    for (int k = 0; k < 3; ++k)
        mm[k] = (1.0 - s) * m1[k] + s * m2[k];
    msh_to_lab(mm, lab);
    lab_to_rgb(lab, out);
}

static void interp_lab(const double c1[3], const double c2[3], double s, double out[3])
{
    double lab1[3], lab2[3], lab[3];
    rgb_to_lab(c1, lab1);
    rgb_to_lab(c2, lab2);
    for (int k = 0; k < 3; ++k)
        lab[k] = (1.0 - s) * lab1[k] + s * lab2[k];
    lab_to_rgb(lab, out);
}

/* Replaces cm's points by a resampling in `space` with up to `per_segment` sub-segments
 * per interval (intervals narrower than 1e-6, i.e. sharp steps, are kept as they are). */
static insitu_result resample(insitu__colormap *cm, int space, int per_segment, insitu__msg *m)
{
    if (space == SPACE_RGB)
        return INSITU_OK;
    int segs = cm->count - 1;
    int sub = per_segment;
    if (sub > SUBDIV_MAX_POINTS / segs)
        sub = SUBDIV_MAX_POINTS / segs > 1 ? SUBDIV_MAX_POINTS / segs : 1;
    if (sub <= 1)
        return INSITU_OK;
    size_t total = 1;
    for (int i = 0; i < segs; ++i)
        total += cm->x[i + 1] - cm->x[i] >= 1e-6 ? (size_t)sub : 1;
    double *x = malloc(total * sizeof *x), *rgb = malloc(3 * total * sizeof *rgb);
    if (!x || !rgb) {
        free(x);
        free(rgb);
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory resampling colormap '%s'",
                            cm->name);
    }
    size_t n = 0;
    for (int i = 0; i < segs; ++i) {
        const double *c1 = cm->rgb + 3 * i, *c2 = cm->rgb + 3 * (i + 1);
        double x0 = cm->x[i], dx = cm->x[i + 1] - x0;
        int k = dx >= 1e-6 ? sub : 1;
        for (int j = 0; j < k; ++j, ++n) {
            double s = (double)j / (double)k;
            x[n] = x0 + dx * s;
            if (j == 0)
                memcpy(rgb + 3 * n, c1, 3 * sizeof(double));
            else if (space == SPACE_MSH)
                interp_msh(c1, c2, s, rgb + 3 * n);
            else
                interp_lab(c1, c2, s, rgb + 3 * n);
        }
    }
    x[n] = 1.0;
    memcpy(rgb + 3 * n, cm->rgb + 3 * segs, 3 * sizeof(double));
    n++;
    free(cm->x);
    free(cm->rgb);
    cm->x = x;
    cm->rgb = rgb;
    cm->count = (int)n;
    return INSITU_OK;
}

/* ------------------------------------------------------------------ built-ins */

static insitu_result alloc_points(insitu__colormap *cm, int count, insitu__msg *m)
{
    cm->x = malloc((size_t)count * sizeof(double));
    cm->rgb = malloc(3 * (size_t)count * sizeof(double));
    if (!cm->x || !cm->rgb) {
        insitu__colormap_free(cm);
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory loading a colormap");
    }
    cm->count = count;
    return INSITU_OK;
}

/* Lower-cased, without ' ', '-', '_'; false if it does not fit. */
static bool normalize_name(const char *s, char *out, size_t n)
{
    size_t k = 0;
    for (; *s; ++s) {
        if (*s == ' ' || *s == '-' || *s == '_')
            continue;
        if (k + 1 >= n)
            return false;
        out[k++] = (char)tolower((unsigned char)*s);
    }
    out[k] = '\0';
    return true;
}

static insitu_result load_table(const double (*table)[3], const char *name, insitu__colormap *out,
                                insitu__msg *m)
{
    insitu_result r = alloc_points(out, 256, m);
    if (r != INSITU_OK)
        return r;
    for (int i = 0; i < 256; ++i) {
        out->x[i] = (double)i / 255.0;
        memcpy(out->rgb + 3 * i, table[i], 3 * sizeof(double));
    }
    snprintf(out->name, sizeof out->name, "%s", name);
    return INSITU_OK;
}

static insitu_result load_builtin(const char *spec, insitu__colormap *out, insitu__msg *m)
{
    char key[64];
    if (normalize_name(spec, key, sizeof key)) {
        if (!strcmp(key, "viridis"))
            return load_table(insitu__viridis_table, "viridis", out, m);
        if (!strcmp(key, "inferno"))
            return load_table(insitu__inferno_table, "inferno", out, m);
        if (!strcmp(key, "magma"))
            return load_table(insitu__magma_table, "magma", out, m);
        if (!strcmp(key, "plasma"))
            return load_table(insitu__plasma_table, "plasma", out, m);
        if (!strcmp(key, "grayscale") || !strcmp(key, "greyscale") || !strcmp(key, "gray") ||
            !strcmp(key, "grey")) {
            insitu_result r = alloc_points(out, 2, m);
            if (r != INSITU_OK)
                return r;
            static const double x[2] = {0.0, 1.0}, rgb[6] = {0, 0, 0, 1, 1, 1};
            memcpy(out->x, x, sizeof x);
            memcpy(out->rgb, rgb, sizeof rgb);
            snprintf(out->name, sizeof out->name, "grayscale");
            return INSITU_OK;
        }
        if (!strcmp(key, "cooltowarm")) {
            insitu_result r = alloc_points(out, 2, m);
            if (r != INSITU_OK)
                return r;
            /* ParaView's "Cool to Warm" endpoints (Moreland 2009); 256 Msh sub-segments. */
            static const double x[2] = {0.0, 1.0},
                                rgb[6] = {0.230, 0.299, 0.754, 0.706, 0.016, 0.150};
            memcpy(out->x, x, sizeof x);
            memcpy(out->rgb, rgb, sizeof rgb);
            snprintf(out->name, sizeof out->name, "cool-to-warm");
            r = resample(out, SPACE_MSH, 256, m);
            if (r != INSITU_OK)
                insitu__colormap_free(out);
            return r;
        }
    }
    char list[256] = "";
    size_t used = 0;
    for (int i = 0; insitu__builtin_colormaps[i]; ++i) {
        int k = snprintf(list + used, sizeof list - used, "%s%s", i ? ", " : "",
                         insitu__builtin_colormaps[i]);
        if (k < 0 || (size_t)k >= sizeof list - used)
            break;
        used += (size_t)k;
    }
    return insitu__fail(m, INSITU_ERR_COLORMAP,
                        "unknown colormap '%.200s': the built-ins are %s (also gray, grey); "
                        "a ParaView preset is a path ending in .json, optionally followed by "
                        "':Preset Name'",
                        spec, list);
}

/* ------------------------------------------------------------------ ParaView presets */

static bool is_space(char c)
{
    return c == ' ' || c == '\t' || c == '\n' || c == '\r';
}

static const char *preset_name(const cJSON *p)
{
    const cJSON *n = cJSON_GetObjectItemCaseSensitive(p, "Name");
    return cJSON_IsString(n) && n->valuestring ? n->valuestring : NULL;
}

static bool equal_ci(const char *a, const char *b)
{
    for (; *a && *b; ++a, ++b)
        if (tolower((unsigned char)*a) != tolower((unsigned char)*b))
            return false;
    return *a == *b;
}

static bool equal_ci_n(const char *a, const char *b, size_t n)
{
    for (size_t i = 0; i < n; ++i)
        if (tolower((unsigned char)a[i]) != tolower((unsigned char)b[i]))
            return false;
    return true;
}

static const cJSON *find_preset(const cJSON *root, const char *want, insitu__msg *m,
                                insitu_result *r)
{
    *r = INSITU_OK;
    if (cJSON_IsObject(root)) {
        if (!want)
            return root;
        const char *nm = preset_name(root);
        if (nm && (strcmp(nm, want) == 0 || equal_ci(nm, want)))
            return root;
        *r = insitu__fail(m, INSITU_ERR_COLORMAP, "no preset named '%.200s'; the only preset is '%.200s'",
                          want, nm ? nm : "(unnamed)");
        return NULL;
    }
    if (!cJSON_IsArray(root)) {
        *r = insitu__fail(m, INSITU_ERR_COLORMAP,
                          "expected a JSON array of presets or a single preset object");
        return NULL;
    }
    const cJSON *p, *fold = NULL;
    int presets = 0;
    cJSON_ArrayForEach(p, root) {
        if (!cJSON_IsObject(p))
            continue;
        presets++;
        if (!want) {
            if (cJSON_GetObjectItemCaseSensitive(p, "RGBPoints"))
                return p;
            continue;
        }
        const char *nm = preset_name(p);
        if (nm && strcmp(nm, want) == 0)
            return p;
        if (nm && !fold && equal_ci(nm, want))
            fold = p;
    }
    if (fold)
        return fold;
    if (!want) {
        *r = insitu__fail(m, INSITU_ERR_COLORMAP, "no preset with RGBPoints (%d preset%s)",
                          presets, presets == 1 ? "" : "s");
        return NULL;
    }
    char names[1024] = "";
    size_t used = 0;
    int listed = 0, named = 0;
    cJSON_ArrayForEach(p, root) {
        const char *nm = cJSON_IsObject(p) ? preset_name(p) : NULL;
        if (!nm)
            continue;
        named++;
        if (listed >= 6)
            continue;
        int k = snprintf(names + used, sizeof names - used, "%s'%.100s'", listed ? ", " : "", nm);
        if (k < 0 || (size_t)k >= sizeof names - used)
            continue;
        used += (size_t)k;
        listed++;
    }
    if (named == 0)
        *r = insitu__fail(m, INSITU_ERR_COLORMAP, "no preset named '%.200s'; no preset has a Name",
                          want);
    else
        *r = insitu__fail(m, INSITU_ERR_COLORMAP, "no preset named '%.200s'; available: %s%s",
                          want, names, named > listed ? ", ..." : "");
    return NULL;
}

/* Strictly increasing x from non-decreasing x in [0,1] with x[0] = 0, x[n-1] = 1: a repeated
 * x (ParaView's sharp step) moves up by one ulp, and at the top end the points before the
 * last move down instead, so a step becomes a ramp one ulp wide. */
static void separate_equal_x(double *x, int n)
{
    for (int i = 1; i < n; ++i)
        if (!(x[i] > x[i - 1]))
            x[i] = nextafter(x[i - 1], INFINITY);
    x[n - 1] = 1.0;
    for (int i = n - 2; i >= 0; --i)
        if (!(x[i] < x[i + 1]))
            x[i] = nextafter(x[i + 1], -INFINITY);
    x[0] = 0.0;
}

static insitu_result build_from_preset(const cJSON *p, insitu__colormap *out, insitu__msg *m)
{
    const char *nm = preset_name(p);
    snprintf(out->name, sizeof out->name, "%s", nm ? nm : "ParaView preset");
    const char *label = nm ? nm : "(unnamed)";
    const cJSON *pts = cJSON_GetObjectItemCaseSensitive(p, "RGBPoints");
    if (!pts)
        return insitu__fail(m, INSITU_ERR_COLORMAP, "preset '%.200s' has no RGBPoints", label);
    if (!cJSON_IsArray(pts))
        return insitu__fail(m, INSITU_ERR_COLORMAP, "preset '%.200s': RGBPoints is not an array",
                            label);
    int n = cJSON_GetArraySize(pts);
    if (n % 4 != 0)
        return insitu__fail(m, INSITU_ERR_COLORMAP,
                            "preset '%.200s': RGBPoints has %d numbers, not a multiple of 4 "
                            "(x, r, g, b per point)",
                            label, n);
    if (n < 8)
        return insitu__fail(m, INSITU_ERR_COLORMAP,
                            "preset '%.200s': RGBPoints has %d point%s; a colormap needs at least 2",
                            label, n / 4, n / 4 == 1 ? "" : "s");
    insitu_result r = alloc_points(out, n / 4, m);
    if (r != INSITU_OK)
        return r;
    int i = 0;
    const cJSON *v;
    cJSON_ArrayForEach(v, pts) {
        if (i >= n)
            break;
        if (!cJSON_IsNumber(v))
            return insitu__fail(m, INSITU_ERR_COLORMAP,
                                "preset '%.200s': RGBPoints[%d] is not a number", label, i);
        double d = v->valuedouble;
        if (!isfinite(d))
            return insitu__fail(m, INSITU_ERR_COLORMAP,
                                "preset '%.200s': RGBPoints[%d] is not a finite number", label, i);
        int pt = i / 4, c = i % 4;
        if (c == 0) {
            if (pt > 0 && d < out->x[pt - 1])
                return insitu__fail(m, INSITU_ERR_COLORMAP,
                                    "preset '%.200s': RGBPoints[%d]: x = %g is less than the "
                                    "previous point's x = %g; x must be non-decreasing",
                                    label, i, d, out->x[pt - 1]);
            out->x[pt] = d;
        } else {
            if (!(d >= 0.0 && d <= 1.0))
                return insitu__fail(m, INSITU_ERR_COLORMAP,
                                    "preset '%.200s': RGBPoints[%d] = %g: colour components must "
                                    "be in [0,1]",
                                    label, i, d);
            out->rgb[3 * pt + c - 1] = d;
        }
        i++;
    }
    if (i != n)
        return insitu__fail(m, INSITU_ERR_INTERNAL, "preset '%.200s': RGBPoints changed size",
                            label);
    int cnt = out->count;
    double lo = out->x[0], hi = out->x[cnt - 1];
    if (!(hi > lo))
        return insitu__fail(m, INSITU_ERR_COLORMAP,
                            "preset '%.200s': every RGBPoints x is %g; the range is empty", label,
                            lo);
    /* Halves keep hi - lo finite for any finite lo, hi. */
    double hlo = 0.5 * lo, span = 0.5 * hi - hlo;
    for (int k = 0; k < cnt; ++k) {
        double t = (0.5 * out->x[k] - hlo) / span;
        out->x[k] = t > 0.0 ? (t < 1.0 ? t : 1.0) : 0.0;
    }
    out->x[0] = 0.0;
    out->x[cnt - 1] = 1.0;
    separate_equal_x(out->x, cnt);

    const cJSON *cs = cJSON_GetObjectItemCaseSensitive(p, "ColorSpace");
    int space = SPACE_RGB;
    if (cJSON_IsString(cs) && cs->valuestring) {
        if (equal_ci(cs->valuestring, "Diverging"))
            space = SPACE_MSH;
        else if (equal_ci(cs->valuestring, "Lab") || equal_ci(cs->valuestring, "CIELAB") ||
                 equal_ci(cs->valuestring, "Lab/CIEDE2000"))
            space = SPACE_LAB;
    }
    return resample(out, space, SUBDIV_PER_SEGMENT, m);
}

insitu_result insitu__colormap_parse_paraview(const char *json, size_t len, const char *preset,
                                              insitu__colormap *out, insitu__msg *m)
{
    if (!out)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "colormap: NULL output");
    memset(out, 0, sizeof *out);
    if (!json && len)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "colormap: NULL JSON text");
    if (len == SIZE_MAX)
        return insitu__fail(m, INSITU_ERR_OVERFLOW, "colormap: JSON text too large");
    if (preset && !preset[0])
        preset = NULL;
    /* A private NUL-terminated copy: the caller's bytes need not end in NUL. */
    char *buf = malloc(len + 1);
    if (!buf)
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory parsing a ParaView preset");
    if (len)
        memcpy(buf, json, len);
    buf[len] = '\0';
    const char *end = NULL;
    cJSON *root = len ? cJSON_ParseWithLengthOpts(buf, len, &end, 0) : NULL;
    size_t off = len;
    if (end && end >= buf && end <= buf + len)
        off = (size_t)(end - buf);
    if (root) {
        while (off < len && is_space(buf[off]))
            off++;
        if (off < len) {
            cJSON_Delete(root);
            free(buf);
            return insitu__fail(m, INSITU_ERR_COLORMAP,
                                "invalid JSON: unexpected data after the value at byte %zu", off);
        }
    }
    if (!root) {
        int line = 1;
        size_t col = 1;
        for (size_t k = 0; k < off && k < len; ++k) {
            if (buf[k] == '\n')
                line++, col = 1;
            else
                col++;
        }
        free(buf);
        if (len == 0)
            return insitu__fail(m, INSITU_ERR_COLORMAP, "invalid JSON: the text is empty");
        return insitu__fail(m, INSITU_ERR_COLORMAP,
                            "invalid JSON at byte %zu (line %d, column %zu)", off, line, col);
    }
    free(buf);
    insitu_result r;
    const cJSON *p = find_preset(root, preset, m, &r);
    if (p)
        r = build_from_preset(p, out, m);
    cJSON_Delete(root);
    if (r != INSITU_OK)
        insitu__colormap_free(out);
    return r;
}

/* "X.json" is a path; otherwise "X.json:Name" splits at the last ".json:". */
static bool split_spec(const char *spec, size_t *path_len, const char **preset)
{
    size_t n = strlen(spec);
    *preset = NULL;
    if (n >= 5 && equal_ci(spec + n - 5, ".json")) {
        *path_len = n;
        return true;
    }
    for (size_t i = n; i-- > 0;) {
        if (spec[i] == ':' && i >= 5 && equal_ci_n(spec + i - 5, ".json", 5)) {
            *path_len = i;
            *preset = spec + i + 1;
            return true;
        }
    }
    return false;
}

insitu_result insitu__colormap_load(const char *spec, const char *base_dir,
                                    insitu__colormap *out, insitu__msg *m)
{
    if (!out)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "colormap: NULL output");
    memset(out, 0, sizeof *out);
    if (!spec)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "colormap: NULL name");
    size_t path_len;
    const char *preset;
    if (!split_spec(spec, &path_len, &preset))
        return load_builtin(spec, out, m);

    char rel[4096], path[8192];
    bool fits = path_len < sizeof rel;
    if (fits) {
        memcpy(rel, spec, path_len);
        rel[path_len] = '\0';
        fits = insitu__join_path(base_dir, rel, path, sizeof path);
    }
    if (!fits)
        return insitu__fail(m, INSITU_ERR_IO, "colormap preset path is too long: '%.200s...'",
                            spec);
    char *text;
    size_t len;
    insitu_result r = insitu__read_file(path, &text, &len, m);
    if (r != INSITU_OK)
        return r;
    insitu__msg inner;
    inner.text[0] = '\0';
    r = insitu__colormap_parse_paraview(text, len, preset, out, &inner);
    free(text);
    if (r != INSITU_OK)
        return insitu__fail(m, r, "%s: %s", path, inner.text);
    return INSITU_OK;
}

/* ------------------------------------------------------------------ evaluation */

double insitu__srgb_to_linear(double c)
{
    if (c <= 0.04045)
        return c / 12.92;
    return pow((c + 0.055) / 1.055, 2.4);
}

void insitu__colormap_free(insitu__colormap *cm)
{
    if (!cm)
        return;
    free(cm->x);
    free(cm->rgb);
    memset(cm, 0, sizeof *cm);
}

int insitu__bracket(const double *x, int n, double t)
{
    int lo = 0, hi = n - 1;
    while (hi - lo > 1) {
        int mid = (lo + hi) / 2;
        if (x[mid] <= t)
            lo = mid;
        else
            hi = mid;
    }
    return lo;
}

void insitu__colormap_eval(const insitu__colormap *cm, double t, double rgb[3])
{
    if (!cm || cm->count < 1) {
        rgb[0] = rgb[1] = rgb[2] = 1.0;
        return;
    }
    if (!(t > 0.0)) t = 0.0; /* also NaN */
    if (t > 1.0) t = 1.0;
    if (cm->count == 1) {
        memcpy(rgb, cm->rgb, 3 * sizeof(double));
        return;
    }
    int i = insitu__bracket(cm->x, cm->count, t);
    double w = cm->x[i + 1] > cm->x[i] ? (t - cm->x[i]) / (cm->x[i + 1] - cm->x[i]) : 0.0;
    for (int k = 0; k < 3; ++k)
        rgb[k] = cm->rgb[3 * i + k] * (1.0 - w) + cm->rgb[3 * (i + 1) + k] * w;
}
