/* params.c -- the params file: INI text (inih) -> insitu__config, every key checked.
 *
 * inih on Debian is built without line numbers in its handler, so the text is fed to it
 * through our own line reader, which counts lines and also sees section headers (inih never
 * reports a section that holds no keys, and [grid] alone switches the grid layer on). */
#define _POSIX_C_SOURCE 200809L
#include "params.h"
#include "params_values.h"
#include "colormap.h"
#include "util.h"

#include <ini.h>

#include <ctype.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

/* inih's section buffer (INI_MAX_SECTION, 50 bytes in ini.c, not in its header) keeps 49
 * characters of a section name and cuts the rest without saying so. */
#define INI_SECTION_MAX 49

enum { SEC_NONE, SEC_OUTPUT, SEC_CAMERA, SEC_GRID, SEC_PARTICLES, SEC_RENDER };

#define MAX_SEEN_KEYS 512

typedef struct parser {
    const char *name;          /* for messages */
    const char *base_dir;
    const char *text;
    size_t pos;
    int line;                  /* line number of the line last handed to inih */
    insitu__config *cfg;
    insitu__msg *m;
    insitu_result err;         /* first error, INSITU_OK if none */
    /* what was set explicitly, for presets, required keys and duplicates */
    char seen[MAX_SEEN_KEYS][96];
    int seen_count;
    int section_lines[6];
    int camera_position_set[INSITU__MAX_CAMERAS];
    int camera_look_at_set[INSITU__MAX_CAMERAS];
    int camera_line[INSITU__MAX_CAMERAS];
    int grid_opacity_line;
    char grid_cmap[4096];
    int grid_cmap_line;
    char particle_cmap[4096];
    int particle_cmap_line;
    int quality_set;
    insitu__render_settings explicit_render;
    unsigned render_set;       /* bit per render knob */
} parser;

enum { /* render knobs set explicitly */
    RK_STEP = 1u << 0, RK_STEP_WORLD = 1u << 1, RK_MODE = 1u << 2, RK_SORT = 1u << 3,
    RK_TERM = 1u << 4, RK_LEAF = 1u << 5, RK_DEPTH = 1u << 6, RK_FAR = 1u << 7,
    RK_PSTEP = 1u << 8, RK_TOL = 1u << 9, RK_FILTER = 1u << 10, RK_MEM = 1u << 11,
    RK_THREADS = 1u << 12, RK_LISTS = 1u << 13
};

static void errorf(parser *p, const char *section, const char *key, const char *expected,
                   const char *got)
{
    if (p->err != INSITU_OK)
        return;
    p->err = INSITU_ERR_PARAMS;
    if (key)
        insitu__fail(p->m, INSITU_ERR_PARAMS, "%s:%d: [%s] %s: expected %s, got '%s'", p->name,
                     p->line, section, key, expected, got ? got : "");
    else
        insitu__fail(p->m, INSITU_ERR_PARAMS, "%s:%d: %s", p->name, p->line, expected);
}

/* ---------------------------------------------------------------- sections */

static const char *const pixel_types[] = {"half", "float", NULL};
static const char *const compressions[] = {"none", "rle", "zips", "zip", "piz", "pxr24",
                                           "b44", "b44a", "dwaa", "dwab", NULL};
static const char *const on_errors[] = {"skip_frame", "disable", NULL};
static const char *const write_modes[] = {"foreground", "background", NULL};
static const char *const log_levels[] = {"error", "warning", "info", "debug", NULL};
static const char *const scales[] = {"linear", "log", NULL};
static const char *const qualities[] = {"draft", "balanced", "high", "reference", NULL};
static const char *const point_modes[] = {"exact", "project", "sample", NULL};
static const char *const filters[] = {"hardware", "exact", NULL};
static const char *const list_kinds[] = {"auto", "dense", "holes", NULL};

static bool pattern_ok(parser *p, const char *v)
{
    const char *s = v;
    bool has_step = false;
    while (*s) {
        if (*s == '{') {
            if (!strncmp(s, "{step}", 6)) {
                has_step = true;
                s += 6;
                continue;
            }
            if (!strncmp(s, "{camera}", 8)) {
                s += 8;
                continue;
            }
            errorf(p, "output", "pattern", "only the placeholders {step} and {camera}", v);
            return false;
        }
        if (*s == '}' || *s == '/' || *s == '%') {
            errorf(p, "output", "pattern",
                   "a file name without '/', '%' or stray braces (placeholders {step} {camera})", v);
            return false;
        }
        s++;
    }
    if (!has_step) {
        errorf(p, "output", "pattern", "a name containing {step} (frames would overwrite each other)", v);
        return false;
    }
    return true;
}

