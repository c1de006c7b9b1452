/*
 * replay.c -- insitu_replay: render saved simulation data through insitu, to tune a params
 * file on a snapshot before it goes into a long run.
 *
 * Usage: insitu_replay [OPTIONS] PARAMS INPUT...
 * One frame per camera per input, rendered through the public API (insitu.h) exactly as a
 * simulation would hand the data over; inputs are replayed in the order given as steps 0, 1,
 * 2, ... (or by the file's cycle number, --step cycle), so a sequence of snapshots gives a
 * sequence of frames. Options may stand anywhere on the line; see usage() below.
 *
 * Formats, chosen by name and content (--format overrides):
 *   Enzo packed-AMR HDF5: the parameter file, its .hierarchy or a .cpuNNNN file
 *   Gadget format-1 binary (first record 256 bytes), Gadget HDF5 (/PartType0)
 *   NumPy .npy (N, 3) float positions
 *   VTK XML .vti (grid) and .vtp (points), legacy .vtk, through the VTK adapter
 * Exit status: 0 when every input gave its frames, 1 when any failed, 2 on a usage error.
 */
#include <insitu.h>

#include "readers.h"
#ifdef INSITU_REPLAY_HAVE_VTK
#include "vtk_input.h"
#endif

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef struct options {
    const char *params;
    const char **inputs;
    int input_count;
    const char *format;        /* NULL: detect */
    const char *field;         /* Enzo dataset / VTK array */
    const char *radius_array;  /* VTK radius array */
    replay_radius_mode radius_mode;
    int knn;
    double constant_radius;
    int deposit;               /* > 0: CIC deposit onto n^3 when the input has no grid */
    int step_by_cycle;
    int repeat;
    int quiet;
    const char *normalize;     /* NULL: auto */
} options;

static void usage(FILE *f)
{
    fprintf(f,
        "usage: insitu_replay [OPTIONS] PARAMS INPUT...\n"
        "Renders each INPUT through insitu with the params file PARAMS: input i becomes step i.\n"
        "  --radius MODE      particle radii: auto (default: the file's smoothing lengths,\n"
        "                     else knn), file, knn, constant\n"
        "  --knn K            k of the k-th nearest neighbour distance (default 32)\n"
        "  --constant-radius R  radius for --radius constant (default: half the mean\n"
        "                     interparticle spacing of the bounding box)\n"
        "  --radius-array NAME  .vtp point-data array holding radii (default 'radius')\n"
        "  --field NAME       grid field: Enzo dataset (default Density), VTK array\n"
        "                     (default the active scalars)\n"
        "  --deposit N        inputs without a grid get the particles' number density,\n"
        "                     cloud-in-cell on an N^3 grid (name 'particle_density')\n"
        "  --step index|cycle step number: the input's index (default) or the file's cycle\n"
        "                     number where it has one (Enzo)\n"
        "  --repeat N         render each input N times (the same step again) and report\n"
        "                     the first and the median step time\n"
        "  --format F         enzo, gadget1, gadget-hdf5, npy, vtk (default: detect)\n"
        "  --normalize Q      [particles] normalize_by when the params do not set it: auto\n"
        "                     (default: mass when the radii are the file's smoothing lengths\n"
        "                     and it has masses, so the kernels add up to the SPH density;\n"
        "                     else none), none, number, or an attribute name\n"
        "  --quiet            only errors and the summary\n");
}

