/*
 * readers.c -- saved simulation data into replay_data (see readers.h).
 *
 * Every length, count and offset read from a file is checked against the bytes that are there
 * before it is used: these parsers are pointed at whatever a user has on disk.
 */
#include "readers.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef INSITU_REPLAY_HAVE_HDF5
#include <hdf5.h>
#endif

static int fail(char *err, size_t errlen, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;
static int fail(char *err, size_t errlen, const char *fmt, ...)
{
    if (err && errlen) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err, errlen, fmt, ap);
        va_end(ap);
    }
    return -1;
}

void replay_data_free(replay_data *d)
{
    if (!d)
        return;
    free(d->grid);
    free(d->pos);
    free(d->radius);
    for (size_t i = 0; i < d->attr_count; ++i)
        free(d->attr[i]);
    memset(d, 0, sizeof *d);
}

/* Adds a named per-particle attribute (takes ownership of values, count doubles). */
static int add_attr(replay_data *d, const char *name, double *values, char *err, size_t errlen)
{
    if (d->attr_count >= REPLAY_MAX_ATTRS) {
        free(values);
        return fail(err, errlen, "more than %d particle attributes", REPLAY_MAX_ATTRS);
    }
    snprintf(d->attr_name[d->attr_count], sizeof d->attr_name[0], "%s", name);
    d->attr[d->attr_count++] = values;
    return 0;
}

int replay_read_file(const char *path, unsigned char **buf, size_t *len, char *err, size_t errlen)
{
    *buf = NULL;
    *len = 0;
    FILE *f = fopen(path, "rb");
    if (!f)
        return fail(err, errlen, "%s: cannot open: %s", path, strerror(errno));
    size_t cap = 1 << 16, n = 0;
    unsigned char *b = malloc(cap + 1);
    while (b) {
        size_t got = fread(b + n, 1, cap - n, f);
        n += got;
        if (n < cap)
            break;
        unsigned char *nb = cap > ((size_t)-1) / 4 ? NULL : realloc(b, cap * 2 + 1);
        if (!nb) {
            free(b);
            b = NULL;
            break;
        }
        b = nb;
        cap *= 2;
    }
    int bad = ferror(f);
    fclose(f);
    if (!b)
        return fail(err, errlen, "%s: out of memory reading the file", path);
    if (bad) {
        free(b);
        return fail(err, errlen, "%s: read error", path);
    }
    b[n] = 0;
    *buf = b;
    *len = n;
    return 0;
}

/* ------------------------------------------------------------------ Gadget format 1 */