static void key_output(parser *p, const char *key, const char *v)
{
    insitu__config *c = p->cfg;
    int i;
    if (!strcmp(key, "directory")) {
        if (!*insitu__skip_ws(v) || !insitu__join_path(p->base_dir, v, c->directory, sizeof c->directory))
            errorf(p, "output", key, "a folder path (shorter than 4096 bytes)", v);
    } else if (!strcmp(key, "pattern")) {
        if (pattern_ok(p, v) && !insitu__copy_str(c->pattern, sizeof c->pattern, v))
            errorf(p, "output", key, "a pattern shorter than 512 bytes", v);
    } else if (!strcmp(key, "every")) {
        if (!insitu__parse_int(v, 1, 1000000000L, &c->every))
            errorf(p, "output", key, "an integer >= 1 (render every N steps)", v);
    } else if (!strcmp(key, "step_digits")) {
        if (!insitu__parse_int(v, 0, 20, &c->step_digits))
            errorf(p, "output", key, "an integer from 0 to 20", v);
    } else if (!strcmp(key, "pixel_type")) {
        if ((i = insitu__parse_enum(v, pixel_types)) < 0)
            errorf(p, "output", key, "half or float", v);
        else
            c->half = i == 0;
    } else if (!strcmp(key, "compression")) {
        if ((i = insitu__parse_enum(v, compressions)) < 0)
            errorf(p, "output", key, "one of none rle zips zip piz pxr24 b44 b44a dwaa dwab", v);
        else if (!insitu__exr_compression_supported((insitu__compression)i))
            errorf(p, "output", key,
                   "a compression this OpenEXR library can write (its C API lacks this one; use zip, "
                   "piz or b44)", v);
        else
            c->compression = (insitu__compression)i;
    } else if (!strcmp(key, "layers")) {
        char buf[256];
        if (!insitu__copy_str(buf, sizeof buf, v)) {
            errorf(p, "output", key, "a list of Z grid points", v);
            return;
        }
        c->layers = 0;
        char *save = NULL;
        for (char *t = strtok_r(buf, " ,\t", &save); t; t = strtok_r(NULL, " ,\t", &save)) {
            if (!strcasecmp(t, "z") || !strcasecmp(t, "depth"))
                c->layers |= INSITU__LAYER_Z;
            else if (!strcasecmp(t, "grid"))
                c->layers |= INSITU__LAYER_GRID;
            else if (!strcasecmp(t, "points") || !strcasecmp(t, "particles"))
                c->layers |= INSITU__LAYER_POINTS;
            else if (!strcasecmp(t, "none"))
                ;
            else {
                errorf(p, "output", key, "a list of Z, grid, points (or none)", v);
                return;
            }
        }
    } else if (!strcmp(key, "on_error")) {
        if ((i = insitu__parse_enum(v, on_errors)) < 0)
            errorf(p, "output", key, "skip_frame or disable", v);
        else
            c->on_error = (insitu__on_error)i;
    } else if (!strcmp(key, "write")) {
        if ((i = insitu__parse_enum(v, write_modes)) < 0)
            errorf(p, "output", key, "foreground or background", v);
        else
            c->background_write = i == 1;
    } else if (!strcmp(key, "queue")) {
        if (!insitu__parse_int(v, 1, INSITU__MAX_WRITE_QUEUE, &c->write_queue))
            errorf(p, "output", key, "an integer from 1 to 64 (frames the background writer may hold)", v);
    } else if (!strcmp(key, "log_level")) {
        if ((i = insitu__parse_enum(v, log_levels)) < 0)
            errorf(p, "output", key, "error, warning, info or debug", v);
        else
            c->log_level = i;
    } else if (!strcmp(key, "egl_device")) {
        if (!insitu__parse_int(v, 0, 1024, &c->egl_device))
            errorf(p, "output", key, "a device index >= 0", v);
    } else {
        errorf(p, "output", key,
               "a known key (directory pattern every step_digits pixel_type compression layers "
               "on_error write queue log_level egl_device)", v);
    }
}

static bool within_coord(const double v[3])
{
    return fabs(v[0]) <= INSITU__MAX_COORD && fabs(v[1]) <= INSITU__MAX_COORD && fabs(v[2]) <= INSITU__MAX_COORD;
}

static void key_camera(parser *p, int ci, const char *key, const char *v)
{
    insitu__camera *cam = &p->cfg->cameras[ci];
    char sec[80];
    snprintf(sec, sizeof sec, "camera %s", cam->name);
    double d;
    if (!strcmp(key, "position")) {
        if (!insitu__parse_vec3(v, cam->position) || !within_coord(cam->position))
            errorf(p, sec, key, "three numbers x, y, z, each within +-1e30", v);
        p->camera_position_set[ci] = 1;
    } else if (!strcmp(key, "look_at")) {
        if (!insitu__parse_vec3(v, cam->look_at) || !within_coord(cam->look_at))
            errorf(p, sec, key, "three numbers x, y, z, each within +-1e30", v);
        p->camera_look_at_set[ci] = 1;
    } else if (!strcmp(key, "up")) {
        if (!insitu__parse_vec3(v, cam->up) || !within_coord(cam->up) ||
            (cam->up[0] == 0 && cam->up[1] == 0 && cam->up[2] == 0))
            errorf(p, sec, key, "three numbers x, y, z, not all zero, each within +-1e30", v);
    } else if (!strcmp(key, "fov")) {
        if (!insitu__parse_double(v, &d) || !(d > 0 && d < 180))
            errorf(p, sec, key, "a vertical field of view in degrees, 0 < fov < 180", v);
        else
            cam->fov_deg = d;
    } else if (!strcmp(key, "width")) {
        if (!insitu__parse_int(v, 1, 16384, &cam->width))
            errorf(p, sec, key, "an integer from 1 to 16384", v);
    } else if (!strcmp(key, "height")) {
        if (!insitu__parse_int(v, 1, 16384, &cam->height))
            errorf(p, sec, key, "an integer from 1 to 16384", v);
    } else if (!strcmp(key, "orbit")) {
        if (!insitu__parse_double(v, &d) || !isfinite(d))
            errorf(p, sec, key, "degrees per step (a number)", v);
        else
            cam->orbit_deg = d;
    } else {
        errorf(p, sec, key, "a known key (position look_at up fov width height orbit)", v);
    }
}

