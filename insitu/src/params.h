/* params.h -- the params file (inih) -> insitu__config (params.c; its value parsers are
 * params_values.c). Never installed. */
#ifndef INSITU_PARAMS_H
#define INSITU_PARAMS_H

#include "transfer.h"
#include "camera.h"
#include "exr_writer.h"

typedef enum insitu__point_mode {
    INSITU__POINTS_EXACT = 0,
    INSITU__POINTS_PROJECT = 1,
    INSITU__POINTS_SAMPLE = 2
} insitu__point_mode;

/* [particles] normalize_by: none (sigma is every kernel's peak extinction), number (each
 * kernel integrates to sigma: the layer is sigma times the number density), or an attribute
 * (each integrates to sigma times the particle's value: with mass, the SPH density). */
typedef enum insitu__normalize {
    INSITU__NORMALIZE_NONE = 0,
    INSITU__NORMALIZE_NUMBER = 1,
    INSITU__NORMALIZE_ATTRIBUTE = 2
} insitu__normalize;

typedef enum insitu__quality {
    INSITU__QUALITY_DRAFT = 0,
    INSITU__QUALITY_BALANCED = 1,
    INSITU__QUALITY_HIGH = 2,
    INSITU__QUALITY_REFERENCE = 3
} insitu__quality;


enum { /* extra EXR layers, bit mask */
    INSITU__LAYER_Z = 1,
    INSITU__LAYER_GRID = 2,
    INSITU__LAYER_POINTS = 4
};

typedef enum insitu__on_error {
    INSITU__ON_ERROR_SKIP_FRAME = 0,
    INSITU__ON_ERROR_DISABLE = 1
} insitu__on_error;

/* Bounds on the work a step may do (README "Reliability"): the finest [render] step and
 * particle_step the parser takes, and the most grid samples a ray may need to cross the scene
 * (checked at each due step, when the grid's size is known, for step and step_world). */
#define INSITU__MIN_STEP_VOXELS 0.01
#define INSITU__MIN_PARTICLE_STEP 0.001
#define INSITU__MAX_RAY_SAMPLES 65536.0
/* The most frames [output] queue lets the background writer hold. */
#define INSITU__MAX_WRITE_QUEUE 64

typedef struct insitu__render_settings {
    insitu__quality quality;
    double step_voxels;        /* ray step in units of the smallest grid spacing */
    double step_world;         /* > 0: absolute ray step in world units, overrides step_voxels */
    insitu__point_mode point_mode;
    bool sort;                 /* composite particles within a leaf in ray order */
    double termination;        /* stop a ray once its opacity exceeds this */
    int leaf_threshold;        /* 0: auto (insitu__octree_build_auto, within particle_memory) */
    double particle_memory;    /* auto's budget: GPU bytes a particle (at least 4 MiB in all) */
    int max_depth;
    double far_field_distance; /* INFINITY: off */
    double particle_step;      /* sample-mode step as a fraction of the leaf's smallest radius */
    double reference_tolerance;/* quality = reference: CPU renderer's tolerance */
    bool exact_filter;         /* trilinear in the shader from texelFetch (no 8-bit weights) */
    int build_threads;         /* octree build threads; 0: auto (no preset sets it) */
    int update_lists;          /* how updates edit leaf lists: 0 auto, 1 dense, 2 holes */
} insitu__render_settings;

typedef struct insitu__config {
    /* [output] */
    char directory[4096];      /* resolved */
    char pattern[512];         /* with {step} and {camera} */
    int every;                 /* render every N steps (step % every == 0) */
    int step_digits;           /* zero padding of {step} */
    bool half;                 /* HALF (true) or FLOAT colour channels */
    insitu__compression compression;
    unsigned layers;           /* INSITU__LAYER_* */
    insitu__on_error on_error;
    bool background_write;     /* write = background: a writer thread encodes and writes */
    int write_queue;           /* queue: frames that writer may hold (queued or being written) */
    int log_level;             /* -1: unset (use desc) */
    int egl_device;            /* -1: unset (INSITU_EGL_DEVICE or 0) */
    /* [camera NAME] */
    int camera_count;
    insitu__camera cameras[INSITU__MAX_CAMERAS];
    /* [grid] */
    bool grid_enabled;
    char grid_field[128];
    insitu__transfer grid_tf;
    /* [particles] */
    bool particles_enabled;
    double radius_scale;
    double kappa;
    double sigma;              /* peak extinction per unit length at a particle's centre */
    char color_by[128];        /* "" : constant colour */
    double color[3];           /* linear RGB when color_by is empty */
    insitu__transfer particle_tf;  /* colormap + range/scaling of color_by; curve unused */
    char opacity_by[128];      /* "" : none; else sigma *= t(opacity attribute) */
    bool opacity_log;
    bool opacity_range_auto;
    double opacity_range[2];
    /* [particles] normalize_by and sigma = auto, [grid] opacity_scale = auto (scene.c) */
    insitu__normalize normalize;   /* what each kernel carries: sigma_p = sigma q_p / (r_p^3 I) */
    char normalize_by[128];    /* the attribute q_p is read from, with INSITU__NORMALIZE_ATTRIBUTE */
    bool sigma_auto;           /* sigma still to be picked (at the first step with particles) */
    bool grid_opacity_auto;    /* [grid] opacity_scale still to be picked (first grid step) */
    /* [render] */
    insitu__render_settings render;
    /* the text that made it, written into every frame's header */
    char *params_text;
    char source_name[4096];    /* path or params_name, for messages */
} insitu__config;

/* Parses params text. `name` is used in messages ("name:line: ..."), `base_dir` resolves
 * relative paths. Every key is checked: unknown section or key, bad value, missing required
 * key give INSITU_ERR_PARAMS with "name:line: [section] key: expected ..., got '...'".
 * On success *cfg owns params_text (a copy) and the colormaps; free with insitu__config_free. */
insitu_result insitu__config_parse(const char *text, const char *name, const char *base_dir,
                                   insitu__config *cfg, insitu__msg *m);
/* The same for len bytes at text (text[len] must be '\0'): a NUL byte within them and more
 * than INSITU__MAX_PARAMS_BYTES are refused. */
insitu_result insitu__config_parse_n(const char *text, size_t len, const char *name, const char *base_dir,
                                     insitu__config *cfg, insitu__msg *m);
void insitu__config_free(insitu__config *cfg);
/* Expands an [output] pattern: {step} (zero padded to `digits`) and {camera}; no other
 * braces (the parser rejects them). The pattern is never used as a printf format.
 * false if the result does not fit in n bytes. */
bool insitu__expand_pattern(const char *pattern, const char *camera, int64_t step, int digits,
                            char *out, size_t n);
/* Applies a quality preset's knobs to r (called before explicit keys override them). */
void insitu__render_preset(insitu__quality q, insitu__render_settings *r);

#endif /* INSITU_PARAMS_H */
