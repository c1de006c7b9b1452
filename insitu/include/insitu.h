/*
 * insitu.h -- pictures of every timestep, from inside the simulation.
 *
 * How to use:
 *   insitu_desc desc = {0};
 *   desc.params_path = "insitu.ini";                 // or desc.params_text
 *   insitu_context *vis = NULL;
 *   if (insitu_create(&desc, &vis) != INSITU_OK) { ... the run goes on without pictures ... }
 *   for (step = 0; step < nsteps; ++step) {
 *       advance(...);
 *       insitu_grid g = {0};  g.dims[0] = nx; ... g.values = rho; g.dtype = INSITU_FLOAT64;
 *       insitu_set_grid(vis, &g);                     // borrowed until the next insitu_step
 *       insitu_set_particles(vis, &p);                // likewise
 *       insitu_step(vis, step, time);                 // renders only when the step is due
 *   }
 *   insitu_destroy(&vis);
 *
 * Errors: every fallible function returns an insitu_result; insitu_result_string() names it
 * and insitu_last_error() gives the detail (file:line of a params error, which argument was
 * bad). The library never aborts, exits or prints; it reports through results, the message on
 * the context and the optional log callback. A failure means "no image this step".
 *
 * Threads: a context must be used from one thread at a time; it may move between threads
 * (the caller orders the calls, e.g. with a mutex or a join). Separate contexts may be used
 * from separate threads at the same time (tests/gl/test_threads.c). Each call that touches
 * OpenGL makes the context's own EGL context current on the calling thread only for the
 * duration of the call and then puts back whatever was current before (the simulation's own
 * EGL/OpenGL context and bound API), so a code that renders with OpenGL itself keeps its
 * state. insitu_result_string(), insitu_version*() and insitu_last_error(NULL) (per thread)
 * are thread safe. The library installs no signal handlers and changes no process-wide
 * setting (locale, umask, rlimits, signal dispositions). Per thread and only for the length
 * of a call: numbers are read and written in the C locale (uselocale), whatever LC_NUMERIC
 * the simulation set; and while a frame is written SIGXFSZ is blocked on the calling thread,
 * so a file size limit (RLIMIT_FSIZE) fails the frame with EFBIG instead of ending the
 * process; the SIGXFSZ that insitu's own write raised is taken off the pending set before the
 * mask is put back (one the simulation had pending stays pending).
 *
 * Processes: a context belongs to the process that created it. In a fork() child every call
 * on an inherited context returns INSITU_ERR_FORKED at once (the driver's threads and GPU
 * state are not in the child; using them there would hang), and insitu_destroy there frees
 * only the child's copy of the host memory. A child that wants pictures creates its own. A step that rebuilds the particle
 * octree may run the build on threads of its own (`[render] build_threads`, default `auto`:
 * the CPUs of the process's affinity mask, at most 8); they block every signal and are
 * joined before the call returns, so none outlives it (nor insitu_destroy).
 * With `[output] write = background` a context also has one writer thread of its own from
 * insitu_create to insitu_destroy (which writes what is queued, then joins it): it blocks
 * every signal (so a SIGXFSZ its writes raise stays pending there, never delivered), never
 * calls the log callback, and touches only the frames handed to it; the context's calls
 * still come from one thread at a time, and its failures reach the context's next call.
 */
#ifndef INSITU_H
#define INSITU_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#if defined(_WIN32) && defined(INSITU_BUILDING)
#define INSITU_API __declspec(dllexport)
#elif defined(__GNUC__)
#define INSITU_API __attribute__((visibility("default")))
#else
#define INSITU_API
#endif

