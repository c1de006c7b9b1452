/* internal.h -- interfaces between insitu's subsystems. Never installed. */
#ifndef INSITU_INTERNAL_H
#define INSITU_INTERNAL_H

#include "insitu.h"

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define INSITU__PI 3.14159265358979323846

/* ------------------------------------------------------------------ messages (util.c) */

typedef struct insitu__msg {
    char text[2048];
} insitu__msg;

/* printf-style into m->text (truncating). Returns `r` so callers can write
 * `return insitu__fail(m, INSITU_ERR_IO, "cannot open %s", path);`. Only ever called with
 * literal format strings: user text (patterns, names) goes in as %s arguments. */
insitu_result insitu__fail(insitu__msg *m, insitu_result r, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

/* Overflow-checked a*b into *out; false on overflow. */
bool insitu__mul_size(size_t a, size_t b, size_t *out);
/* Monotonic clock in milliseconds. */
double insitu__now_ms(void);
/* Reads a whole file into a NUL-terminated malloc'd buffer. */
insitu_result insitu__read_file(const char *path, char **text, size_t *len, insitu__msg *m);
/* dir + "/" + rel unless rel is absolute or dir is empty; into out (size n). false if too long. */
bool insitu__join_path(const char *dir, const char *rel, char *out, size_t n);

/* Fault injection, for tests only (tests/test_robust.c, gl_faults): makes one EGL or GL stage
 * fail the way a driver does, so the paths that turn such failures into results and on_error
 * behaviour run on a driver that never fails. Per thread, so one test's fault is never seen
 * by another thread's context; the library itself never sets it. Where it can, the fault is
 * real (an EGL context request the driver refuses, GLSL the compiler or linker rejects);
 * GL_OUT_OF_MEMORY is reported by the upload checks as glGetError would (tests/test_robust.c
 * huge_frame gets a real one from llvmpipe under an address-space limit). */
typedef enum insitu__fault {
    INSITU__FAULT_NONE = 0,
    INSITU__FAULT_CONTEXT_REFUSED = 1, /* eglCreateContext is asked for OpenGL 9.9 */
    INSITU__FAULT_SHADER_COMPILE = 2,  /* the fragment shader gets an #error line */
    INSITU__FAULT_SHADER_LINK = 3,     /* the program gets two fragment shaders with main() */
    INSITU__FAULT_GL_OUT_OF_MEMORY = 4 /* GL checks after allocations see GL_OUT_OF_MEMORY */
} insitu__fault;
void insitu__set_fault(insitu__fault f);
insitu__fault insitu__fault_now(void);

/* ------------------------------------------------------------------ colormaps (colormap.c) */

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
/* sRGB transfer function decode, per component. */
double insitu__srgb_to_linear(double c);
/* Names of the built-ins, NULL-terminated, for messages and docs. */
extern const char *const insitu__builtin_colormaps[];

/* ------------------------------------------------------------------ transfer (transfer.c) */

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

/* ------------------------------------------------------------------ cameras (camera.c) */

#define INSITU__MAX_CAMERAS 32

typedef struct insitu__camera {
    char name[64];
    double position[3];
    double look_at[3];
    double up[3];
    double fov_deg;            /* vertical field of view */
    int width, height;
    double orbit_deg;          /* degrees per step about the axis through look_at along up */
} insitu__camera;

/* A camera placed for one step: orthonormal right/up/forward (right-handed world; forward
 * points from the eye to look_at; image x goes along right, image y down against up). */
typedef struct insitu__view {
    double eye[3], right[3], up[3], forward[3];
    double tan_half_fov;       /* vertical */
    double aspect;             /* width / height */
    int width, height;
    double near_plane, far_plane; /* for worldToNDC only */
} insitu__view;

/* Places camera c for `step` (orbit angle = orbit_deg * step). */
void insitu__camera_view(const insitu__camera *c, int64_t step, insitu__view *v);
/* Unit direction of the ray through image point (px, py): pixel (i, j) has its centre at
 * (i + 0.5, j + 0.5), row j = 0 at the top of the image. */
void insitu__view_ray(const insitu__view *v, double px, double py, double dir[3]);
/* worldToCamera and worldToNDC as Imath M44f stores them (row-vector convention,
 * p' = p * M, translation in m[12..14]), the form EXR compositing tools read. The camera
 * space is OpenEXR's/Imath's: x right, y up, looking down -z. */
void insitu__view_matrices(const insitu__view *v, float world_to_camera[16], float world_to_ndc[16]);

/* ------------------------------------------------------------------ configuration (params.c) */

typedef enum insitu__point_mode {
    INSITU__POINTS_EXACT = 0,
    INSITU__POINTS_PROJECT = 1,
    INSITU__POINTS_SAMPLE = 2
} insitu__point_mode;

typedef enum insitu__quality {
    INSITU__QUALITY_DRAFT = 0,
    INSITU__QUALITY_BALANCED = 1,
    INSITU__QUALITY_HIGH = 2,
    INSITU__QUALITY_REFERENCE = 3
} insitu__quality;

typedef enum insitu__compression {
    INSITU__COMPRESS_NONE = 0, INSITU__COMPRESS_RLE, INSITU__COMPRESS_ZIPS,
    INSITU__COMPRESS_ZIP, INSITU__COMPRESS_PIZ, INSITU__COMPRESS_PXR24,
    INSITU__COMPRESS_B44, INSITU__COMPRESS_B44A, INSITU__COMPRESS_DWAA, INSITU__COMPRESS_DWAB
} insitu__compression;

enum { /* extra EXR layers, bit mask */
    INSITU__LAYER_Z = 1,
    INSITU__LAYER_GRID = 2,
    INSITU__LAYER_POINTS = 4
};

typedef enum insitu__on_error {
    INSITU__ON_ERROR_SKIP_FRAME = 0,
    INSITU__ON_ERROR_DISABLE = 1
} insitu__on_error;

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
void insitu__config_free(insitu__config *cfg);
/* Expands an [output] pattern: {step} (zero padded to `digits`) and {camera}; no other
 * braces (the parser rejects them). The pattern is never used as a printf format.
 * false if the result does not fit in n bytes. */
bool insitu__expand_pattern(const char *pattern, const char *camera, int64_t step, int digits,
                            char *out, size_t n);
/* Applies a quality preset's knobs to r (called before explicit keys override them). */
void insitu__render_preset(insitu__quality q, insitu__render_settings *r);

/* ------------------------------------------------------------------ EXR (exr_writer.c) */

#define INSITU__EXR_MAX_CHANNELS 16

typedef struct insitu__exr_channel {
    const char *name;          /* "R", "G", "B", "A", "Z", "grid.R", ... */
    const float *data;         /* width*height values, row 0 at the top of the image */
    bool force_float;          /* write as FLOAT even when the image is half (Z) */
} insitu__exr_channel;

typedef struct insitu__exr_image {
    int width, height;
    int channel_count;
    insitu__exr_channel channels[INSITU__EXR_MAX_CHANNELS];
    bool half;
    insitu__compression compression;
    int64_t step;
    double time;
    bool has_matrices;
    float world_to_camera[16];
    float world_to_ndc[16];
    const char *params_text;   /* may be NULL */
    const char *camera_name;   /* may be NULL */
} insitu__exr_image;

/* Writes img to `path`: to a temporary file in the same folder, then rename(2). On any failure
 * the temporary file is removed, `path` is untouched, and a message names the cause.
 * Attributes: "insitu.step" (int, and "insitu.stepString" when it does not fit an int),
 * "insitu.time" (double), "worldToCamera", "worldToNDC" (m44f), "insitu.params" (string),
 * "insitu.camera" (string), "software". Premultiplied alpha, as EXR requires. */
insitu_result insitu__exr_write(const char *path, const insitu__exr_image *img, insitu__msg *m);
/* Whether the OpenEXR library in use can write compression c, found by encoding a tiny image
 * in memory (OpenEXRCore 3.1 cannot write DWAA/DWAB: insitu__exr_write then fails with
 * INSITU_ERR_EXR). For checking a params file before the first frame. */
bool insitu__exr_compression_supported(insitu__compression c);

/* Reading back, for tests: every channel as float. */
typedef struct insitu__exr_readback {
    int width, height;
    int channel_count;
    char channel_names[INSITU__EXR_MAX_CHANNELS * 2][32];
    float *channel_data[INSITU__EXR_MAX_CHANNELS * 2];   /* malloc'd, width*height, top row first */
    int channel_is_half[INSITU__EXR_MAX_CHANNELS * 2];
    int64_t step;
    double time;
    float world_to_camera[16], world_to_ndc[16];
    char *params_text;         /* malloc'd or NULL */
    char *camera_name;         /* malloc'd or NULL */
    insitu__compression compression;
} insitu__exr_readback;
insitu_result insitu__exr_read(const char *path, insitu__exr_readback *out, insitu__msg *m);
void insitu__exr_readback_free(insitu__exr_readback *rb);
/* The channel named `name`, or NULL. */
const float *insitu__exr_find(const insitu__exr_readback *rb, const char *name);

/* ------------------------------------------------------------------ scenes */

/* A grid as the renderers see it. */
typedef struct insitu__grid_view {
    int64_t dims[3];
    double origin[3];
    double spacing[3];
    insitu_dtype dtype;
    const void *values;
} insitu__grid_view;

/* Particles resolved to what the model needs, in double, world coordinates. Built by the
 * context from insitu_particles + [particles] (radius_scale, sigma * opacity attribute,
 * colour from the colour attribute through the particle colormap, sRGB-decoded). */
typedef struct insitu__particle_set {
    size_t count;
    double *pos;               /* 3 * count */
    double *radius;            /* count, > 0 */
    double *sigma;             /* count, peak extinction per unit length */
    double *rgb;               /* 3 * count, linear RGB */
    int64_t *ids;              /* count or NULL */
    double kappa;
} insitu__particle_set;

/* ------------------------------------------------------------------ reference (reference.c) */

/* The independent double-precision CPU renderer. It integrates
 *   dT/ds = -(xi_g + sum_p xi_p) T,   dC/ds = (xi_g c_g + sum_p xi_p c_p) T
 * along each ray to `tolerance`, with no code shared with the GPU path's integration. */
typedef struct insitu__ref_scene {
    const insitu__grid_view *grid;         /* NULL: no grid layer */
    const insitu__transfer *grid_tf;       /* with its range set */
    const insitu__particle_set *particles; /* NULL or count 0: no particles */
    double tolerance;                      /* absolute, on each RGBA component; e.g. 1e-6 */
} insitu__ref_scene;

/* Integrates one ray (origin o, unit direction d, from s = 0 to infinity).
 * rgba: premultiplied colour and opacity. grid_rgba (may be NULL): the grid's share of it
 * (the points' share is rgba - grid_rgba). depth (may be NULL): distance along the ray where
 * the opacity first exceeds 0.5, or INFINITY. */
void insitu__reference_ray(const insitu__ref_scene *scene, const double o[3], const double d[3],
                           double rgba[4], double grid_rgba[4], double *depth);
/* Renders a whole view into rgba (4 floats per pixel, row 0 at the top); grid_rgba and depth
 * may be NULL. Uses up to `threads` threads (<= 0: all cores). */
insitu_result insitu__reference_render(const insitu__ref_scene *scene, const insitu__view *view,
                                       int threads, float *rgba, float *grid_rgba, float *depth,
                                       insitu__msg *m);

/* ------------------------------------------------------------------ octree (octree.c) */

/* CPU point octree (DESIGN.md "The octree"). The root box is a cube fitted to the particles'
 * spheres, kept in double; a particle is inserted into every node its sphere overlaps;
 * nodes split until they hold at most leaf_threshold particles or reach max_depth. */
typedef struct insitu__octree insitu__octree;

typedef struct insitu__octree_stats {
    size_t nodes, internal_nodes, leaves, empty_leaves;
    size_t point_entries;      /* sum over leaves of their particle counts */
    int depth;                 /* deepest leaf */
    size_t max_leaf_count;
    /* The entry words (GPU entry buffer) and those the leaves hold reserved: the rest are
     * reservations given up and not yet taken again (octree.c, REUSE). */
    size_t entry_words, reserved_words;
} insitu__octree_stats;

/* GPU encoding (filled by insitu__octree_encode); the layout is documented in octree.c. */
typedef struct insitu__octree_gpu {
    uint32_t *nodes;  size_t node_words;   /* uvec2 per child slot, 8 slots per internal node */
    uint32_t *entries; size_t entry_count; /* particle indices, per-leaf lists */
    double root_min[3];                    /* root cube, double */
    double root_size;
} insitu__octree_gpu;

/* One leaf: its depth (root = 0; the root is always internal), its integer cell coordinates
 * at that depth (0 .. 2^depth - 1 per axis, x/y/z) and its particles (ascending indices). */
typedef struct insitu__octree_leaf {
    int depth;
    uint32_t coord[3];
    size_t count;
    const uint32_t *particles;
} insitu__octree_leaf;
typedef void (*insitu__leaf_fn)(void *user, const insitu__octree_leaf *leaf);
/* Calls fn for every non-empty leaf of the CPU tree. */
void insitu__octree_for_each_leaf(const insitu__octree *t, insitu__leaf_fn fn, void *user);
/* Decodes a GPU encoding back into leaves (tests use it on buffers read back from GL).
 * Fails with a message if the encoding is malformed (index out of range, cycles). */
insitu_result insitu__octree_gpu_for_each_leaf(const uint32_t *nodes, size_t node_words,
                                               const uint32_t *entries, size_t entry_count,
                                               insitu__leaf_fn fn, void *user, insitu__msg *m);

insitu_result insitu__octree_build(const insitu__particle_set *ps, int leaf_threshold, int max_depth,
                                   insitu__octree **out, insitu__msg *m);
/* The same build on up to `threads` threads (0: insitu__octree_auto_threads()), started and
 * joined inside the call; the tree is identical for every thread count. Fewer threads run
 * where the particles are few (about 20,000 a thread) or a thread cannot be started; out of
 * memory in a thread leaves its work to the calling thread. */
insitu_result insitu__octree_build_threads(const insitu__particle_set *ps, int leaf_threshold,
                                           int max_depth, int threads, insitu__octree **out,
                                           insitu__msg *m);
/* The same with flags: INSITU__BUILD_SLACK reserves each leaf the room of its list rewritten
 * with holes (octree.c, LEAF SLACK; an eighth more entry words), so that the first update
 * after the build edits its lists in place. For a tree that will be updated. */
enum { INSITU__BUILD_SLACK = 1u };
insitu_result insitu__octree_build_flags(const insitu__particle_set *ps, int leaf_threshold,
                                         int max_depth, int threads, unsigned flags,
                                         insitu__octree **out, insitu__msg *m);
/* The same build in the memory of *old, a tree no longer wanted (octree.c, BUILD REUSE):
 * once the particles passed validation, *old is consumed whatever the result (its node and
 * entry arrays become the new tree's, the rest is freed; *old = NULL); particles that fail
 * validation leave it untouched. The tree is the same as insitu__octree_build_flags'. */
insitu_result insitu__octree_build_reuse(const insitu__particle_set *ps, int leaf_threshold,
                                         int max_depth, int threads, unsigned flags,
                                         insitu__octree **old, insitu__octree **out, insitu__msg *m);
/* Memory for large arrays written soon after (octree.c, big_malloc): from 2 MiB on, aligned
 * to 2 MiB and asked for transparent huge pages (one page fault per 2 MiB instead of 512).
 * insitu__big_realloc grows such a block (or any malloc'd one; NULL: a new one). free() frees
 * them. */
void *insitu__big_malloc(size_t bytes);
void *insitu__big_realloc(void *p, size_t bytes);
/* Whether t was built in an old tree's arrays (insitu__octree_build_reuse). */
bool insitu__octree_reused(const insitu__octree *t);
/* The CPUs in the calling thread's affinity mask (sched_getaffinity), at most 8; 1 where
 * that cannot be found. */
int insitu__octree_auto_threads(void);
void insitu__octree_free(insitu__octree **t);
/* Whether t was built with INSITU__BUILD_SLACK. */
bool insitu__octree_slack(const insitu__octree *t);
/* The threads its updates run on (its build's, at most 8). */
int insitu__octree_threads(const insitu__octree *t);
/* Runs fn(ctx, id) for id = 0 .. k-1 at once, 0 on the calling thread, with every signal
 * blocked in the others, and returns k when all have returned: want (at most 64), or fewer
 * when a thread could not be started, so fn must take its work in pieces from a shared
 * counter (octree.c's run_parallel). */
typedef void (*insitu__par_fn)(void *ctx, int id);
int insitu__run_parallel(int want, insitu__par_fn fn, void *ctx);
/* fn(ctx, k) for the pieces k = 0 .. count-1, each once, on up to `threads` threads
 * (insitu__run_parallel; whichever asks next takes the next piece). */
typedef void (*insitu__piece_fn)(void *ctx, size_t k);
void insitu__run_pieces(int threads, size_t count, insitu__piece_fn fn, void *ctx);
/* The room a renderer gives its node or entry buffer of `bytes` beyond them when the tree has
 * the slack (render_gl.c: growing a buffer copies it into one twice its size). Neither is
 * counted in insitu__octree_build_auto's budget. */
static inline size_t insitu__update_room(size_t bytes)
{
    return bytes / 16 + 65536;
}
/* leaf_threshold = auto: the smallest of 8, 16, 32, 64 whose tree (node and entry words,
 * 4 bytes each, the packed tree's: without the slack of INSITU__BUILD_SLACK) fits tree_budget
 * bytes, else 64. Built once at 8, the sizes at the others computed from that tree
 * (insitu__octree_sizes_at), then built again at the pick unless it is 8, on `threads`
 * (insitu__octree_build_flags, with `flags`). *tree_bytes: the picked tree's bytes. The pick
 * is insitu__octree_threshold(*out). */
insitu_result insitu__octree_build_auto(const insitu__particle_set *ps, int max_depth,
                                        size_t tree_budget, int threads, unsigned flags,
                                        insitu__octree **out, size_t *tree_bytes, insitu__msg *m);
/* What a fresh build at leaf_threshold (>= t's own; t a fresh build) would have: node words
 * and entry words (insitu__octree_gpu_sizes of that build); zeros if the threshold is below
 * t's. */
void insitu__octree_sizes_at(const insitu__octree *t, int leaf_threshold, size_t *node_words,
                             size_t *entry_words);
int insitu__octree_threshold(const insitu__octree *t);
void insitu__octree_get_stats(const insitu__octree *t, insitu__octree_stats *s);
void insitu__octree_root(const insitu__octree *t, double min[3], double *size);
insitu_result insitu__octree_encode(const insitu__octree *t, insitu__octree_gpu *gpu, insitu__msg *m);
/* The checks of insitu__octree_encode alone (32-bit slot indices and offsets, leaf counts
 * below 2^30): a tree that passes can be uploaded from insitu__octree_encode_nodes and
 * insitu__octree_entries without a copy of its entries. */
insitu_result insitu__octree_check_encodable(const insitu__octree *t, insitu__msg *m);
void insitu__octree_gpu_free(insitu__octree_gpu *gpu);

/* ------------------------------------------------------------------ incremental update */

/* A range of 32-bit words in one of the GPU buffers. */
typedef struct insitu__word_range {
    size_t first, count;
} insitu__word_range;

/* What one insitu__octree_update did. The ranges are owned by the tree and valid until its
 * next update, rebuild or free. */
typedef struct insitu__octree_delta {
    bool updated;              /* false: the tree was left as it was and must be rebuilt */
    const char *reason;        /* why not updated (static text), or NULL */
    size_t changed;            /* particles whose centre or radius changed, born or died */
    size_t moved;              /* of those, the ones whose set of overlapped leaves changed */
    size_t node_words, entry_words;  /* sizes of the GPU encoding after the update */
    const insitu__word_range *node_ranges;   /* words of the node buffer that changed */
    size_t node_range_count;
    const insitu__word_range *entry_ranges;  /* words of the entry buffer that changed */
    size_t entry_range_count;
} insitu__octree_delta;

/* Brings t, built from (or last updated to) `prev`, to `next`, in place. Particle i of next
 * is particle i of prev for i < min(prev->count, next->count); particles of prev beyond
 * next->count died, particles of next beyond prev->count are born (callers that match by id
 * put the particles in that order first). Afterwards t has exactly the leaves, holding exactly
 * the particle sets, of insitu__octree_build(next, ...) with the tree's own leaf_threshold and
 * max_depth; only the node slots and entry lists that differ are rewritten, and *delta lists
 * them as word ranges of the GPU encoding (insitu__octree_encode_nodes, insitu__octree_entries).
 * The root box is a function of the particle set (see octree.c); when the box of next differs
 * from the tree's, or the entry buffer holds more holes than entries, t is left untouched and
 * delta->updated is false: rebuild. On an error (bad input, out of memory, or a failed
 * consistency check: INSITU_ERR_INTERNAL) t is unusable: free it and rebuild. */
insitu_result insitu__octree_update(insitu__octree *t, const insitu__particle_set *prev,
                                    const insitu__particle_set *next, insitu__octree_delta *delta,
                                    insitu__msg *m);
/* insitu__octree_update given the slots whose centre or radius may differ between prev and
 * next (ascending, births and deaths included); every other slot below both counts must be
 * the same in both (then it is not looked at, nor validated again). list NULL: all. */
insitu_result insitu__octree_update_listed(insitu__octree *t, const insitu__particle_set *prev,
                                           const insitu__particle_set *next, const uint32_t *list,
                                           size_t listed, insitu__octree_delta *delta,
                                           insitu__msg *m);
/* on: later updates edit leaf lists with holes (octree.c, HOLES: lists stay sorted, an
 * addition moves a few words, the shader reads the holes); off (a build's default): they keep
 * lists dense, as sets in any order (a word an edit; DENSE LISTS). Either gives the same
 * leaves and particle sets. */
void insitu__octree_set_holes(insitu__octree *t, bool on);
/* on (the default): updates cut new list reservations from the ones lists gave up (octree.c,
 * REUSE); off (tests): always at the end of the entries. */
void insitu__octree_set_reuse(insitu__octree *t, bool on);
/* Closes up the holes between the leaves' reservations (octree.c, COMPACTION): the same
 * leaves, lists and reservations at new offsets, so the GPU node and entry words all change.
 * False, the tree untouched, when out of memory. */
bool insitu__octree_compact(insitu__octree *t);
/* Tests: puts every list without holes in another order (a shuffle from seed), as updates'
 * edits may leave it (octree.c, DENSE LISTS): the shader must render the same frame. */
void insitu__octree_shuffle_lists(insitu__octree *t, uint64_t seed);
/* Tests: walks each sphere of ps (any spheres; the tree need not hold them) down t with the
 * plain walk and with the walk view (octree.c, WALK VIEW) and counts the spheres whose inner
 * nodes or leaves (with their count-sum shares) differ, in content or order: 0 when they all
 * agree; -1 where no view is made (no AVX-512, insitu__octree_set_simd below 2, ...), -2 out
 * of memory. */
long insitu__octree_check_walks(insitu__octree *t, const insitu__particle_set *ps);
/* Writes `count` words of the GPU node encoding starting at word `first` (as
 * insitu__octree_encode would) into out. The range must lie inside the node words. */
void insitu__octree_encode_nodes(const insitu__octree *t, size_t first, size_t count, uint32_t *out);
/* The entry words of the GPU encoding (the tree's own array, holes included) and their count. */
const uint32_t *insitu__octree_entries(const insitu__octree *t, size_t *count);
/* Node words and entry words of the GPU encoding. */
void insitu__octree_gpu_sizes(const insitu__octree *t, size_t *node_words, size_t *entry_words);
/* Tests: 0 makes every later build use the scalar child-mask pass only, 1 the AVX2 one where
 * the CPU has it, 2 (the default) the AVX-512 one where it has that, else AVX2; the trees must
 * be identical. Process-wide. */
void insitu__octree_set_simd(int level);
/* Tests: builds start at most k threads of their own (as if pthread_create failed for the
 * rest); process-wide. */
void insitu__octree_set_thread_limit(int k);
/* Tests: 1 makes every job of a build's own threads fail as out of memory (the calling
 * thread redoes them); process-wide. */
void insitu__octree_set_worker_oom(int on);
/* Tests: whether two trees are the same node for node (every field an update reads) and
 * entry for entry. */
bool insitu__octree_same(const insitu__octree *a, const insitu__octree *b);

/* ------------------------------------------------------------------ EGL + GL */

typedef struct insitu__gl insitu__gl;  /* EGL display + context (egl_context.c) */

/* Opens a headless display: EGL_EXT_platform_device (device index from `device`, or the
 * environment variable INSITU_EGL_DEVICE, default 0), falling back to
 * EGL_MESA_platform_surfaceless; creates an OpenGL 4.5 core context with no surface.
 * INSITU_ERR_NO_DISPLAY with the reason when neither works. */
insitu_result insitu__gl_open(int device, insitu__gl **out, insitu__msg *m);
void insitu__gl_close(insitu__gl **gl);
insitu_result insitu__gl_make_current(insitu__gl *gl, insitu__msg *m);
/* What was current on the calling thread before insitu made its context current: the
 * simulation's own EGL context (if it has one) must find itself current again, and our
 * context must not stay bound to a thread that may exit or hand the context on. */
typedef struct insitu__gl_saved {
    unsigned api;              /* EGLenum: eglQueryAPI() */
    void *display, *draw, *read, *context;
    bool ours;                 /* our context was already current: nothing to restore */
} insitu__gl_saved;
/* Saves what is current on this thread (and binds EGL_OPENGL_API) without changing it. */
void insitu__gl_save(insitu__gl_saved *s);
/* insitu__gl_make_current after saving what was current into *s. */
insitu_result insitu__gl_begin(insitu__gl *gl, insitu__gl_saved *s, insitu__msg *m);
/* Puts back what insitu__gl_begin / insitu__gl_save found (or releases our context if nothing
 * was current). gl may be NULL (after a failed open). */
void insitu__gl_end(insitu__gl *gl, const insitu__gl_saved *s);
/* "llvmpipe (LLVM 15.0.6, 256 bits)", "NVIDIA H100 ..." etc. */
const char *insitu__gl_renderer(const insitu__gl *gl);
const char *insitu__gl_platform(const insitu__gl *gl); /* "device" or "surfaceless" */

/* The raycaster (render_gl.c). */
typedef struct insitu__renderer insitu__renderer;

typedef struct insitu__frame {
    int width, height;
    float *rgba;               /* 4 * w * h, row 0 at the top, premultiplied */
    float *grid_rgba;          /* NULL unless requested: the grid's share */
    float *points_rgba;        /* NULL unless requested */
    float *depth;              /* NULL unless requested */
} insitu__frame;

insitu_result insitu__renderer_create(insitu__renderer **out, insitu__msg *m);
void insitu__renderer_destroy(insitu__renderer **r);
/* Uploads the grid's scaled values (only when `changed`). */
insitu_result insitu__renderer_set_grid(insitu__renderer *r, const insitu__grid_view *g,
                                        const insitu__transfer *tf, uint64_t *invalid,
                                        insitu__msg *m);
insitu_result insitu__renderer_clear_grid(insitu__renderer *r);
insitu_result insitu__renderer_set_particles(insitu__renderer *r, const insitu__particle_set *ps,
                                             const insitu__render_settings *rs, insitu__msg *m);
/* Renders one view with the given settings into frame (buffers allocated by the caller). */
insitu_result insitu__renderer_draw(insitu__renderer *r, const insitu__view *v,
                                    const insitu__render_settings *rs, unsigned layers,
                                    insitu__frame *frame, insitu__msg *m);

/* Live GL objects the renderer created and has not deleted (textures, buffers, framebuffers,
 * vertex arrays, programs, shaders), for the soak benchmark. */
long insitu__renderer_gl_objects(const insitu__renderer *r);
/* The renderer behind a context (NULL for quality = reference), for benchmarks and tests. */
const insitu__renderer *insitu__context_renderer(const insitu_context *ctx);
/* GPU memory held for the scene (grid texture + transfer table + particle buffers). */
size_t insitu__renderer_gpu_bytes(const insitu__renderer *r);
/* Passes the last draw needed (rays are cut into passes of a bounded loop budget). */
int insitu__renderer_last_passes(const insitu__renderer *r);
/* How this renderer's updates edit leaf lists: 1 with holes, 0 dense, -1 (the default) holes
 * on a GPU, dense on a software rasteriser (render_gl.c says why); also sets the loop budget
 * that goes with it. Frames equal a fresh build's either way (at the same setting). */
void insitu__renderer_set_list_holes(insitu__renderer *r, int on);
/* Whether this renderer's updates edit lists with holes now. */
bool insitu__renderer_list_holes(const insitu__renderer *r);
/* Tests: the loop budget of a ray per pass (iterations; at least 1024, else unchanged). */
void insitu__renderer_set_budget(insitu__renderer *r, int budget);
/* Mean ray-march steps per pixel of the last draw (one step: a grid sample and/or the
 * particles' contributions over it; empty-space skips are not steps). */
double insitu__renderer_last_samples(const insitu__renderer *r);
/* Octree + point data buffers alone. */
size_t insitu__renderer_particle_bytes(const insitu__renderer *r);
/* The CPU tree behind the uploaded buffers, or NULL. Its particle indices are slots (below). */
const insitu__octree *insitu__renderer_octree(const insitu__renderer *r);
/* The slot order of the uploaded particles: slot s holds particle slots[s] of the set last
 * given to insitu__renderer_set_particles; *count = slots in use. NULL when coincident
 * particles were merged (the slots are then indices of the merged set). */
const uint32_t *insitu__renderer_slots(const insitu__renderer *r, size_t *count);

/* What the last insitu__renderer_set_particles did, for the step's log line. */
typedef enum insitu__update_kind {
    INSITU__UPDATE_NONE = 0,        /* nothing changed: nothing uploaded */
    INSITU__UPDATE_INCREMENTAL = 1, /* insitu__octree_update, dirty ranges uploaded */
    INSITU__UPDATE_REBUILD = 2      /* insitu__octree_build, everything uploaded */
} insitu__update_kind;
typedef struct insitu__particle_update {
    insitu__update_kind kind;
    const char *why;           /* static text: what made the choice */
    size_t particles, changed, moved;
    double ms;                 /* slot matching + octree update or build + upload */
    size_t bytes;              /* bytes sent to the GPU buffers */
    double est_update_ms, est_rebuild_ms;   /* the estimates the choice compared */
    int leaf_threshold;        /* the tree's */
    bool threshold_picked;     /* leaf_threshold = auto picked it at this step */
    bool holes;                /* incremental: the lists were edited with holes (update_lists) */
    bool compacted;            /* incremental: the entries were closed up and uploaded whole */
    bool reused;               /* rebuild: built in the old tree's memory (octree.c, BUILD REUSE) */
    size_t memory_budget;      /* then: the budget it was picked within (bytes) */
} insitu__particle_update;
void insitu__renderer_last_update(const insitu__renderer *r, insitu__particle_update *out);
/* How set_particles chooses (benchmark and tests pin it; the library uses AUTO). */
typedef enum insitu__update_policy {
    INSITU__POLICY_AUTO = 0,        /* from the running cost estimates */
    INSITU__POLICY_UPDATE = 1,      /* update whenever the tree allows it (same root box) */
    INSITU__POLICY_REBUILD = 2      /* always rebuild */
} insitu__update_policy;
/* Tests: find_changes scans on the tree's threads from this many slots (0: the default). */
void insitu__renderer_set_find_min(size_t slots);
void insitu__renderer_set_update_policy(insitu__renderer *r, insitu__update_policy p);
/* Tests: shuffles the lists of the renderer's tree (insitu__octree_shuffle_lists) and uploads
 * its entries again, whole. */
insitu_result insitu__renderer_shuffle_lists(insitu__renderer *r, uint64_t seed, insitu__msg *m);
/* Tests: on, a rebuild writes its point words into memory of its own and copies them into the
 * point buffers (the way taken where the buffers cannot be mapped); off (the default), into
 * the buffers' mappings (render_gl.c, REBUILT POINTS). */
void insitu__renderer_set_copy_points(insitu__renderer *r, bool on);
/* Bench: rebuilds in memory of their own, the old tree freed after (as before BUILD REUSE). */
void insitu__renderer_set_fresh_builds(insitu__renderer *r, bool on);
/* Reads the point buffers back from GL (malloc'd), for tests: 4 floats a slot (centre and
 * radius relative to the root cube) and 2 words (rgb10, sigma's float bits). */
insitu_result insitu__renderer_read_points(insitu__renderer *r, float **pts, uint32_t **cols,
                                           size_t *count, insitu__msg *m);
/* Reads the octree node and entry buffers back from GL (malloc'd), for tests. */
insitu_result insitu__renderer_read_octree(insitu__renderer *r, uint32_t **nodes, size_t *node_words,
                                           uint32_t **entries, size_t *entry_count, insitu__msg *m);

/* Far-field splats (splat_gl.c): the paper's hybrid mode; see the comment at its top. */
typedef struct insitu__splat insitu__splat;
typedef struct insitu__splat_scene {
    size_t count;              /* particles in the point buffers */
    uint64_t generation;       /* changes whenever the point buffers are re-uploaded */
    unsigned points_buffer;    /* GL buffers: vec4 centre, radius (scene); vec4 rgb, sigma */
    unsigned colors_buffer;
    unsigned vao;              /* an empty vertex array */
    double eye[3];             /* scene space */
    double scale;              /* world length per scene length */
    double kappa;
    double far_distance;       /* world units; INFINITY: off */
    int leaf_threshold, max_depth; /* for the near particles' octree */
    int build_threads;         /* its build's threads (0: auto) */
} insitu__splat_scene;
insitu_result insitu__splat_create(insitu__splat **out, insitu__msg *m);
void insitu__splat_destroy(insitu__splat **s);
/* Classifies the particles for this view (far: centre farther than far_distance from the eye
 * and the eye outside the sphere), sorts the far ones far to near and uploads that order,
 * builds and uploads the octree of the near ones (when some are far). Kept while the view,
 * distance, tree knobs and particles stay the same. Counts: insitu__splat_far_count /
 * _near_count; insitu__splat_build_ms: time this call spent (0 when it kept the last). */
insitu_result insitu__splat_prepare(insitu__splat *s, const insitu__splat_scene *sc, insitu__msg *m);
double insitu__splat_build_ms(const insitu__splat *s);
size_t insitu__splat_far_count(const insitu__splat *s);
size_t insitu__splat_near_count(const insitu__splat *s);
/* Draws the far particles into the splat colour and depth textures (nothing if none). */
insitu_result insitu__splat_draw(insitu__splat *s, const insitu__splat_scene *sc, const insitu__view *v,
                                 insitu__msg *m);
/* For the raycast: binds the splat textures to the given units and, when there are near
 * particles, sets u_oct_min/size to their octree's box (see insitu__splat_near_buffers). */
void insitu__splat_bind(const insitu__splat *s, unsigned program, int color_unit, int depth_unit);
/* The near particles' octree buffers (nodes, entries) for the raycast to read in place of the
 * full tree's; left as they are when there are no near particles. */
void insitu__splat_near_buffers(const insitu__splat *s, unsigned *nodes, unsigned *entries);
/* Far particles drawn as splats by the last draw (0 when the splat pass did not run), and the
 * time it spent classifying and building the near-field octree (0 when it kept the last). */
size_t insitu__renderer_last_splats(const insitu__renderer *r);
double insitu__renderer_last_far_field_ms(const insitu__renderer *r);

/* Embedded shader sources (generated from the .glsl files in shaders/). */
extern const char insitu__shader_raycast_vert[];
extern const char insitu__shader_raycast_frag[];
extern const char insitu__shader_splat_vert[];
extern const char insitu__shader_splat_frag[];

#endif /* INSITU_INTERNAL_H */