static void key_transfer(parser *p, const char *sec, insitu__transfer *tf, char *cmap, int *cmap_line,
                         const char *key, const char *v, bool *handled)
{
    int i;
    *handled = true;
    if (!strcmp(key, "colormap")) {
        if (!*insitu__skip_ws(v) || !insitu__copy_str(cmap, 4096, insitu__skip_ws(v)))
            errorf(p, sec, key, "a built-in colormap name or a ParaView preset path.json[:Name]", v);
        *cmap_line = p->line;
    } else if (!strcmp(key, "scale")) {
        if ((i = insitu__parse_enum(v, scales)) < 0)
            errorf(p, sec, key, "linear or log", v);
        else
            tf->log_scale = i == 1;
    } else if (!strcmp(key, "range")) {
        if (!insitu__parse_range(v, &tf->range_auto, tf->range))
            errorf(p, sec, key, "auto, or two numbers lo, hi with lo < hi", v);
    } else {
        *handled = false;
    }
}

static void key_grid(parser *p, const char *key, const char *v)
{
    insitu__config *c = p->cfg;
    bool handled;
    double d;
    key_transfer(p, "grid", &c->grid_tf, p->grid_cmap, &p->grid_cmap_line, key, v, &handled);
    if (handled)
        return;
    if (!strcmp(key, "field")) {
        if (!insitu__copy_str(c->grid_field, sizeof c->grid_field, insitu__skip_ws(v)))
            errorf(p, "grid", key, "a field name shorter than 128 bytes", v);
    } else if (!strcmp(key, "opacity")) {
        p->grid_opacity_line = p->line;
        if (!insitu__parse_curve(v, &c->grid_tf))
            errorf(p, "grid", key,
                   "extinction per unit length: one number >= 0, or points t:xi, ... with t in "
                   "[0,1] non-decreasing (at most 64)", v);
    } else if (!strcmp(key, "opacity_scale")) {
        if (!strcasecmp(insitu__skip_ws(v), "auto"))
            c->grid_opacity_auto = true;
        else if (!insitu__parse_double(v, &d) || !(d >= 0) || !(d <= INSITU__MAX_EXTINCTION))
            errorf(p, "grid", key, "auto, or a number from 0 to 1e30", v);
        else
            c->grid_tf.opacity_scale = d;
    } else {
        errorf(p, "grid", key, "a known key (field colormap scale range opacity opacity_scale)", v);
    }
}

/* [particles] normalize_by = none | number | ATTRIBUTE */
static void key_normalize(parser *p, const char *v)
{
    insitu__config *c = p->cfg;
    const char *s = insitu__skip_ws(v);
    if (!strcasecmp(s, "none"))
        c->normalize = INSITU__NORMALIZE_NONE;
    else if (!strcasecmp(s, "number"))
        c->normalize = INSITU__NORMALIZE_NUMBER;
    else if (*s && insitu__copy_str(c->normalize_by, sizeof c->normalize_by, s))
        c->normalize = INSITU__NORMALIZE_ATTRIBUTE;
    else
        errorf(p, "particles", "normalize_by",
               "none, number, or the name of the attribute each kernel carries (e.g. mass; shorter "
               "than 128 bytes)", v);
}

static void key_particles(parser *p, const char *key, const char *v)
{
    insitu__config *c = p->cfg;
    bool handled;
    double d;
    int i;
    key_transfer(p, "particles", &c->particle_tf, p->particle_cmap, &p->particle_cmap_line, key, v,
                 &handled);
    if (handled)
        return;
    if (!strcmp(key, "radius_scale")) {
        if (!insitu__parse_double(v, &d) || !(d > 0) || !isfinite(d))
            errorf(p, "particles", key, "a number > 0", v);
        else
            c->radius_scale = d;
    } else if (!strcmp(key, "kappa")) {
        if (!insitu__parse_double(v, &d) || !(d >= 1e-6 && d <= 1e6))
            errorf(p, "particles", key, "a kernel sharpness from 1e-6 to 1e6", v);
        else
            c->kappa = d;
    } else if (!strcmp(key, "sigma")) {
        if (!strcasecmp(insitu__skip_ws(v), "auto"))
            c->sigma_auto = true;
        else if (!insitu__parse_double(v, &d) || !(d >= 0) || !(d <= INSITU__MAX_EXTINCTION))
            errorf(p, "particles", key, "auto, or an extinction from 0 to 1e30 (per unit length; with "
                   "normalize_by, per unit length per unit density)", v);
        else
            c->sigma = d;
    } else if (!strcmp(key, "normalize_by")) {
        key_normalize(p, v);
    } else if (!strcmp(key, "color_by")) {
        if (!insitu__copy_str(c->color_by, sizeof c->color_by, insitu__skip_ws(v)))
            errorf(p, "particles", key, "an attribute name shorter than 128 bytes", v);
    } else if (!strcmp(key, "color")) {
        double rgb[3];
        if (!insitu__parse_vec3(v, rgb) || rgb[0] < 0 || rgb[1] < 0 || rgb[2] < 0 || rgb[0] > 1 ||
            rgb[1] > 1 || rgb[2] > 1) {
            errorf(p, "particles", key, "three numbers r, g, b in [0,1] (sRGB)", v);
        } else {
            for (int k = 0; k < 3; ++k)
                c->color[k] = insitu__srgb_to_linear(rgb[k]);
        }
    } else if (!strcmp(key, "opacity_by")) {
        if (!insitu__copy_str(c->opacity_by, sizeof c->opacity_by, insitu__skip_ws(v)))
            errorf(p, "particles", key, "an attribute name shorter than 128 bytes", v);
    } else if (!strcmp(key, "opacity_by_scale")) {
        if ((i = insitu__parse_enum(v, scales)) < 0)
            errorf(p, "particles", key, "linear or log", v);
        else
            c->opacity_log = i == 1;
    } else if (!strcmp(key, "opacity_by_range")) {
        if (!insitu__parse_range(v, &c->opacity_range_auto, c->opacity_range))
            errorf(p, "particles", key, "auto, or two numbers lo, hi with lo < hi", v);
    } else {
        errorf(p, "particles", key,
               "a known key (radius_scale kappa sigma normalize_by color_by color colormap scale "
               "range opacity_by opacity_by_scale opacity_by_range)", v);
    }
}