static uint32_t rd_u32(const unsigned char *p, int swap)
{
    uint32_t v = (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
    if (swap)
        v = (v >> 24) | ((v >> 8) & 0xff00u) | ((v << 8) & 0xff0000u) | (v << 24);
    return v;
}

static double rd_f64(const unsigned char *p, int swap)
{
    unsigned char t[8];
    for (int i = 0; i < 8; ++i)
        t[i] = swap ? p[7 - i] : p[i];
    uint64_t u = 0;
    for (int i = 7; i >= 0; --i)
        u = u << 8 | t[i];
    double v;
    memcpy(&v, &u, sizeof v);
    return v;
}

static float rd_f32(const unsigned char *p, int swap)
{
    uint32_t u = rd_u32(p, swap);
    float v;
    memcpy(&v, &u, sizeof v);
    return v;
}

/* One Fortran record at *off: a 4-byte length, the payload, the same length again. */
static int gadget_record(const unsigned char *b, size_t len, size_t *off, int swap,
                         const unsigned char **payload, size_t *plen, const char *what,
                         char *err, size_t errlen)
{
    if (len - *off < 8 || *off > len)
        return fail(err, errlen, "gadget1: file ends before the %s block (at byte %zu of %zu)",
                    what, *off, len);
    uint32_t n = rd_u32(b + *off, swap);
    if ((size_t)n > len - *off - 8)
        return fail(err, errlen, "gadget1: the %s block claims %u bytes at byte %zu, but only %zu "
                    "remain (truncated file?)", what, n, *off, len - *off - 8);
    uint32_t tail = rd_u32(b + *off + 4 + n, swap);
    if (tail != n)
        return fail(err, errlen, "gadget1: the %s block's end marker is %u, its start marker %u "
                    "(not a format-1 file, or corrupt)", what, tail, n);
    *payload = b + *off + 4;
    *plen = n;
    *off += 8 + (size_t)n;
    return 0;
}

int replay_read_gadget1_memory(const void *buf, size_t len, replay_data *out, char *err, size_t errlen)
{
    memset(out, 0, sizeof *out);
    const unsigned char *b = buf;
    if (!b || len < 8)
        return fail(err, errlen, "gadget1: file too short (%zu bytes)", len);
    int swap;
    if (rd_u32(b, 0) == 256)
        swap = 0;
    else if (rd_u32(b, 1) == 256)
        swap = 1;
    else
        return fail(err, errlen, "gadget1: the first record is %u bytes, want the 256-byte header "
                    "(not a Gadget format-1 file)", rd_u32(b, 0));
    size_t off = 0, hl;
    const unsigned char *h;
    if (gadget_record(b, len, &off, swap, &h, &hl, "header", err, errlen))
        return -1;
    uint64_t total = 0, npart[6];
    double mass[6];
    for (int t = 0; t < 6; ++t) {
        uint32_t n = rd_u32(h + 4 * t, swap);
        if (n > 0x7fffffffu)
            return fail(err, errlen, "gadget1: header npart[%d] = %u is negative", t, n);
        npart[t] = n;
        total += n;
        mass[t] = rd_f64(h + 24 + 8 * t, swap);
    }
    double time = rd_f64(h + 72, swap);
    double box = rd_f64(h + 120, swap);
    if (total == 0)
        return fail(err, errlen, "gadget1: the header's npart[] are all 0");

    const unsigned char *pos;
    size_t pl;
    if (gadget_record(b, len, &off, swap, &pos, &pl, "POS", err, errlen))
        return -1;
    size_t width;
    if (pl == total * 12)
        width = 4;
    else if (pl == total * 24)
        width = 8;
    else
        return fail(err, errlen, "gadget1: the POS block has %zu bytes, want %llu particles x 3 x "
                    "4 (or 8) bytes", pl, (unsigned long long)total);
    out->count = (size_t)total;
    out->pos = malloc(3 * out->count * sizeof *out->pos);
    if (!out->pos)
        return fail(err, errlen, "gadget1: out of memory for %zu particles", out->count);
    for (size_t i = 0; i < 3 * out->count; ++i) {
        out->pos[i] = width == 4 ? rd_f32(pos + 4 * i, swap) : rd_f64(pos + 8 * i, swap);
        if (!isfinite(out->pos[i])) {
            replay_data_free(out);
            return fail(err, errlen, "gadget1: particle %zu has a non-finite coordinate", i / 3);
        }
    }

    /* VEL and ID are skipped; MASS holds the types whose header mass is 0; U the gas. All
     * optional: a file of positions only is a valid replay input. */
    const unsigned char *p;
    size_t l;
    char ignored[8];
    if (gadget_record(b, len, &off, swap, &p, &l, "VEL", ignored, sizeof ignored) == 0 &&
        gadget_record(b, len, &off, swap, &p, &l, "ID", ignored, sizeof ignored) == 0) {
        uint64_t with_mass = 0;
        for (int t = 0; t < 6; ++t)
            if (mass[t] == 0)
                with_mass += npart[t];
        size_t moff = off;
        int have_mass_block = with_mass > 0 &&
            gadget_record(b, len, &moff, swap, &p, &l, "MASS", ignored, sizeof ignored) == 0 &&
            (l == with_mass * 4 || l == with_mass * 8);
        /* "mass" only where every particle's mass is known: from the header, or the block */
        double *m = with_mass == 0 || have_mass_block ? malloc(out->count * sizeof *m) : NULL;
        if (m) {
            size_t i = 0, j = 0, mw = have_mass_block ? l / with_mass : 0;
            for (int t = 0; t < 6; ++t)
                for (uint64_t q = 0; q < npart[t]; ++q, ++i) {
                    if (mass[t] != 0 || !have_mass_block)
                        m[i] = mass[t];
                    else {
                        m[i] = mw == 4 ? rd_f32(p + 4 * j, swap) : rd_f64(p + 8 * j, swap);
                        ++j;
                    }
                }
            if (add_attr(out, "mass", m, err, errlen)) {
                replay_data_free(out);
                return -1;
            }
        }
        if (have_mass_block)
            off = moff;
        /* U covers the gas particles (type 0), which come first; name it only when every
         * particle is gas, so the attribute is defined for all of them. */
        if (npart[0] == total &&
            gadget_record(b, len, &off, swap, &p, &l, "U", ignored, sizeof ignored) == 0 &&
            (l == total * 4 || l == total * 8)) {
            double *u = malloc(out->count * sizeof *u);
            if (u) {
                for (size_t i = 0; i < out->count; ++i)
                    u[i] = l == total * 4 ? rd_f32(p + 4 * i, swap) : rd_f64(p + 8 * i, swap);
                if (add_attr(out, "u", u, err, errlen)) {
                    replay_data_free(out);
                    return -1;
                }
            }
        }
    }
    if (box > 0 && isfinite(box)) {
        out->has_box = 1;
        for (int a = 0; a < 3; ++a) {
            out->box_lo[a] = 0;
            out->box_hi[a] = box;
        }
    }
    if (isfinite(time)) {
        out->has_time = 1;
        out->time = time;
    }
    snprintf(out->format, sizeof out->format, "gadget1");
    return 0;
}

/* ------------------------------------------------------------------ NumPy .npy */

int replay_read_npy_memory(const void *buf, size_t len, replay_data *out, char *err, size_t errlen)
{
    memset(out, 0, sizeof *out);
    const unsigned char *b = buf;
    if (!b || len < 10 || memcmp(b, "\x93NUMPY", 6) != 0)
        return fail(err, errlen, "npy: no \\x93NUMPY magic (not a .npy file)");
    int major = b[6];
    size_t hl, hoff;
    if (major == 1) {
        hl = (size_t)b[8] | (size_t)b[9] << 8;
        hoff = 10;
    } else if (major == 2 || major == 3) {
        if (len < 12)
            return fail(err, errlen, "npy: file too short");
        hl = rd_u32(b + 8, 0);
        hoff = 12;
    } else
        return fail(err, errlen, "npy: format version %d is not 1, 2 or 3", major);
    if (hl > len - hoff)
        return fail(err, errlen, "npy: the header claims %zu bytes, the file has %zu after it",
                    hl, len - hoff);
    char hdr[4096];
    if (hl >= sizeof hdr)
        return fail(err, errlen, "npy: header of %zu bytes is too long", hl);
    memcpy(hdr, b + hoff, hl);
    hdr[hl] = 0;
    const char *d = strstr(hdr, "'descr'");
    const char *fo = strstr(hdr, "'fortran_order'");
    const char *sh = strstr(hdr, "'shape'");
    if (!d || !fo || !sh)
        return fail(err, errlen, "npy: header lacks descr, fortran_order or shape: %s", hdr);
    int width;
    if (strstr(d, "'<f4'") == d + strspn(d + 7, " :") + 7)
        width = 4;
    else if (strstr(d, "'<f8'") == d + strspn(d + 7, " :") + 7)
        width = 8;
    else
        return fail(err, errlen, "npy: dtype must be '<f4' or '<f8' (little-endian float): %s", hdr);
    fo += 15;
    fo += strspn(fo, " :");
    if (strncmp(fo, "False", 5) != 0)
        return fail(err, errlen, "npy: only C order arrays are read (fortran_order is not False)");
    sh += 7;
    sh += strspn(sh, " :");
    unsigned long long n = 0, c = 0;
    char close = 0;
    if (sscanf(sh, "(%llu , %llu %c", &n, &c, &close) != 3 || c != 3 || close != ')' || n == 0)
        return fail(err, errlen, "npy: shape must be (N, 3) with N > 0: %s", sh);
    size_t data = hoff + hl;
    if (n > (len - data) / (3 * (size_t)width))
        return fail(err, errlen, "npy: shape (%llu, 3) needs %llu bytes of data, the file has %zu",
                    n, n * 3 * (unsigned long long)width, len - data);
    out->count = (size_t)n;
    out->pos = malloc(3 * out->count * sizeof *out->pos);
    if (!out->pos)
        return fail(err, errlen, "npy: out of memory for %zu points", out->count);
    for (size_t i = 0; i < 3 * out->count; ++i) {
        out->pos[i] = width == 4 ? rd_f32(b + data + 4 * i, 0) : rd_f64(b + data + 8 * i, 0);
        if (!isfinite(out->pos[i])) {
            replay_data_free(out);
            return fail(err, errlen, "npy: point %zu has a non-finite coordinate", i / 3);
        }
    }
    snprintf(out->format, sizeof out->format, "npy");
    return 0;
}

/* ------------------------------------------------------------------ Enzo hierarchy */

/* Reads up to n numbers after "key =" on a line. */
static int parse_numbers(const char *line, const char *key, double *v, int n)
{
    size_t kl = strlen(key);
    if (strncmp(line, key, kl) != 0 || (line[kl] != ' ' && line[kl] != '=' && line[kl] != '\t'))
        return -1;
    const char *p = line + kl;
    p += strspn(p, " \t");
    if (*p != '=')
        return -1;
    ++p;
    for (int i = 0; i < n; ++i) {
        char *end;
        errno = 0;
        v[i] = strtod(p, &end);
        if (end == p || errno == ERANGE || !isfinite(v[i]))
            return -2;
        p = end;
    }
    p += strspn(p, " \t\r");
    return *p == 0 ? 0 : -2;
}

int replay_parse_enzo_hierarchy(const char *text, size_t len, replay_enzo_grid **grids, size_t *count,
                                char *err, size_t errlen)
{
    *grids = NULL;
    *count = 0;
    size_t cap = 0, n = 0;
    replay_enzo_grid *g = NULL;
    enum { HAVE_RANK = 1, HAVE_DIM = 2, HAVE_START = 4, HAVE_END = 8, HAVE_LEFT = 16, HAVE_RIGHT = 32 };
    unsigned have = 0;
    double dim[3] = {0}, start[3] = {0}, end[3] = {0};
    size_t pos = 0;
    int lineno = 0;
    char line[1024];
#define HFAIL(...) do { fail(err, errlen, __VA_ARGS__); free(g); return -1; } while (0)
    for (;;) {
        int at_end = pos >= len;
        size_t ll = 0;
        if (!at_end) {
            ++lineno;
            size_t e = pos;
            while (e < len && text[e] != '\n')
                ++e;
            ll = e - pos;
            if (ll >= sizeof line)
                HFAIL("hierarchy line %d: longer than %zu characters", lineno, sizeof line - 1);
            memcpy(line, text + pos, ll);
            line[ll] = 0;
            pos = e + 1;
        }
        double v[3];
        int is_new = !at_end && parse_numbers(line, "Grid", v, 1) == 0;
        if ((is_new || at_end) && n > 0) {
            /* close the previous grid */
            replay_enzo_grid *c = &g[n - 1];
            if ((have & 63) != 63)
                HFAIL("hierarchy: Grid %ld lacks one of GridRank, GridDimension, GridStartIndex, "
                      "GridEndIndex, GridLeftEdge, GridRightEdge", c->id);
            for (int a = 0; a < 3; ++a) {
                if (!(start[a] >= 0 && start[a] <= end[a] && end[a] < dim[a] && dim[a] < 1e9))
                    HFAIL("hierarchy: Grid %ld axis %d: want 0 <= start %g <= end %g < dimension %g",
                          c->id, a, start[a], end[a], dim[a]);
                if (!(c->left[a] < c->right[a]))
                    HFAIL("hierarchy: Grid %ld axis %d: left edge %g is not below right edge %g",
                          c->id, a, c->left[a], c->right[a]);
                c->dims[a] = (int64_t)(end[a] - start[a]) + 1;
            }
        }
        if (at_end)
            break;
        if (is_new) {
            if (v[0] != (double)(n + 1))
                HFAIL("hierarchy line %d: Grid %g, want Grid %zu (grids numbered in order)",
                      lineno, v[0], n + 1);
            if (n == cap) {
                cap = cap ? 2 * cap : 16;
                replay_enzo_grid *ng = realloc(g, cap * sizeof *g);
                if (!ng)
                    HFAIL("hierarchy: out of memory");
                g = ng;
            }
            memset(&g[n], 0, sizeof g[n]);
            g[n].id = (long)(n + 1);
            ++n;
            have = 0;
            continue;
        }
        if (n == 0)
            continue;
        replay_enzo_grid *c = &g[n - 1];
        int r;
        if ((r = parse_numbers(line, "GridRank", v, 1)) != -1) {
            if (r || v[0] != 3)
                HFAIL("hierarchy line %d: GridRank must be 3", lineno);
            have |= HAVE_RANK;
        } else if ((r = parse_numbers(line, "GridDimension", dim, 3)) != -1) {
            if (r)
                HFAIL("hierarchy line %d: GridDimension: want 3 numbers", lineno);
            have |= HAVE_DIM;
        } else if ((r = parse_numbers(line, "GridStartIndex", start, 3)) != -1) {
            if (r)
                HFAIL("hierarchy line %d: GridStartIndex: want 3 numbers", lineno);
            have |= HAVE_START;
        } else if ((r = parse_numbers(line, "GridEndIndex", end, 3)) != -1) {
            if (r)
                HFAIL("hierarchy line %d: GridEndIndex: want 3 numbers", lineno);
            have |= HAVE_END;
        } else if ((r = parse_numbers(line, "GridLeftEdge", c->left, 3)) != -1) {
            if (r)
                HFAIL("hierarchy line %d: GridLeftEdge: want 3 numbers", lineno);
            have |= HAVE_LEFT;
        } else if ((r = parse_numbers(line, "GridRightEdge", c->right, 3)) != -1) {
            if (r)
                HFAIL("hierarchy line %d: GridRightEdge: want 3 numbers", lineno);
            have |= HAVE_RIGHT;
        } else if ((r = parse_numbers(line, "Time", v, 1)) != -1) {
            if (r == 0)
                c->time = v[0];
        } else if ((r = parse_numbers(line, "NumberOfParticles", v, 1)) != -1) {
            if (r || v[0] < 0 || v[0] > 1e15)
                HFAIL("hierarchy line %d: NumberOfParticles: want a count", lineno);
            c->particles = (long)v[0];
        } else if (strncmp(line, "BaryonFileName", 14) == 0 ||
                   (strncmp(line, "ParticleFileName", 16) == 0 && !c->file[0])) {
            const char *p = strchr(line, '=');
            if (p) {
                ++p;
                p += strspn(p, " \t");
                const char *slash = strrchr(p, '/');
                if (slash)
                    p = slash + 1;
                size_t fl = strcspn(p, " \t\r");
                if (fl == 0 || fl >= sizeof c->file)
                    HFAIL("hierarchy line %d: bad file name", lineno);
                memcpy(c->file, p, fl);
                c->file[fl] = 0;
            }
        }
    }
#undef HFAIL
    if (n == 0)
        return fail(err, errlen, "hierarchy: no 'Grid = 1' found (not an Enzo .hierarchy file)");
    *grids = g;
    *count = n;
    return 0;
}

/* ------------------------------------------------------------------ HDF5 readers */

#ifdef INSITU_REPLAY_HAVE_HDF5

int replay_have_hdf5(void) { return 1; }

/* Reads the whole dataset `name` of `loc` as doubles; rank and dims into *rank, dims. */
static int h5_read_doubles(hid_t loc, const char *name, int want_rank, hsize_t dims[3], double **out,
                           const char *where, char *err, size_t errlen)
{
    *out = NULL;
    if (H5Lexists(loc, name, H5P_DEFAULT) <= 0)
        return fail(err, errlen, "%s: no dataset '%s'", where, name);
    hid_t ds = H5Dopen2(loc, name, H5P_DEFAULT);
    if (ds < 0)
        return fail(err, errlen, "%s: cannot open dataset '%s'", where, name);
    hid_t sp = H5Dget_space(ds);
    int rank = H5Sget_simple_extent_ndims(sp);
    int rc = -1;
    if (rank != want_rank) {
        fail(err, errlen, "%s: dataset '%s' has rank %d, want %d", where, name, rank, want_rank);
        goto done;
    }
    H5Sget_simple_extent_dims(sp, dims, NULL);
    hid_t t = H5Dget_type(ds);
    H5T_class_t cls = H5Tget_class(t);
    H5Tclose(t);
    if (cls != H5T_FLOAT && cls != H5T_INTEGER) {
        fail(err, errlen, "%s: dataset '%s' is not numeric", where, name);
        goto done;
    }
    size_t n = 1;
    for (int i = 0; i < rank; ++i) {
        if (dims[i] == 0 || n > ((size_t)-1 / sizeof(double)) / dims[i]) {
            fail(err, errlen, "%s: dataset '%s' is empty or too large", where, name);
            goto done;
        }
        n *= (size_t)dims[i];
    }
    *out = malloc(n * sizeof **out);
    if (!*out) {
        fail(err, errlen, "%s: out of memory for '%s'", where, name);
        goto done;
    }
    if (H5Dread(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, *out) < 0) {
        free(*out);
        *out = NULL;
        fail(err, errlen, "%s: reading dataset '%s' failed", where, name);
        goto done;
    }
    rc = 0;
done:
    H5Sclose(sp);
    H5Dclose(ds);
    return rc;
}

/* Appends n particles' x/y/z arrays to d->pos. */
static int append_positions(replay_data *d, const double *x, const double *y, const double *z, size_t n,
                            char *err, size_t errlen)
{
    double *np = realloc(d->pos, 3 * (d->count + n) * sizeof *np);
    if (!np)
        return fail(err, errlen, "out of memory for %zu particles", d->count + n);
    d->pos = np;
    for (size_t i = 0; i < n; ++i) {
        double *p = np + 3 * (d->count + i);
        p[0] = x[i];
        p[1] = y[i];
        p[2] = z[i];
        if (!isfinite(p[0]) || !isfinite(p[1]) || !isfinite(p[2]))
            return fail(err, errlen, "particle %zu has a non-finite coordinate", d->count + i);
    }
    d->count += n;
    return 0;
}

static int ends_with(const char *s, const char *suffix)
{
    size_t a = strlen(s), b = strlen(suffix);
    return a >= b && strcmp(s + a - b, suffix) == 0;
}

int replay_read_enzo(const char *path, const char *field, replay_data *out, char *err, size_t errlen)
{
    memset(out, 0, sizeof *out);
    if (!field || !*field)
        field = "Density";
    /* base: the parameter file's path */
    char base[4096];
    if (snprintf(base, sizeof base, "%s", path) >= (int)sizeof base)
        return fail(err, errlen, "%s: path too long", path);
    if (ends_with(base, ".hierarchy"))
        base[strlen(base) - 10] = 0;
    else {
        char *dot = strrchr(base, '.');
        if (dot && strncmp(dot, ".cpu", 4) == 0 && strspn(dot + 4, "0123456789") == strlen(dot + 4) &&
            dot[4])
            *dot = 0;
    }
    char hpath[4200], dir[4096];
    snprintf(hpath, sizeof hpath, "%s.hierarchy", base);
    snprintf(dir, sizeof dir, "%s", base);
    char *slash = strrchr(dir, '/');
    if (slash)
        slash[1] = 0;
    else
        dir[0] = 0;

    unsigned char *text;
    size_t tlen;
    if (replay_read_file(hpath, &text, &tlen, err, errlen))
        return -1;
    replay_enzo_grid *g;
    size_t ng;
    int rc = replay_parse_enzo_hierarchy((const char *)text, tlen, &g, &ng, err, errlen);
    free(text);
    if (rc)
        return -1;

    /* The cycle number, from the parameter file when it is there. */
    unsigned char *ptext;
    size_t plen;
    char ignored[8];
    if (replay_read_file(base, &ptext, &plen, ignored, sizeof ignored) == 0) {
        const char *c = strstr((const char *)ptext, "InitialCycleNumber");
        if (c) {
            c = strchr(c, '=');
            if (c) {
                out->has_cycle = 1;
                out->cycle = strtol(c + 1, NULL, 10);
            }
        }
        free(ptext);
    }

    H5Eset_auto2(H5E_DEFAULT, NULL, NULL);  /* HDF5 prints its error stack by default */
    hid_t file = -1;
    char open_name[4600] = "";
    rc = -1;
    for (size_t gi = 0; gi < ng; ++gi) {
        if (gi > 0 && g[gi].particles == 0)
            continue;
        if (!g[gi].file[0]) {
            fail(err, errlen, "%s: Grid %ld names no BaryonFileName", hpath, g[gi].id);
            goto done;
        }
        char fpath[4600];
        snprintf(fpath, sizeof fpath, "%s%s", dir, g[gi].file);
        if (strcmp(fpath, open_name) != 0) {
            if (file >= 0)
                H5Fclose(file);
            file = H5Fopen(fpath, H5F_ACC_RDONLY, H5P_DEFAULT);
            if (file < 0) {
                fail(err, errlen, "%s: cannot open as HDF5 (Grid %ld's data)", fpath, g[gi].id);
                goto done;
            }
            snprintf(open_name, sizeof open_name, "%s", fpath);
        }
        char gname[64], where[4700];
        snprintf(gname, sizeof gname, "/Grid%08ld", g[gi].id);
        snprintf(where, sizeof where, "%s:%s", fpath, gname);
        if (H5Lexists(file, gname, H5P_DEFAULT) <= 0) {
            fail(err, errlen, "%s: no group %s", fpath, gname);
            goto done;
        }
        hid_t grp = H5Gopen2(file, gname, H5P_DEFAULT);
        if (grp < 0) {
            fail(err, errlen, "%s: cannot open group", where);
            goto done;
        }
        hsize_t dims[3];
        if (gi == 0) {
            if (h5_read_doubles(grp, field, 3, dims, &out->grid, where, err, errlen)) {
                H5Gclose(grp);
                goto done;
            }
            /* stored C [z][y][x] without ghost zones */
            for (int a = 0; a < 3; ++a)
                if ((int64_t)dims[2 - a] != g[0].dims[a]) {
                    fail(err, errlen, "%s/%s: dimensions %llu x %llu x %llu (z, y, x), but the "
                         "hierarchy says %lld x %lld x %lld active cells (x, y, z)", where, field,
                         (unsigned long long)dims[0], (unsigned long long)dims[1],
                         (unsigned long long)dims[2], (long long)g[0].dims[0],
                         (long long)g[0].dims[1], (long long)g[0].dims[2]);
                    H5Gclose(grp);
                    goto done;
                }
            out->has_grid = 1;
            for (int a = 0; a < 3; ++a) {
                out->dims[a] = g[0].dims[a];
                out->spacing[a] = (g[0].right[a] - g[0].left[a]) / (double)g[0].dims[a];
                out->origin[a] = g[0].left[a] + 0.5 * out->spacing[a];
                out->has_box = 1;
                out->box_lo[a] = g[0].left[a];
                out->box_hi[a] = g[0].right[a];
            }
            snprintf(out->grid_name, sizeof out->grid_name, "%s", field);
            out->has_time = 1;
            out->time = g[0].time;
        }
        if (g[gi].particles > 0) {
            double *x = NULL, *y = NULL, *z = NULL, *m = NULL;
            hsize_t dx[3], dy[3], dz[3], dm[3];
            int bad = h5_read_doubles(grp, "particle_position_x", 1, dx, &x, where, err, errlen) ||
                      h5_read_doubles(grp, "particle_position_y", 1, dy, &y, where, err, errlen) ||
                      h5_read_doubles(grp, "particle_position_z", 1, dz, &z, where, err, errlen);
            if (!bad && (dx[0] != dy[0] || dx[0] != dz[0] || dx[0] != (hsize_t)g[gi].particles)) {
                fail(err, errlen, "%s: particle_position_x/y/z have %llu/%llu/%llu entries, the "
                     "hierarchy says %ld particles", where, (unsigned long long)dx[0],
                     (unsigned long long)dy[0], (unsigned long long)dz[0], g[gi].particles);
                bad = 1;
            }
            char merr[8];
            int have_m = !bad && h5_read_doubles(grp, "particle_mass", 1, dm, &m, where, merr, sizeof merr) == 0 &&
                         dm[0] == dx[0];
            size_t first = out->count;
            if (!bad)
                bad = append_positions(out, x, y, z, (size_t)dx[0], err, errlen);
            if (!bad) {
                /* particle_mass, kept only while every grid so far has it */
                if (first == 0 && have_m) {
                    if (add_attr(out, "particle_mass", m, err, errlen))
                        bad = 1;
                    m = NULL;
                } else if (out->attr_count == 1 && have_m) {
                    double *nm = realloc(out->attr[0], out->count * sizeof *nm);
                    if (nm) {
                        memcpy(nm + first, m, (size_t)dx[0] * sizeof *nm);
                        out->attr[0] = nm;
                    } else {
                        fail(err, errlen, "out of memory for particle_mass");
                        bad = 1;
                    }
                } else if (out->attr_count == 1) {
                    free(out->attr[0]);
                    out->attr_count = 0;
                }
            }
            free(x);
            free(y);
            free(z);
            free(m);
            if (bad) {
                H5Gclose(grp);
                goto done;
            }
        }
        H5Gclose(grp);
    }
    out->enzo_grids = (int)ng;
    snprintf(out->format, sizeof out->format, "enzo");
    rc = 0;
done:
    if (file >= 0)
        H5Fclose(file);
    free(g);
    if (rc)
        replay_data_free(out);
    return rc;
}

/* A numeric scalar attribute of a group (double), or NaN when it is absent. */
static double h5_attr_double(hid_t loc, const char *name)
{
    double v = NAN;
    if (H5Aexists(loc, name) <= 0)
        return v;
    hid_t a = H5Aopen(loc, name, H5P_DEFAULT);
    if (a < 0)
        return v;
    hid_t sp = H5Aget_space(a);
    hssize_t n = H5Sget_simple_extent_npoints(sp);
    if (n >= 1) {
        double *tmp = malloc((size_t)n * sizeof *tmp);
        if (tmp && H5Aread(a, H5T_NATIVE_DOUBLE, tmp) >= 0)
            v = tmp[0];
        free(tmp);
    }
    H5Sclose(sp);
    H5Aclose(a);
    return v;
}

int replay_read_gadget_hdf5(const char *path, replay_data *out, char *err, size_t errlen)
{
    memset(out, 0, sizeof *out);
    H5Eset_auto2(H5E_DEFAULT, NULL, NULL);
    hid_t file = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
    if (file < 0)
        return fail(err, errlen, "%s: cannot open as HDF5", path);
    int rc = -1;
    hid_t grp = -1;
    double *pos = NULL, *h = NULL;
    char where[4200];
    snprintf(where, sizeof where, "%s:/PartType0", path);
    if (H5Lexists(file, "/PartType0", H5P_DEFAULT) <= 0) {
        fail(err, errlen, "%s: no group /PartType0 (not a Gadget HDF5 snapshot)", path);
        goto done;
    }
    grp = H5Gopen2(file, "/PartType0", H5P_DEFAULT);
    hsize_t dims[3];
    if (h5_read_doubles(grp, "Coordinates", 2, dims, &pos, where, err, errlen))
        goto done;
    if (dims[1] != 3) {
        fail(err, errlen, "%s/Coordinates: shape (%llu, %llu), want (N, 3)", where,
             (unsigned long long)dims[0], (unsigned long long)dims[1]);
        goto done;
    }
    out->count = (size_t)dims[0];
    for (size_t i = 0; i < 3 * out->count; ++i)
        if (!isfinite(pos[i])) {
            fail(err, errlen, "%s/Coordinates: particle %zu has a non-finite coordinate", where, i / 3);
            goto done;
        }
    out->pos = pos;
    pos = NULL;
    if (H5Lexists(grp, "SmoothingLength", H5P_DEFAULT) > 0) {
        hsize_t hd[3];
        if (h5_read_doubles(grp, "SmoothingLength", 1, hd, &h, where, err, errlen))
            goto done;
        if (hd[0] != dims[0]) {
            fail(err, errlen, "%s/SmoothingLength: %llu entries for %zu particles", where,
                 (unsigned long long)hd[0], out->count);
            goto done;
        }
        for (size_t i = 0; i < out->count; ++i)
            if (!(h[i] > 0) || !isfinite(h[i])) {
                fail(err, errlen, "%s/SmoothingLength: particle %zu has %g, want > 0", where, i, h[i]);
                goto done;
            }
        out->radius = h;
        h = NULL;
    }
    static const char *const attrs[][2] = {
        {"Masses", "mass"}, {"InternalEnergy", "u"}, {"Density", "density"}};
    for (size_t a = 0; a < sizeof attrs / sizeof attrs[0]; ++a) {
        if (H5Lexists(grp, attrs[a][0], H5P_DEFAULT) <= 0)
            continue;
        hsize_t ad[3];
        double *v;
        char ignored[8];
        if (h5_read_doubles(grp, attrs[a][0], 1, ad, &v, where, ignored, sizeof ignored) == 0) {
            if (ad[0] == dims[0]) {
                if (add_attr(out, attrs[a][1], v, err, errlen))
                    goto done;
            } else
                free(v);
        }
    }
    if (H5Lexists(file, "/Header", H5P_DEFAULT) > 0) {
        hid_t hg = H5Gopen2(file, "/Header", H5P_DEFAULT);
        if (hg >= 0) {
            double box = h5_attr_double(hg, "BoxSize"), t = h5_attr_double(hg, "Time");
            /* Gadget keeps the mass of equal-mass particles in the header's MassTable (its
             * first entry: the gas) instead of a Masses dataset */
            double m0 = h5_attr_double(hg, "MassTable");
            int have_mass = 0;
            for (size_t a = 0; a < out->attr_count; ++a)
                have_mass |= !strcmp(out->attr_name[a], "mass");
            if (!have_mass && m0 > 0 && isfinite(m0) && out->count > 0) {
                double *m = malloc(out->count * sizeof *m);
                if (!m) {
                    H5Gclose(hg);
                    fail(err, errlen, "%s: out of memory for %zu masses", path, out->count);
                    goto done;
                }
                for (size_t i = 0; i < out->count; ++i)
                    m[i] = m0;
                if (add_attr(out, "mass", m, err, errlen)) {
                    H5Gclose(hg);
                    goto done;
                }
            }
            if (box > 0 && isfinite(box)) {
                out->has_box = 1;
                for (int k = 0; k < 3; ++k) {
                    out->box_lo[k] = 0;
                    out->box_hi[k] = box;
                }
            }
            if (isfinite(t)) {
                out->has_time = 1;
                out->time = t;
            }
            H5Gclose(hg);
        }
    }
    snprintf(out->format, sizeof out->format, "gadget-hdf5");
    rc = 0;
done:
    free(pos);
    free(h);
    if (grp >= 0)
        H5Gclose(grp);
    H5Fclose(file);
    if (rc)
        replay_data_free(out);
    return rc;
}

#else

int replay_have_hdf5(void) { return 0; }

int replay_read_enzo(const char *path, const char *field, replay_data *out, char *err, size_t errlen)
{
    (void)field;
    memset(out, 0, sizeof *out);
    return fail(err, errlen, "%s: this insitu_replay was built without HDF5 (libhdf5-dev), so it "
                "cannot read Enzo outputs", path);
}

int replay_read_gadget_hdf5(const char *path, replay_data *out, char *err, size_t errlen)
{
    memset(out, 0, sizeof *out);
    return fail(err, errlen, "%s: this insitu_replay was built without HDF5 (libhdf5-dev), so it "
                "cannot read Gadget HDF5 snapshots", path);
}

#endif

/* ------------------------------------------------------------------ k nearest neighbours */

/* An implicit k-d tree: idx[lo, hi) is one node whose splitting point is idx[mid],
 * mid = (lo + hi) / 2, split along axis[mid]; the left half holds points not above it on
 * that axis, the right half points not below it. Built by quickselect, so O(n log n). */
typedef struct kd {
    const double *pos;
    size_t *idx;
    unsigned char *axis;
} kd;

static void kd_select(kd *t, size_t lo, size_t hi, size_t k, int a)
{
    /* Partition idx[lo, hi) so that idx[k] is the k-th by coordinate a. */
    while (hi - lo > 1) {
        size_t m = lo + (hi - lo) / 2;
        double pivot = t->pos[3 * t->idx[m] + a];
        size_t i = lo, j = hi - 1;
        while (i <= j) {
            while (t->pos[3 * t->idx[i] + a] < pivot)
                ++i;
            while (t->pos[3 * t->idx[j] + a] > pivot)
                --j;
            if (i <= j) {
                size_t s = t->idx[i];
                t->idx[i] = t->idx[j];
                t->idx[j] = s;
                ++i;
                if (j == 0)
                    break;
                --j;
            }
        }
        /* now [lo, j] <= pivot <= [i, hi) */
        if (k <= j && j + 1 > lo)
            hi = j + 1;
        else if (k >= i)
            lo = i;
        else
            return;
    }
}

static void kd_build(kd *t, size_t lo, size_t hi)
{
    while (hi - lo > 1) {
        double mn[3] = {INFINITY, INFINITY, INFINITY}, mx[3] = {-INFINITY, -INFINITY, -INFINITY};
        for (size_t i = lo; i < hi; ++i)
            for (int a = 0; a < 3; ++a) {
                double v = t->pos[3 * t->idx[i] + a];
                mn[a] = v < mn[a] ? v : mn[a];
                mx[a] = v > mx[a] ? v : mx[a];
            }
        int a = 0;
        for (int b = 1; b < 3; ++b)
            if (mx[b] - mn[b] > mx[a] - mn[a])
                a = b;
        size_t mid = lo + (hi - lo) / 2;
        kd_select(t, lo, hi, mid, a);
        t->axis[mid] = (unsigned char)a;
        kd_build(t, lo, mid);
        lo = mid + 1;
    }
}

typedef struct knn_heap {
    int k, n;
    double *d2;   /* max-heap of squared distances */
} knn_heap;

static void heap_push(knn_heap *h, double d2)
{
    if (h->n < h->k) {
        int i = h->n++;
        h->d2[i] = d2;
        while (i > 0 && h->d2[(i - 1) / 2] < h->d2[i]) {
            double s = h->d2[i];
            h->d2[i] = h->d2[(i - 1) / 2];
            h->d2[(i - 1) / 2] = s;
            i = (i - 1) / 2;
        }
    } else if (d2 < h->d2[0]) {
        h->d2[0] = d2;
        int i = 0;
        for (;;) {
            int l = 2 * i + 1, r = l + 1, m = i;
            if (l < h->n && h->d2[l] > h->d2[m])
                m = l;
            if (r < h->n && h->d2[r] > h->d2[m])
                m = r;
            if (m == i)
                break;
            double s = h->d2[i];
            h->d2[i] = h->d2[m];
            h->d2[m] = s;
            i = m;
        }
    }
}

static void kd_query(const kd *t, size_t lo, size_t hi, const double q[3], size_t self, knn_heap *h)
{
    while (hi > lo) {
        size_t mid = lo + (hi - lo) / 2;
        size_t p = t->idx[mid];
        const double *x = t->pos + 3 * p;
        if (p != self) {
            double dx = x[0] - q[0], dy = x[1] - q[1], dz = x[2] - q[2];
            heap_push(h, dx * dx + dy * dy + dz * dz);
        }
        if (hi - lo == 1)
            return;
        int a = t->axis[mid];
        double diff = q[a] - x[a];
        size_t nlo = diff <= 0 ? lo : mid + 1, nhi = diff <= 0 ? mid : hi;
        size_t flo = diff <= 0 ? mid + 1 : lo, fhi = diff <= 0 ? hi : mid;
        kd_query(t, nlo, nhi, q, self, h);
        if (h->n == h->k && diff * diff > h->d2[0])
            return;
        lo = flo;
        hi = fhi;
    }
}

int replay_knn_radii(const double *pos, size_t n, int k, double *radius, char *err, size_t errlen)
{
    if (!pos || !radius || n == 0 || k < 1)
        return fail(err, errlen, "knn radii: need points and k >= 1 (got n = %zu, k = %d)", n, k);
    if (n == 1) {
        radius[0] = 1.0;
        return 0;
    }
    if ((size_t)k > n - 1)
        k = (int)(n - 1);
    kd t = {pos, malloc(n * sizeof(size_t)), malloc(n)};
    double *heap = malloc((size_t)k * sizeof *heap);
    if (!t.idx || !t.axis || !heap) {
        free(t.idx);
        free(t.axis);
        free(heap);
        return fail(err, errlen, "knn radii: out of memory for %zu points", n);
    }
    for (size_t i = 0; i < n; ++i)
        t.idx[i] = i;
    kd_build(&t, 0, n);
    double smallest = INFINITY;
    for (size_t i = 0; i < n; ++i) {
        knn_heap h = {k, 0, heap};
        kd_query(&t, 0, n, pos + 3 * i, i, &h);
        radius[i] = sqrt(h.d2[0]);
        if (radius[i] > 0 && radius[i] < smallest)
            smallest = radius[i];
    }
    if (!isfinite(smallest)) {
        double mn[3] = {INFINITY, INFINITY, INFINITY}, mx[3] = {-INFINITY, -INFINITY, -INFINITY};
        for (size_t i = 0; i < n; ++i)
            for (int a = 0; a < 3; ++a) {
                mn[a] = fmin(mn[a], pos[3 * i + a]);
                mx[a] = fmax(mx[a], pos[3 * i + a]);
            }
        double diag = sqrt((mx[0] - mn[0]) * (mx[0] - mn[0]) + (mx[1] - mn[1]) * (mx[1] - mn[1]) +
                           (mx[2] - mn[2]) * (mx[2] - mn[2]));
        smallest = diag > 0 ? 1e-6 * diag : 1.0;
    }
    for (size_t i = 0; i < n; ++i)
        if (!(radius[i] > 0))
            radius[i] = smallest;
    free(t.idx);
    free(t.axis);
    free(heap);
    return 0;
}

double replay_default_constant_radius(const double *pos, size_t n)
{
    if (!pos || n < 2)
        return 1.0;
    double mn[3] = {INFINITY, INFINITY, INFINITY}, mx[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (size_t i = 0; i < n; ++i)
        for (int a = 0; a < 3; ++a) {
            mn[a] = fmin(mn[a], pos[3 * i + a]);
            mx[a] = fmax(mx[a], pos[3 * i + a]);
        }
    double ext[3], big = 0;
    for (int a = 0; a < 3; ++a) {
        ext[a] = mx[a] - mn[a];
        big = fmax(big, ext[a]);
    }
    if (!(big > 0))
        return 1.0;
    double vol = 1;
    for (int a = 0; a < 3; ++a)
        vol *= ext[a] > 1e-9 * big ? ext[a] : big;
    return 0.5 * cbrt(vol / (double)n);
}

/* ------------------------------------------------------------------ particle deposit */

int replay_deposit_grid(replay_data *d, int n, char *err, size_t errlen)
{
    if (!d || d->count == 0 || n < 2 || n > 1024)
        return fail(err, errlen, "deposit: need particles and 2 <= n <= 1024 (got n = %d)", n);
    double mn[3] = {INFINITY, INFINITY, INFINITY}, mx[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (size_t i = 0; i < d->count; ++i)
        for (int a = 0; a < 3; ++a) {
            mn[a] = fmin(mn[a], d->pos[3 * i + a]);
            mx[a] = fmax(mx[a], d->pos[3 * i + a]);
        }
    double ext = 0;
    for (int a = 0; a < 3; ++a)
        ext = fmax(ext, mx[a] - mn[a]);
    if (!(ext > 0))
        ext = 1;
    /* n cells over the extent plus one cell each side; cubic cells */
    double h = ext / (n - 2);
    size_t cells = (size_t)n * n * n;
    double *g = calloc(cells, sizeof *g);
    if (!g)
        return fail(err, errlen, "deposit: out of memory for a %d^3 grid", n);
    double origin[3];
    for (int a = 0; a < 3; ++a)
        origin[a] = 0.5 * (mn[a] + mx[a]) - 0.5 * (n - 1) * h;  /* centre of cell 0 */
    for (size_t i = 0; i < d->count; ++i) {
        double f[3];
        int c[3];
        for (int a = 0; a < 3; ++a) {
            double u = (d->pos[3 * i + a] - origin[a]) / h;
            c[a] = (int)floor(u);
            if (c[a] < 0)
                c[a] = 0;
            if (c[a] > n - 2)
                c[a] = n - 2;
            f[a] = u - c[a];
            f[a] = f[a] < 0 ? 0 : f[a] > 1 ? 1 : f[a];
        }
        for (int dz = 0; dz < 2; ++dz)
            for (int dy = 0; dy < 2; ++dy)
                for (int dx = 0; dx < 2; ++dx) {
                    double w = (dx ? f[0] : 1 - f[0]) * (dy ? f[1] : 1 - f[1]) * (dz ? f[2] : 1 - f[2]);
                    g[(size_t)(c[0] + dx) + (size_t)n * ((size_t)(c[1] + dy) + (size_t)n * (size_t)(c[2] + dz))] +=
                        w;
                }
    }
    double inv = 1.0 / (h * h * h);
    for (size_t i = 0; i < cells; ++i)
        g[i] *= inv;
    free(d->grid);
    d->grid = g;
    d->has_grid = 1;
    for (int a = 0; a < 3; ++a) {
        d->dims[a] = n;
        d->origin[a] = origin[a];
        d->spacing[a] = h;
    }
    snprintf(d->grid_name, sizeof d->grid_name, "particle_density");
    return 0;
}