/* Result codes. The values are part of the ABI: new ones are appended, none renumbered. */
typedef enum insitu_result {
    INSITU_OK = 0,
    INSITU_ERR_INVALID_ARGUMENT = 1, /* a NULL pointer, a zero or negative size, a bad enum */
    INSITU_ERR_OUT_OF_MEMORY = 2,    /* host allocation failed, or a frame beyond the memory budget */
    INSITU_ERR_PARAMS = 3,           /* params file: syntax, unknown key, bad value, missing key */
    INSITU_ERR_IO = 4,               /* reading params or a colormap, writing a frame */
    INSITU_ERR_NO_DISPLAY = 5,       /* no EGL display or OpenGL 4.5 core context to be had */
    INSITU_ERR_GL = 6,               /* shader compile/link, framebuffer, GL out of memory */
    INSITU_ERR_CALL_ORDER = 7,       /* e.g. a step with a grid layer before any grid was set */
    INSITU_ERR_EXR = 8,              /* OpenEXR reported an error */
    INSITU_ERR_COLORMAP = 9,         /* unknown colormap name or bad ParaView preset */
    INSITU_ERR_DISABLED = 10,        /* the context was disabled by an earlier error */
    INSITU_ERR_OVERFLOW = 11,        /* a size computation would overflow size_t */
    INSITU_ERR_INTERNAL = 12,        /* a bug in insitu: please report it */
    INSITU_ERR_LIMIT = 13,           /* beyond a documented limit: the work a step may do, or a
                                        value beyond float's range (README "Reliability") */
    INSITU_ERR_FORKED = 14           /* the context was created by another process (fork) */
} insitu_result;

/* Element types of arrays handed over by the simulation. Grid values, positions, radii and
 * attributes are FLOAT32 or FLOAT64; particle ids are one of the four integer types. */
typedef enum insitu_dtype {
    INSITU_FLOAT32 = 1,
    INSITU_FLOAT64 = 2,
    INSITU_INT32 = 3,     /* int32_t */
    INSITU_UINT32 = 4,    /* uint32_t */
    INSITU_INT64 = 5,     /* int64_t */
    INSITU_UINT64 = 6     /* uint64_t */
} insitu_dtype;

typedef enum insitu_log_level {
    INSITU_LOG_ERROR = 0,
    INSITU_LOG_WARNING = 1,
    INSITU_LOG_INFO = 2,
    INSITU_LOG_DEBUG = 3
} insitu_log_level;

/* Log callback. `message` is valid only during the call and carries no trailing newline.
 * Called from the thread that called into the context. */
typedef void (*insitu_log_fn)(void *user, insitu_log_level level, const char *message);

typedef struct insitu_context insitu_context;

/* How to create a context. Zero means "default" for every field.
 * Exactly one of params_path and params_text must be set.
 *   params_path  path of the params file; read once, inside insitu_create.
 *   params_text  the params as text (for tests and codes that build params in memory);
 *                copied, so the caller may free it after insitu_create returns.
 *   params_name  the name used in error messages for params_text (default "<params>").
 *   log, log_user  optional log callback; without one the library is silent.
 *   log_level    most verbose level passed to `log` (default INSITU_LOG_INFO); the params key
 *                [output] log_level overrides it.
 *   params_dir   the folder relative paths in params_text resolve against (default: the
 *                current directory); ignored with params_path. Read only during the call.
 * Relative paths inside the params file (output directory, colormap presets) are resolved
 * against the params file's folder, or params_dir (the current directory) for params_text. */
typedef struct insitu_desc {
    const char *params_path;
    const char *params_text;
    const char *params_name;
    insitu_log_fn log;
    void *log_user;
    insitu_log_level log_level;
    const char *params_dir;
} insitu_desc;

/* Creates a context: parses the params, opens a headless EGL display with an OpenGL 4.5 core
 * context (not with [render] quality = reference, which renders on the CPU) and creates the
 * output folder if it is missing. A params file must be a regular file (a FIFO, a device or
 * a folder is refused without blocking) of at most 1 MiB with no NUL byte; params_text is
 * held to the same size. The largest camera's frame must fit the host memory the process may
 * still take (the tightest of its cgroup's limit, MemAvailable and RLIMIT_AS; README
 * "Reliability" gives the bytes a pixel), else INSITU_ERR_OUT_OF_MEMORY names the camera,
 * the frame's cost and the limit. Temporary frame files that killed runs left in the output
 * folder (FRAME.tmp.PID.N of this pattern, PID dead, unchanged for 2 minutes) are removed and
 * the log says so. On success *out holds the context. On failure *out is NULL,
 * the result names the kind of failure and insitu_last_error(NULL) says what went wrong
 * (for a params error "file:line: [section] key: expected ..., got '...'"). Every later call
 * with a NULL context returns INSITU_ERR_INVALID_ARGUMENT and does nothing, so a simulation
 * that ignores the failure goes on without pictures. `desc` is only read during the call.
 * May be called from any thread; the context then belongs to that thread (see above). */
INSITU_API insitu_result insitu_create(const insitu_desc *desc, insitu_context **out);