static void key_render(parser *p, const char *key, const char *v)
{
    insitu__render_settings *r = &p->explicit_render;
    double d;
    int i;
    bool b = false;
    if (!strcmp(key, "quality")) {
        if ((i = insitu__parse_enum(v, qualities)) < 0)
            errorf(p, "render", key, "draft, balanced, high or reference", v);
        else {
            p->cfg->render.quality = (insitu__quality)i;
            p->quality_set = 1;
        }
    } else if (!strcmp(key, "step")) {
        if (!insitu__parse_double(v, &d) || !(d >= INSITU__MIN_STEP_VOXELS) || !isfinite(d))
            errorf(p, "render", key, "a ray step in voxels >= 0.01 (finer steps only cost time)", v);
        r->step_voxels = d;
        p->render_set |= RK_STEP;
    } else if (!strcmp(key, "step_world")) {
        if (!insitu__parse_double(v, &d) || !(d > 0) || !isfinite(d))
            errorf(p, "render", key, "a ray step in world units > 0", v);
        r->step_world = d;
        p->render_set |= RK_STEP_WORLD;
    } else if (!strcmp(key, "point_mode")) {
        if ((i = insitu__parse_enum(v, point_modes)) < 0)
            errorf(p, "render", key, "exact, project or sample", v);
        r->point_mode = (insitu__point_mode)i;
        p->render_set |= RK_MODE;
    } else if (!strcmp(key, "sort")) {
        if (!insitu__parse_bool(v, &b))
            errorf(p, "render", key, "true or false", v);
        r->sort = b;
        p->render_set |= RK_SORT;
    } else if (!strcmp(key, "termination")) {
        if (!insitu__parse_double(v, &d) || !(d > 0 && d <= 1))
            errorf(p, "render", key, "an opacity in (0, 1]", v);
        r->termination = d;
        p->render_set |= RK_TERM;
    } else if (!strcmp(key, "leaf_threshold")) {
        if (!strcmp(v, "auto"))
            r->leaf_threshold = 0;
        else if (!insitu__parse_int(v, 1, 1 << 20, &r->leaf_threshold))
            errorf(p, "render", key, "auto or an integer >= 1", v);
        p->render_set |= RK_LEAF;
    } else if (!strcmp(key, "particle_memory")) {
        if (!insitu__parse_double(v, &d) || !(d > 0 && d < 1e9))
            errorf(p, "render", key, "GPU bytes a particle > 0", v);
        r->particle_memory = d;
        p->render_set |= RK_MEM;
    } else if (!strcmp(key, "max_depth")) {
        if (!insitu__parse_int(v, 1, 21, &r->max_depth))
            errorf(p, "render", key, "an integer from 1 to 21", v);
        p->render_set |= RK_DEPTH;
    } else if (!strcmp(key, "far_field_distance")) {
        if (!insitu__parse_double(v, &d) || !(d >= 0))
            errorf(p, "render", key, "a distance >= 0, or inf (off)", v);
        r->far_field_distance = d;
        p->render_set |= RK_FAR;
    } else if (!strcmp(key, "particle_step")) {
        if (!insitu__parse_double(v, &d) || !(d >= INSITU__MIN_PARTICLE_STEP && d <= 2))
            errorf(p, "render", key,
                   "a fraction of the smallest radius in a leaf, from 0.001 to 2 (finer steps only cost time)", v);
        r->particle_step = d;
        p->render_set |= RK_PSTEP;
    } else if (!strcmp(key, "reference_tolerance")) {
        if (!insitu__parse_double(v, &d) || !(d > 0 && d < 1))
            errorf(p, "render", key, "a tolerance in (0, 1)", v);
        r->reference_tolerance = d;
        p->render_set |= RK_TOL;
    } else if (!strcmp(key, "filter")) {
        if ((i = insitu__parse_enum(v, filters)) < 0)
            errorf(p, "render", key, "hardware or exact", v);
        r->exact_filter = i == 1;
        p->render_set |= RK_FILTER;
    } else if (!strcmp(key, "build_threads")) {
        if (!strcasecmp(insitu__skip_ws(v), "auto"))
            r->build_threads = 0;
        else if (!insitu__parse_int(v, 1, 64, &r->build_threads))
            errorf(p, "render", key, "auto or an integer from 1 to 64", v);
        p->render_set |= RK_THREADS;
    } else if (!strcmp(key, "update_lists")) {
        if ((i = insitu__parse_enum(v, list_kinds)) < 0)
            errorf(p, "render", key, "auto, dense or holes", v);
        r->update_lists = i;
        p->render_set |= RK_LISTS;
    } else {
        errorf(p, "render", key,
               "a known key (quality step step_world point_mode sort termination leaf_threshold "
               "particle_memory max_depth far_field_distance particle_step reference_tolerance "
               "filter build_threads update_lists)", v);
    }
}