static double now_ms(void)
{
    struct timespec ts;
    timespec_get(&ts, TIME_UTC);
    return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* Median of n values; sorts v in place. */
static double median(double *v, int n)
{
    qsort(v, (size_t)n, sizeof *v, cmp_double);
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

static void log_to_stderr(void *user, insitu_log_level level, const char *message)
{
    (void)user;
    static const char *const names[] = {"error", "warning", "info", "debug"};
    fprintf(stderr, "insitu %s: %s\n", names[level >= 0 && level <= 3 ? level : 0], message);
}

static int ends_with(const char *s, const char *suffix)
{
    size_t a = strlen(s), b = strlen(suffix);
    return a >= b && strcmp(s + a - b, suffix) == 0;
}

static int file_exists(const char *path)
{
    FILE *f = fopen(path, "rb");
    if (f)
        fclose(f);
    return f != NULL;
}

/* The format of one input, from its name and its first bytes. */
static const char *detect_format(const char *path)
{
    if (ends_with(path, ".vti") || ends_with(path, ".vtp") || ends_with(path, ".vtk"))
        return "vtk";
    if (ends_with(path, ".npy"))
        return "npy";
    if (ends_with(path, ".hierarchy"))
        return "enzo";
    const char *dot = strrchr(path, '.');
    if (dot && strncmp(dot, ".cpu", 4) == 0 && dot[4] && strspn(dot + 4, "0123456789") == strlen(dot + 4))
        return "enzo";
    char h[4200];
    if (snprintf(h, sizeof h, "%s.hierarchy", path) < (int)sizeof h && file_exists(h))
        return "enzo";
    unsigned char magic[8] = {0};
    FILE *f = fopen(path, "rb");
    if (!f)
        return NULL;
    size_t n = fread(magic, 1, sizeof magic, f);
    fclose(f);
    if (n == 8 && memcmp(magic, "\x89HDF\r\n\x1a\n", 8) == 0)
        return "gadget-hdf5";
    if (n >= 4 && ((magic[0] == 0 && magic[1] == 1 && magic[2] == 0 && magic[3] == 0) ||
                   (magic[0] == 0 && magic[1] == 0 && magic[2] == 1 && magic[3] == 0)))
        return "gadget1";
    if (n >= 6 && memcmp(magic, "\x93NUMPY", 6) == 0)
        return "npy";
    return NULL;
}

static int read_input(const char *path, const char *format, const options *o, replay_data *d,
                      char *err, size_t errlen)
{
    if (strcmp(format, "enzo") == 0)
        return replay_read_enzo(path, o->field, d, err, errlen);
    if (strcmp(format, "gadget-hdf5") == 0)
        return replay_read_gadget_hdf5(path, d, err, errlen);
    unsigned char *buf;
    size_t len;
    if (replay_read_file(path, &buf, &len, err, errlen))
        return -1;
    int rc;
    char e[1024];
    if (strcmp(format, "gadget1") == 0)
        rc = replay_read_gadget1_memory(buf, len, d, e, sizeof e);
    else
        rc = replay_read_npy_memory(buf, len, d, e, sizeof e);
    free(buf);
    if (rc)
        snprintf(err, errlen, "%s: %s", path, e);
    return rc;
}

/* Chooses the radii (d->radius afterwards holds them, or constant > 0). */
static int choose_radii(replay_data *d, const options *o, double *constant, int *from_file, char *how,
                        size_t howlen, char *err, size_t errlen)
{
    *constant = 0;
    *from_file = 0;
    if (d->count == 0)
        return 0;
    replay_radius_mode mode = o->radius_mode;
    if (mode == REPLAY_RADIUS_AUTO)
        mode = d->radius ? REPLAY_RADIUS_FILE : REPLAY_RADIUS_KNN;
    if (mode == REPLAY_RADIUS_FILE) {
        if (!d->radius) {
            snprintf(err, errlen, "--radius file: this %s input holds no smoothing lengths "
                     "(use --radius knn or constant)", d->format);
            return -1;
        }
        snprintf(how, howlen, "the file's smoothing lengths");
        *from_file = 1;
        return 0;
    }
    free(d->radius);
    d->radius = NULL;
    if (mode == REPLAY_RADIUS_CONSTANT) {
        *constant = o->constant_radius > 0 ? o->constant_radius
                                           : replay_default_constant_radius(d->pos, d->count);
        snprintf(how, howlen, "constant %g", *constant);
        return 0;
    }
    d->radius = malloc(d->count * sizeof *d->radius);
    if (!d->radius) {
        snprintf(err, errlen, "out of memory for %zu radii", d->count);
        return -1;
    }
    if (replay_knn_radii(d->pos, d->count, o->knn, d->radius, err, errlen))
        return -1;
    snprintf(how, howlen, "knn k=%d", o->knn);
    return 0;
}

/* Where `text` (an INI params file) has its [particles] header: the offset just past that
 * line, or -1 when it has none; *has_key tells whether that section sets normalize_by. */
static long particles_section(const char *text, int *has_key)
{
    long after = -1;
    int in = 0;
    *has_key = 0;
    for (const char *l = text; *l;) {
        const char *e = strchr(l, '\n');
        size_t n = e ? (size_t)(e - l) : strlen(l);
        const char *b = l;
        while (b < l + n && (*b == ' ' || *b == '\t'))
            b++;
        if (b < l + n && *b == '[') {
            const char *q = b + 1;
            while (*q == ' ')
                q++;
            in = strncmp(q, "particles", 9) == 0 && (q[9] == ']' || q[9] == ' ');
            if (in)
                after = (long)(l - text + (long)n + (e ? 1 : 0));
        } else if (in && strncmp(b, "normalize_by", 12) == 0 && (b[12] == ' ' || b[12] == '=' || b[12] == '\t')) {
            *has_key = 1;
        }
        l += n + (e ? 1 : 0);
    }
    return after;
}

/* Reopens *vis with `normalize_by = q` added to the params' [particles] section, unless the
 * params set normalize_by themselves or have no [particles]. 0 on success (or nothing to
 * do), -1 with a message on stderr. */
static int reopen_normalized(const options *o, const char *q, insitu_context **vis)
{
    unsigned char *text;
    size_t len;
    char err[1024];
    if (replay_read_file(o->params, &text, &len, err, sizeof err)) {
        fprintf(stderr, "insitu_replay: %s\n", err);
        return -1;
    }
    int has_key;
    long at = particles_section((const char *)text, &has_key);
    if (at < 0 || has_key) {
        free(text);
        return 0;
    }
    char line[200];
    int ln = snprintf(line, sizeof line, "normalize_by = %s\n", q);
    char *edited = malloc(len + (size_t)ln + 1);
    char dir[4096] = ".";
    const char *slash = strrchr(o->params, '/');
    if (slash && (size_t)(slash - o->params) < sizeof dir)
        snprintf(dir, sizeof dir, "%.*s", slash == o->params ? 1 : (int)(slash - o->params), o->params);
    if (!edited) {
        free(text);
        fprintf(stderr, "insitu_replay: out of memory\n");
        return -1;
    }
    memcpy(edited, text, (size_t)at);
    memcpy(edited + at, line, (size_t)ln);
    memcpy(edited + at + ln, text + at, len - (size_t)at + 1);
    free(text);
    insitu_desc desc = {0};
    desc.params_text = edited;
    desc.params_name = o->params;
    desc.params_dir = dir;
    desc.log = log_to_stderr;
    desc.log_level = INSITU_LOG_WARNING;
    insitu_context *nv = NULL;
    insitu_result r = insitu_create(&desc, &nv);
    free(edited);
    if (r != INSITU_OK) {
        fprintf(stderr, "insitu_replay: %s (with normalize_by = %s added)\n", insitu_last_error(NULL), q);
        return -1;
    }
    insitu_destroy(vis);
    *vis = nv;
    if (!o->quiet)
        printf("replay: [particles] normalize_by = %s added to the params%s; --normalize none renders "
               "without\n", q, o->normalize ? "" : " (the file's smoothing lengths and masses: the kernels "
               "add up to the SPH density)");
    return 0;
}

static int parse_int(const char *s, int lo, int hi, int *out)
{
    char *end;
    long v = strtol(s, &end, 10);
    if (end == s || *end || v < lo || v > hi)
        return -1;
    *out = (int)v;
    return 0;
}

static int parse_args(int argc, char **argv, options *o)
{
    memset(o, 0, sizeof *o);
    o->knn = 32;
    o->repeat = 1;
    o->inputs = calloc((size_t)argc, sizeof *o->inputs);
    if (!o->inputs)
        return -1;
    const char *positional_first = NULL;
    for (int i = 1; i < argc; ++i) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
#define NEED_VALUE() do { if (!v) { fprintf(stderr, "insitu_replay: %s needs a value\n", a); return -1; } ++i; } while (0)
        if (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0) {
            usage(stdout);
            exit(0);
        } else if (strcmp(a, "--radius") == 0) {
            NEED_VALUE();
            if (strcmp(v, "auto") == 0)
                o->radius_mode = REPLAY_RADIUS_AUTO;
            else if (strcmp(v, "file") == 0)
                o->radius_mode = REPLAY_RADIUS_FILE;
            else if (strcmp(v, "knn") == 0)
                o->radius_mode = REPLAY_RADIUS_KNN;
            else if (strcmp(v, "constant") == 0)
                o->radius_mode = REPLAY_RADIUS_CONSTANT;
            else {
                fprintf(stderr, "insitu_replay: --radius: expected auto, file, knn or constant, got '%s'\n", v);
                return -1;
            }
        } else if (strcmp(a, "--knn") == 0) {
            NEED_VALUE();
            if (parse_int(v, 1, 100000, &o->knn)) {
                fprintf(stderr, "insitu_replay: --knn: expected an integer 1..100000, got '%s'\n", v);
                return -1;
            }
        } else if (strcmp(a, "--constant-radius") == 0) {
            NEED_VALUE();
            char *end;
            o->constant_radius = strtod(v, &end);
            if (end == v || *end || !(o->constant_radius > 0) || !isfinite(o->constant_radius)) {
                fprintf(stderr, "insitu_replay: --constant-radius: expected a number > 0, got '%s'\n", v);
                return -1;
            }
            o->radius_mode = REPLAY_RADIUS_CONSTANT;
        } else if (strcmp(a, "--radius-array") == 0) {
            NEED_VALUE();
            o->radius_array = v;
        } else if (strcmp(a, "--field") == 0) {
            NEED_VALUE();
            o->field = v;
        } else if (strcmp(a, "--deposit") == 0) {
            NEED_VALUE();
            if (parse_int(v, 2, 1024, &o->deposit)) {
                fprintf(stderr, "insitu_replay: --deposit: expected an integer 2..1024, got '%s'\n", v);
                return -1;
            }
        } else if (strcmp(a, "--step") == 0) {
            NEED_VALUE();
            if (strcmp(v, "index") == 0)
                o->step_by_cycle = 0;
            else if (strcmp(v, "cycle") == 0)
                o->step_by_cycle = 1;
            else {
                fprintf(stderr, "insitu_replay: --step: expected index or cycle, got '%s'\n", v);
                return -1;
            }
        } else if (strcmp(a, "--repeat") == 0) {
            NEED_VALUE();
            if (parse_int(v, 1, 1000, &o->repeat)) {
                fprintf(stderr, "insitu_replay: --repeat: expected an integer 1..1000, got '%s'\n", v);
                return -1;
            }
        } else if (strcmp(a, "--format") == 0) {
            NEED_VALUE();
            static const char *const known[] = {"enzo", "gadget1", "gadget-hdf5", "npy", "vtk"};
            o->format = NULL;
            for (size_t k = 0; k < sizeof known / sizeof known[0]; ++k)
                if (strcmp(v, known[k]) == 0)
                    o->format = known[k];
            if (!o->format) {
                fprintf(stderr, "insitu_replay: --format: expected enzo, gadget1, gadget-hdf5, npy "
                                "or vtk, got '%s'\n", v);
                return -1;
            }
        } else if (strcmp(a, "--normalize") == 0) {
            NEED_VALUE();
            o->normalize = strcmp(v, "auto") == 0 ? NULL : v;
        } else if (strcmp(a, "--quiet") == 0) {
            o->quiet = 1;
        } else if (strncmp(a, "--", 2) == 0) {
            fprintf(stderr, "insitu_replay: unknown option '%s'\n", a);
            return -1;
        } else if (!positional_first) {
            positional_first = a;
        } else {
            o->inputs[o->input_count++] = a;
        }
#undef NEED_VALUE
    }
    o->params = positional_first;
    if (!o->params || o->input_count == 0) {
        fprintf(stderr, "insitu_replay: need a params file and at least one input\n");
        return -1;
    }
    return 0;
}

int main(int argc, char **argv)
{
    options o;
    if (parse_args(argc, argv, &o)) {
        usage(stderr);
        free(o.inputs);
        return 2;
    }
    insitu_desc desc = {0};
    desc.params_path = o.params;
    desc.log = log_to_stderr;
    desc.log_level = INSITU_LOG_WARNING;
    insitu_context *vis = NULL;
    if (insitu_create(&desc, &vis) != INSITU_OK) {
        fprintf(stderr, "insitu_replay: %s\n", insitu_last_error(NULL));
        free(o.inputs);
        return 1;
    }
    double *times = malloc((size_t)o.repeat * sizeof *times);
    int frames = 0, failed = 0, decided = 0;
    for (int i = 0; i < o.input_count && times; ++i) {
        const char *path = o.inputs[i];
        const char *format = o.format ? o.format : detect_format(path);
        char err[2048] = "", how[96] = "";
        int64_t step = i;
        if (!format && !file_exists(path)) {
            fprintf(stderr, "insitu_replay: %s: cannot open it\n", path);
            ++failed;
            continue;
        }
        if (!format) {
            fprintf(stderr, "insitu_replay: %s: cannot tell its format (not Enzo, Gadget, .npy or "
                            "VTK by name or content; try --format)\n", path);
            ++failed;
            continue;
        }
        if (strcmp(format, "vtk") == 0) {
#ifdef INSITU_REPLAY_HAVE_VTK
            replay_vtk_request rq = {path, o.field, o.radius_array, (int)o.radius_mode, o.knn,
                                     o.constant_radius, step, o.repeat};
            replay_vtk_info info;
            if (replay_vtk_run(vis, &rq, &info, times, err, sizeof err)) {
                fprintf(stderr, "insitu_replay: %s\n", err);
                ++failed;
                continue;
            }
            insitu_step_stats st;
            insitu_get_step_stats(vis, &st);
            frames += st.frames_written;
            if (!o.quiet) {
                printf("replay: %s: vtk", path);
                if (info.has_grid)
                    printf(", grid %lld x %lld x %lld '%s'", (long long)info.dims[0],
                           (long long)info.dims[1], (long long)info.dims[2], info.field);
                if (info.particles)
                    printf(", %zu particles (radii: %s)", info.particles, info.radii);
                double first = times[0];
                printf(", %zu bytes converted by the adapter, step %lld: %d frames, first step "
                       "%.1f ms, median %.1f ms of %d (last: render %.1f ms, write %.1f ms)\n",
                       info.copied_bytes, (long long)step, st.frames_written, first,
                       median(times, o.repeat), o.repeat, st.render_ms, st.write_ms);
            }
#else
            fprintf(stderr, "insitu_replay: %s: this insitu_replay was built without VTK "
                            "(libvtk9-dev), so it cannot read VTK files\n", path);
            ++failed;
#endif
            continue;
        }
        replay_data d;
        if (read_input(path, format, &o, &d, err, sizeof err)) {
            fprintf(stderr, "insitu_replay: %s\n", err);
            ++failed;
            continue;
        }
        double constant = 0;
        int from_file = 0;
        if (choose_radii(&d, &o, &constant, &from_file, how, sizeof how, err, sizeof err) ||
            (o.deposit > 0 && !d.has_grid && d.count > 0 &&
             replay_deposit_grid(&d, o.deposit, err, sizeof err))) {
            fprintf(stderr, "insitu_replay: %s: %s\n", path, err);
            replay_data_free(&d);
            ++failed;
            continue;
        }
        if (!decided && d.count > 0) {
            /* the first input with particles decides [particles] normalize_by */
            decided = 1;
            int has_mass = 0;
            for (size_t a = 0; a < d.attr_count; ++a)
                has_mass |= strcmp(d.attr_name[a], "mass") == 0;
            const char *q = o.normalize ? (strcmp(o.normalize, "none") ? o.normalize : NULL)
                                        : (from_file && has_mass ? "mass" : NULL);
            if (q && reopen_normalized(&o, q, &vis)) {
                replay_data_free(&d);
                insitu_destroy(&vis);
                free(times);
                free(o.inputs);
                return 1;
            }
        }
        if (o.step_by_cycle && d.has_cycle)
            step = d.cycle;
        double time = d.has_time ? d.time : (double)i;

        insitu_attribute attrs[REPLAY_MAX_ATTRS];
        for (size_t a = 0; a < d.attr_count; ++a) {
            attrs[a].name = d.attr_name[a];
            attrs[a].dtype = INSITU_FLOAT64;
            attrs[a].values = d.attr[a];
            attrs[a].stride = 0;
        }
        insitu_result r = INSITU_OK;
        for (int rep = 0; rep < o.repeat && r == INSITU_OK; ++rep) {
            if (d.has_grid) {
                insitu_grid g = {{d.dims[0], d.dims[1], d.dims[2]},
                                 {d.origin[0], d.origin[1], d.origin[2]},
                                 {d.spacing[0], d.spacing[1], d.spacing[2]},
                                 INSITU_FLOAT64, d.grid, d.grid_name};
                r = insitu_set_grid(vis, &g);
            }
            if (r == INSITU_OK && d.count > 0) {
                insitu_particles p = {0};
                p.count = d.count;
                p.position_dtype = INSITU_FLOAT64;
                p.xyz = d.pos;
                p.radius_dtype = INSITU_FLOAT64;
                p.radius = d.radius;
                p.constant_radius = constant;
                p.attribute_count = d.attr_count;
                p.attributes = d.attr_count ? attrs : NULL;
                r = insitu_set_particles(vis, &p);
            }
            if (r == INSITU_OK) {
                double t0 = now_ms();
                r = insitu_step(vis, step, time);
                times[rep] = now_ms() - t0;
            }
        }
        if (r != INSITU_OK) {
            fprintf(stderr, "insitu_replay: %s: step %lld: %s\n", path, (long long)step,
                    insitu_last_error(vis));
            replay_data_free(&d);
            ++failed;
            continue;
        }
        insitu_step_stats st;
        insitu_get_step_stats(vis, &st);
        frames += st.frames_written;
        if (!o.quiet) {
            printf("replay: %s: %s", path, d.format);
            if (d.has_grid)
                printf(", grid %lld x %lld x %lld '%s'", (long long)d.dims[0], (long long)d.dims[1],
                       (long long)d.dims[2], d.grid_name);
            if (d.count)
                printf(", %zu particles (radii: %s)", d.count, how);
            double first = times[0];
            printf(", step %lld, time %g: %d frames, first step %.1f ms, median %.1f ms of %d "
                   "(last: render %.1f ms, write %.1f ms)\n", (long long)step, time, st.frames_written,
                   first, median(times, o.repeat), o.repeat, st.render_ms, st.write_ms);
        }
        replay_data_free(&d);
    }
    printf("frames written: %d, inputs failed: %d of %d\n", frames, failed, o.input_count);
    insitu_destroy(&vis);
    free(times);
    free(o.inputs);
    return failed || !times ? 1 : 0;
}