/* Frees everything the context owns and sets *ctx to NULL. Accepts NULL and *ctx == NULL. */
INSITU_API void insitu_destroy(insitu_context **ctx);

/* The last error message on the context: "" after a successful call (each call on the context
 * clears it, except on a context disabled by on_error = disable, which keeps the message that
 * disabled it). Valid until the next call on the same context. For ctx == NULL returns the message of the last failed insitu_create on this
 * thread. Never returns NULL. */
INSITU_API const char *insitu_last_error(const insitu_context *ctx);

/* A static English name of a result code, e.g. "INSITU_ERR_PARAMS: bad params". */
INSITU_API const char *insitu_result_string(insitu_result result);

/* Library version, e.g. "0.1.0", and its parts. */
INSITU_API const char *insitu_version(void);
INSITU_API void insitu_version_numbers(int *major, int *minor, int *patch);

/* A structured grid of scalar values, x fastest: value(i,j,k) = values[i + nx*(j + ny*k)].
 * Value (i,j,k) is the centre of a cell of size spacing at origin + (i,j,k)*spacing; the
 * rendered volume covers all the cells, from origin - spacing/2 to
 * origin + (dims - 1/2) * spacing, trilinearly interpolated between the centres.
 *   name     optional field name; if [grid] field is set in the params, they must match.
 *   values   borrowed: it must stay valid and unchanged until the next insitu_step returns.
 * NaN and +-Inf values are rendered transparent and counted in the step's log line. */
typedef struct insitu_grid {
    int64_t dims[3];
    double origin[3];
    double spacing[3];
    insitu_dtype dtype;
    const void *values;
    const char *name;
} insitu_grid;

/* Hands over the grid for the next step. Checks the arguments (dims > 0, their product fits
 * size_t, spacing > 0 and finite, origin finite, the grid's box within +-1e30 on every axis,
 * values non-NULL) and keeps a borrowed view.
 * Returns INSITU_ERR_INVALID_ARGUMENT / INSITU_ERR_OVERFLOW naming the field on failure, in
 * which case the previous grid is forgotten. */
INSITU_API insitu_result insitu_set_grid(insitu_context *ctx, const insitu_grid *grid);

/* One named per-particle scalar attribute (for [particles] color_by / opacity_by, and
 * normalize_by: e.g. "mass", which each particle's kernel then carries). */
typedef struct insitu_attribute {
    const char *name;
    insitu_dtype dtype;
    const void *values;   /* borrowed; element i at (char*)values + i*stride */
    size_t stride;        /* bytes between elements; 0 means tightly packed */
} insitu_attribute;

/* A particle list. Zero means default for every field.
 * Positions: either three arrays x, y, z, or one interleaved array xyz where particle i is at
 * (char*)xyz + i*stride (3 consecutive values; stride 0 means 3 * element size).
 * Radius: per particle (radius, radius_stride) or, when radius is NULL, constant_radius; the
 * params key [particles] radius_scale multiplies either.
 * ids: optional particle ids; when present, particles are matched between steps by id (the
 * simulation may reorder them), otherwise by index. Id i is at (char*)ids + i*ids_stride
 * (ids_stride 0 means the size of one id), of type ids_dtype: INSITU_INT64 (the default, 0),
 * INSITU_UINT64, INSITU_INT32 or INSITU_UINT32; so an id kept inside the simulation's own
 * particle struct is handed over in place, e.g. REBOUND's uint32_t hash:
 *     p.ids = &sim->particles[0].hash;  p.ids_dtype = INSITU_UINT32;
 *     p.ids_stride = sizeof(struct reb_particle);
 * Packed int64_t ids are read in place; ids of any other type or stride are copied at each
 * rendered step into 8 bytes a particle that the context keeps until insitu_destroy.
 * Every pointer is borrowed until the next insitu_step returns.
 *
 * Between two steps anything may change: positions, radii, attributes, the count (births and
 * deaths) and, with ids, the order. Every frame is exactly the frame of a scene built afresh
 * from the particles handed over for it; what changes only decides how much work the step
 * does (the octree is updated in place and only the changed parts are uploaded):
 *   - With ids, particle id X of this step is particle id X of the previous one wherever it
 *     sits in the arrays; new ids are births, missing ids deaths. Ids must be unique within a
 *     step: a repeated id fails the step with INSITU_ERR_INVALID_ARGUMENT naming the id and
 *     both indices (checked when rendering with OpenGL, not with quality = reference).
 *   - Without ids, particle i is particle i of the previous step: append births at the end
 *     and take deaths from the end; a particle removed from the middle shifts every later one,
 *     which is correct but costs as if they had all moved.
 *   - Switching between ids and no ids, or changing leaf_threshold / max_depth, rebuilds.
 *   - A particle whose centre and radius are unchanged costs a comparison; one that moved
 *     (or changed radius) within the same octree leaves costs two tree walks; one that crossed
 *     leaf boundaries also rewrites those leaves' lists. A changed colour or opacity attribute
 *     re-uploads that particle's 32 bytes only.
 *   - The octree's root box is the spheres' bounding box snapped outwards to a grid of 1/16 to
 *     1/32 of its extent. A step whose spheres' box crosses a grid line of it (a particle
 *     leaves the box, or the outermost ones retreat by a grid step) rebuilds the tree, as does
 *     a step with particles at exactly the same centre and radius (they are merged into one).
 *     Particles far outside the rest (escaped ones; README "Runaway particles") are left out
 *     of the box and the tree and drawn as splats; a step with any rebuilds the tree.
 *   - Otherwise the step updates in place or rebuilds, whichever the measured cost of recent
 *     steps says is cheaper; the INFO log line of each rendered step says which, why, how many
 *     particles moved across leaves, its milliseconds and the bytes uploaded. */