/* Section kind and camera index for a section name; -1 for unknown. */
static int section_kind(parser *p, const char *section, int *camera)
{
    if (!strcmp(section, "output")) return SEC_OUTPUT;
    if (!strcmp(section, "grid")) return SEC_GRID;
    if (!strcmp(section, "particles")) return SEC_PARTICLES;
    if (!strcmp(section, "render")) return SEC_RENDER;
    if (!strncmp(section, "camera ", 7)) {
        const char *name = insitu__skip_ws(section + 7);
        for (int i = 0; i < p->cfg->camera_count; ++i)
            if (!strcmp(p->cfg->cameras[i].name, name)) {
                *camera = i;
                return SEC_CAMERA;
            }
        return -1;
    }
    return -1;
}

static int handler(void *user, const char *section, const char *key, const char *value)
{
    parser *p = user;
    if (p->err != INSITU_OK)
        return 1;
    int cam = -1;
    int kind = section_kind(p, section, &cam);
    if (kind < 0) {
        /* Reported by the reader when it saw the header; keys before any section land here. */
        if (!section[0])
            errorf(p, NULL, NULL, "key outside any section (sections: [output] [camera NAME] [grid] "
                                  "[particles] [render])", NULL);
        return 1;
    }
    char seen[96];
    snprintf(seen, sizeof seen, "%s\n%s", section, key);
    for (int i = 0; i < p->seen_count; ++i)
        if (!strcmp(p->seen[i], seen)) {
            char what[160];
            snprintf(what, sizeof what, "[%s] %s is set twice", section, key);
            errorf(p, NULL, NULL, what, NULL);
            return 1;
        }
    if (p->seen_count < MAX_SEEN_KEYS)
        strcpy(p->seen[p->seen_count++], seen);
    switch (kind) {
    case SEC_OUTPUT: key_output(p, key, value); break;
    case SEC_CAMERA: key_camera(p, cam, key, value); break;
    case SEC_GRID: key_grid(p, key, value); break;
    case SEC_PARTICLES: key_particles(p, key, value); break;
    case SEC_RENDER: key_render(p, key, value); break;
    }
    return 1;
}

static void camera_defaults(insitu__camera *c)
{
    memset(c, 0, sizeof *c);
    c->up[1] = 1.0;
    c->fov_deg = 30.0;
    c->width = 640;
    c->height = 480;
}

/* A section header line: check it, record it, create cameras. */
static void on_section(parser *p, const char *line)
{
    const char *s = insitu__skip_ws(line) + 1;
    const char *e = strchr(s, ']');
    if (!e) {
        errorf(p, NULL, NULL, "syntax error: section header without ']'", NULL);
        return;
    }
    char name[128];
    size_t n = (size_t)(e - s);
    while (n > 0 && isspace((unsigned char)s[n - 1]))
        n--;
    while (n > 0 && isspace((unsigned char)*s)) {
        s++;
        n--;
    }
    if (n >= sizeof name) {
        errorf(p, NULL, NULL, "section name too long", NULL);
        return;
    }
    memcpy(name, s, n);
    name[n] = '\0';
    /* inih keeps section names of at most 49 bytes: "camera " and a name of 42 */
    if (n > INI_SECTION_MAX) {
        char what[300];
        bool is_cam = n > 7 && !memcmp(name, "camera", 6) && isspace((unsigned char)name[6]);
        if (is_cam)
            snprintf(what, sizeof what, "camera name '%.40s...' is %zu characters long: at most %d (with one "
                     "space after 'camera')", insitu__skip_ws(name + 6), strlen(insitu__skip_ws(name + 6)),
                     INSITU__MAX_CAMERA_NAME);
        else
            snprintf(what, sizeof what, "section name [%.40s...] is %zu characters long: at most %d", name, n,
                     INI_SECTION_MAX);
        errorf(p, NULL, NULL, what, NULL);
        return;
    }
    int cam = -1;
    if (!strncmp(name, "camera", 6) && (name[6] == '\0' || isspace((unsigned char)name[6]))) {
        const char *cname = insitu__skip_ws(name + 6);
        if (!*cname) {
            errorf(p, NULL, NULL, "[camera] needs a name: [camera NAME]", NULL);
            return;
        }

        for (const char *q = cname; *q; ++q)
            if (!(isalnum((unsigned char)*q) || *q == '_' || *q == '-' || *q == '.')) {
                char what[200];
                snprintf(what, sizeof what,
                         "camera name '%s' may hold only letters, digits, '_', '-' and '.'", cname);
                errorf(p, NULL, NULL, what, NULL);
                return;
            }
        if (section_kind(p, name, &cam) == SEC_CAMERA) {
            char what[200];
            snprintf(what, sizeof what, "[camera %s] appears twice (first at line %d)", cname,
                     p->camera_line[cam]);
            errorf(p, NULL, NULL, what, NULL);
            return;
        }
        if (p->cfg->camera_count >= INSITU__MAX_CAMERAS) {
            errorf(p, NULL, NULL, "too many cameras (at most 32)", NULL);
            return;
        }
        int i = p->cfg->camera_count++;
        camera_defaults(&p->cfg->cameras[i]);
        insitu__copy_str(p->cfg->cameras[i].name, sizeof p->cfg->cameras[i].name, cname);
        p->camera_line[i] = p->line;
        return;
    }
    int kind = section_kind(p, name, &cam);
    if (kind < 0) {
        char what[300];
        snprintf(what, sizeof what,
                 "unknown section [%s] (sections: [output] [camera NAME] [grid] [particles] [render])",
                 name);
        errorf(p, NULL, NULL, what, NULL);
        return;
    }
    if (p->section_lines[kind]) {
        char what[200];
        snprintf(what, sizeof what, "[%s] appears twice (first at line %d)", name, p->section_lines[kind]);
        errorf(p, NULL, NULL, what, NULL);
        return;
    }
    p->section_lines[kind] = p->line;
    if (kind == SEC_GRID)
        p->cfg->grid_enabled = true;
    if (kind == SEC_PARTICLES)
        p->cfg->particles_enabled = true;
}

/* inih line reader over the text: counts lines, sees section headers, refuses long lines. */
static char *reader(char *str, int num, void *stream)
{
    parser *p = stream;
    if (!p->text[p->pos])
        return NULL;
    const char *start = p->text + p->pos;
    const char *nl = strchr(start, '\n');
    size_t len = nl ? (size_t)(nl - start) + 1 : strlen(start);
    p->pos += len;
    p->line++;
    if (len >= (size_t)num) {
        char what[120];
        snprintf(what, sizeof what, "line longer than %d characters", num - 2);
        errorf(p, NULL, NULL, what, NULL);
        str[0] = '\n';
        str[1] = '\0';
        return str;
    }
    memcpy(str, start, len);
    str[len] = '\0';
    if (*insitu__skip_ws(str) == '[' && p->err == INSITU_OK)
        on_section(p, str);
    return str;
}

/* ---------------------------------------------------------------- presets and finishing */

void insitu__render_preset(insitu__quality q, insitu__render_settings *r)
{
    r->quality = q;
    r->step_world = 0.0;
    r->far_field_distance = INFINITY;
    r->max_depth = 16;
    r->reference_tolerance = 1e-5;
    /* Every preset: leaf_threshold = auto within 64 GPU bytes a particle. The leaf threshold
     * trades memory for time, and where particles are few or large the memory is small
     * however the leaves are cut (docs/params_notes.md has the figures). */
    r->leaf_threshold = 0;
    r->particle_memory = 64.0;
    switch (q) {
    case INSITU__QUALITY_DRAFT:
        /* with balanced at 3 voxels, draft must be the cheaper one */
        r->step_voxels = 5.0;
        r->point_mode = INSITU__POINTS_PROJECT;
        r->sort = false;
        r->termination = 0.98;
        r->particle_step = 0.5;
        r->exact_filter = false;
        break;
    case INSITU__QUALITY_BALANCED:
        /* Tuned on the tradeoff bench (README "Speed against accuracy"): sort off (sorting
         * cuts the ray at every particle's projection and mixing a step's particles is
         * closer to their interleaved kernels), termination 0.999 (0.99 left an error
         * floor), 3-voxel steps; docs/params_notes.md has the history and figures. */
        r->step_voxels = 3.0;
        r->point_mode = INSITU__POINTS_PROJECT;
        r->sort = false;
        r->termination = 0.999;
        r->particle_step = 0.25;
        r->exact_filter = false;
        break;
    case INSITU__QUALITY_HIGH:
    case INSITU__QUALITY_REFERENCE:
        /* termination 0.9999: at 0.999 the floor left high no more accurate than balanced
         * on the tradeoff bench's Enzo scene (docs/params_notes.md) */
        r->step_voxels = 0.5;
        r->point_mode = INSITU__POINTS_EXACT;
        r->sort = true;
        r->termination = 0.9999;
        /* leaf_threshold: auto, as every preset */
        r->particle_step = 0.125;
        r->exact_filter = true;
        break;
    }
}

static void apply_render(parser *p)
{
    insitu__render_settings *r = &p->cfg->render, *e = &p->explicit_render;
    insitu__render_preset(p->cfg->render.quality, r);
    if (p->render_set & RK_STEP) r->step_voxels = e->step_voxels;
    if (p->render_set & RK_STEP_WORLD) r->step_world = e->step_world;
    if (p->render_set & RK_MODE) r->point_mode = e->point_mode;
    if (p->render_set & RK_SORT) r->sort = e->sort;
    if (p->render_set & RK_TERM) r->termination = e->termination;
    if (p->render_set & RK_LEAF) r->leaf_threshold = e->leaf_threshold;
    if (p->render_set & RK_MEM) r->particle_memory = e->particle_memory;
    if (p->render_set & RK_DEPTH) r->max_depth = e->max_depth;
    if (p->render_set & RK_FAR) r->far_field_distance = e->far_field_distance;
    if (p->render_set & RK_PSTEP) r->particle_step = e->particle_step;
    if (p->render_set & RK_TOL) r->reference_tolerance = e->reference_tolerance;
    if (p->render_set & RK_FILTER) r->exact_filter = e->exact_filter;
    if (p->render_set & RK_THREADS) r->build_threads = e->build_threads;
    if (p->render_set & RK_LISTS) r->update_lists = e->update_lists;
}