typedef struct insitu_particles {
    size_t count;
    insitu_dtype position_dtype;
    const void *x, *y, *z;
    const void *xyz;
    size_t stride;
    insitu_dtype radius_dtype;
    const void *radius;
    size_t radius_stride;
    double constant_radius;
    const void *ids;              /* was const int64_t *: code that sets it is unchanged */
    size_t attribute_count;
    const insitu_attribute *attributes;
    size_t ids_stride;            /* bytes between ids; 0 means tightly packed */
    insitu_dtype ids_dtype;       /* 0 means INSITU_INT64 */
} insitu_particles;

/* Hands over the particles for the next step (see insitu_particles). Checks the arguments:
 * count * stride must fit size_t, position arrays set in exactly one of the two layouts,
 * ids_dtype one of the integer types (or 0), ids_stride 0 or at least the size of one id and
 * count * ids_stride within size_t,
 * every radius (per particle or constant) > 0 and, times [particles] radius_scale, at most
 * 1e30 (reading each radius once here), attribute names unique and non-NULL. Positions are
 * read at the step: one not finite or beyond +-1e30 fails it naming the particle. */
INSITU_API insitu_result insitu_set_particles(insitu_context *ctx, const insitu_particles *particles);

/* Advances to `step` at simulation time `time`. When the step is due ([output] every), renders
 * every camera and writes one EXR per camera; otherwise returns INSITU_OK at once. The grid and
 * particles handed over since the last step are used, then released: after this returns the
 * caller may change or free them.
 * Returns INSITU_ERR_CALL_ORDER if the scene has a grid layer and no grid was set this step;
 * INSITU_ERR_IO / INSITU_ERR_EXR if a frame could not be written (earlier frames are untouched
 * and no partial file is left); INSITU_ERR_LIMIT if a ray would need more than 65536 samples
 * to cross the scene ([render] step or step_world too fine for this grid; nothing is drawn)
 * or a drawn frame holds NaN or Inf (nothing is written); INSITU_ERR_OUT_OF_MEMORY if a frame
 * of 64 MiB or more no longer fits the host's memory budget; INSITU_ERR_DISABLED once the
 * context is disabled; INSITU_ERR_FORKED in a fork() child. */
INSITU_API insitu_result insitu_step(insitu_context *ctx, int64_t step, double time);

/* Statistics of the last rendered step, for logs and tests. */
typedef struct insitu_step_stats {
    int64_t step;              /* step number of the last rendered step, -1 if none */
    int frames_written;        /* EXR files written by that step (write = background:
                                  frames handed to the writer) */
    uint64_t grid_invalid;     /* NaN or Inf grid values seen (rendered transparent) */
    double grid_range[2];      /* value range the grid's transfer function used */
    double upload_ms, render_ms, write_ms;
} insitu_step_stats;

/* Copies the statistics of the last rendered step into *out. */
INSITU_API insitu_result insitu_get_step_stats(const insitu_context *ctx, insitu_step_stats *out);

#ifdef __cplusplus
}
#endif
#endif /* INSITU_H */