static void transfer_defaults(insitu__transfer *tf)
{
    memset(tf, 0, sizeof *tf);
    tf->range_auto = true;
    tf->range[0] = 0.0;
    tf->range[1] = 1.0;
    tf->curve_count = 2;
    tf->curve_t[0] = 0.0;
    tf->curve_xi[0] = 0.0;
    tf->curve_t[1] = 1.0;
    tf->curve_xi[1] = 10.0;
    tf->opacity_scale = 1.0;
}

static insitu_result load_cmap(parser *p, const char *section, const char *spec, int line,
                               const char *fallback, insitu__colormap *out)
{
    insitu__msg cm;
    const char *use = spec[0] ? spec : fallback;
    insitu_result r = insitu__colormap_load(use, p->base_dir, out, &cm);
    if (r != INSITU_OK)
        return insitu__fail(p->m, r, "%s:%d: [%s] colormap: %s", p->name, line, section, cm.text);
    return INSITU_OK;
}

static insitu_result finish(parser *p)
{
    insitu__config *c = p->cfg;
    for (int i = 0; i < c->camera_count; ++i) {
        if (!p->camera_position_set[i] || !p->camera_look_at_set[i])
            return insitu__fail(p->m, INSITU_ERR_PARAMS, "%s:%d: [camera %s]: missing required key %s",
                                p->name, p->camera_line[i], c->cameras[i].name,
                                !p->camera_position_set[i] ? "position" : "look_at");
        insitu__camera *cam = &c->cameras[i];
        double dx = cam->position[0] - cam->look_at[0], dy = cam->position[1] - cam->look_at[1],
               dz = cam->position[2] - cam->look_at[2];
        double l = sqrt(dx * dx + dy * dy + dz * dz);
        double ul = sqrt(cam->up[0] * cam->up[0] + cam->up[1] * cam->up[1] + cam->up[2] * cam->up[2]);
        double cr = fabs((dy * cam->up[2] - dz * cam->up[1]) * (dy * cam->up[2] - dz * cam->up[1]) +
                         (dz * cam->up[0] - dx * cam->up[2]) * (dz * cam->up[0] - dx * cam->up[2]) +
                         (dx * cam->up[1] - dy * cam->up[0]) * (dx * cam->up[1] - dy * cam->up[0]));
        if (!(l > 0))
            return insitu__fail(p->m, INSITU_ERR_PARAMS, "%s:%d: [camera %s]: position equals look_at",
                                p->name, p->camera_line[i], cam->name);
        if (!(sqrt(cr) > 1e-9 * l * ul))
            return insitu__fail(p->m, INSITU_ERR_PARAMS,
                                "%s:%d: [camera %s]: up is parallel to the viewing direction",
                                p->name, p->camera_line[i], cam->name);
    }
    if (c->camera_count == 0)
        return insitu__fail(p->m, INSITU_ERR_PARAMS, "%s: no camera: add a [camera NAME] section "
                            "with at least position and look_at", p->name);
    if (!c->grid_enabled && !c->particles_enabled)
        return insitu__fail(p->m, INSITU_ERR_PARAMS,
                            "%s: nothing to render: add a [grid] or a [particles] section", p->name);
    if (c->camera_count > 1 && !strstr(c->pattern, "{camera}"))
        return insitu__fail(p->m, INSITU_ERR_PARAMS,
                            "%s:%d: [output] pattern: expected {camera} in the pattern with %d "
                            "cameras, got '%s'", p->name, p->section_lines[SEC_OUTPUT],
                            c->camera_count, c->pattern);
    if (c->grid_tf.log_scale && !c->grid_tf.range_auto && !(c->grid_tf.range[0] > 0))
        return insitu__fail(p->m, INSITU_ERR_PARAMS,
                            "%s:%d: [grid] range: expected lo > 0 with scale = log, got %g",
                            p->name, p->section_lines[SEC_GRID], c->grid_tf.range[0]);
    if (c->particle_tf.log_scale && !c->particle_tf.range_auto && !(c->particle_tf.range[0] > 0))
        return insitu__fail(p->m, INSITU_ERR_PARAMS,
                            "%s:%d: [particles] range: expected lo > 0 with scale = log, got %g",
                            p->name, p->section_lines[SEC_PARTICLES], c->particle_tf.range[0]);
    if (c->grid_enabled) {
        double most = 0;
        for (int i = 0; i < c->grid_tf.curve_count; ++i)
            most = fmax(most, c->grid_tf.curve_xi[i]);
        if (!(most * c->grid_tf.opacity_scale <= INSITU__MAX_EXTINCTION))
            return insitu__fail(p->m, INSITU_ERR_PARAMS,
                                "%s:%d: [grid] opacity: expected an extinction per unit length (times "
                                "opacity_scale %g) up to 1e30 (the GPU computes in float), got %g",
                                p->name, p->grid_opacity_line ? p->grid_opacity_line : p->section_lines[SEC_GRID],
                                c->grid_tf.opacity_scale, most);
    }
    apply_render(p);
    insitu_result r;
    if (c->grid_enabled &&
        (r = load_cmap(p, "grid", p->grid_cmap, p->grid_cmap_line, "viridis", &c->grid_tf.cmap)))
        return r;
    if (c->particles_enabled && c->color_by[0] &&
        (r = load_cmap(p, "particles", p->particle_cmap, p->particle_cmap_line, "plasma",
                       &c->particle_tf.cmap)))
        return r;
    return INSITU_OK;
}

insitu_result insitu__config_parse(const char *text, const char *name, const char *base_dir,
                                   insitu__config *cfg, insitu__msg *m)
{
    return insitu__config_parse_n(text, text ? strlen(text) : 0, name, base_dir, cfg, m);
}

insitu_result insitu__config_parse_n(const char *text, size_t len, const char *name, const char *base_dir,
                                     insitu__config *cfg, insitu__msg *m)
{
    memset(cfg, 0, sizeof *cfg);
    if (!text)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "params text is NULL");
    if (len > INSITU__MAX_PARAMS_BYTES)
        return insitu__fail(m, INSITU_ERR_PARAMS, "%s: %zu bytes of params: at most %zu (1 MiB)",
                            name ? name : "<params>", len, INSITU__MAX_PARAMS_BYTES);
    const char *nul = memchr(text, '\0', len);
    if (nul) {
        int line = 1;
        for (const char *q = text; q < nul; ++q)
            line += *q == '\n';
        return insitu__fail(m, INSITU_ERR_PARAMS, "%s:%d: a NUL byte (at byte %zu): a params file is text",
                            name ? name : "<params>", line, (size_t)(nul - text));
    }
    parser *p = calloc(1, sizeof *p);
    if (!p)
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory parsing params");
    p->name = name ? name : "<params>";
    p->base_dir = base_dir ? base_dir : "";
    p->text = text;
    p->cfg = cfg;
    p->m = m;
    /* defaults, applied here and nowhere else */
    insitu__join_path(p->base_dir, "frames", cfg->directory, sizeof cfg->directory);
    strcpy(cfg->pattern, "{camera}_{step}.exr");
    cfg->every = 1;
    cfg->step_digits = 6;
    cfg->half = true;
    cfg->compression = INSITU__COMPRESS_ZIP;
    cfg->write_queue = 2;
    cfg->log_level = -1;
    cfg->egl_device = -1;
    transfer_defaults(&cfg->grid_tf);
    transfer_defaults(&cfg->particle_tf);
    cfg->radius_scale = 1.0;
    cfg->kappa = 4.0;
    cfg->sigma = 50.0;
    cfg->color[0] = cfg->color[1] = cfg->color[2] = 1.0;
    cfg->opacity_range_auto = true;
    cfg->opacity_range[1] = 1.0;
    cfg->render.quality = INSITU__QUALITY_BALANCED;
    insitu__copy_str(cfg->source_name, sizeof cfg->source_name, p->name);

    int rc = ini_parse_stream(reader, p, handler, p);
    insitu_result r = p->err;
    if (r == INSITU_OK && rc > 0) {
        r = insitu__fail(m, INSITU_ERR_PARAMS,
                         "%s:%d: syntax error: expected '[section]', 'key = value' or a comment",
                         p->name, rc);
    } else if (r == INSITU_OK && rc < 0) {
        r = insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "%s: out of memory in the INI parser", p->name);
    }
    if (r == INSITU_OK)
        r = finish(p);
    if (r == INSITU_OK) {
        size_t n = strlen(text);
        cfg->params_text = malloc(n + 1);
        if (!cfg->params_text)
            r = insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory copying params");
        else
            memcpy(cfg->params_text, text, n + 1);
    }
    free(p);
    if (r != INSITU_OK)
        insitu__config_free(cfg);
    return r;
}

void insitu__config_free(insitu__config *cfg)
{
    if (!cfg)
        return;
    insitu__colormap_free(&cfg->grid_tf.cmap);
    insitu__colormap_free(&cfg->particle_tf.cmap);
    free(cfg->params_text);
    cfg->params_text = NULL;
}

bool insitu__expand_pattern(const char *pattern, const char *camera, int64_t step, int digits,
                            char *out, size_t n)
{
    size_t o = 0;
    for (const char *s = pattern; *s;) {
        char num[48];
        const char *ins = NULL;
        size_t adv = 1;
        if (!strncmp(s, "{step}", 6)) {
            /* digits is 0..20, a trusted int: the format string is a literal. */
            snprintf(num, sizeof num, "%0*lld", digits, (long long)step);
            ins = num;
            adv = 6;
        } else if (!strncmp(s, "{camera}", 8)) {
            ins = camera;
            adv = 8;
        }
        if (ins) {
            size_t l = strlen(ins);
            if (o + l >= n)
                return false;
            memcpy(out + o, ins, l);
            o += l;
        } else {
            if (o + 1 >= n)
                return false;
            out[o++] = *s;
        }
        s += adv;
    }
    if (o >= n)
        return false;
    out[o] = '\0';
    return true;
}
