/* octree/root_box.c -- the particles' checks and the root box they are fitted to.
 *
 * ROOT BOX. A function of the particle set alone (so an updated tree can equal a fresh build)
 * that stays put while particles move a little. In double: lo = min(c - r), hi = max(c + r)
 * per axis, ext = max(hi - lo); G = 2^(ilogb(ext) - 4) (1/16 to 1/32 of ext); the box
 * [floor(lo / G) G, ceil(hi / G) G] per axis, and the cube of its largest side centred on it:
 * root_size = max(side), root_min = box centre - root_size / 2, all multiples of G / 2, so
 * exact (a scene moved by a multiple of G builds the same tree), at most 2G = ext / 8 larger
 * than the spheres' extent. The box changes only when lo or hi crosses a multiple of G or ext
 * crosses a power of two; insitu__octree_update then leaves the tree alone and the caller
 * rebuilds (every cell boundary moves: nothing of the old tree survives). Why not keep a
 * grown box between steps: then the tree would depend on history, and a fresh build (a
 * restart, a second renderer) would give a different tree and different pixels. When G is
 * below the coordinates' resolution (|coordinate| / G >= 2^52) the box is not snapped. If a
 * sphere still pokes out, the cube is grown until all fit. An update given the changed slots
 * (insitu__octree_update_listed) keeps the root without a pass over all particles when no
 * changed sphere made a face of the spheres' box or its smallest radius before, none reaches
 * past them now, and the first cube tried fitted every centre
 * (insitu__octree_listed_root_same); otherwise the box is found again from all of them.
 * Zero particles: root_min = 0, size = 1, and the root's 8 children are empty leaves.
 */
#include "octree/octree_int.h"

#include <float.h>

#define ROOT_SNAP_BITS 4     /* root box snapped to 1/16 .. 1/32 of the extent */

/* The first particle of [i0, i1) that is not finite or has a radius not > 0, or i1. */
static size_t first_bad(const insitu__particle_set *ps, size_t i0, size_t i1)
{
    for (size_t i = i0; i < i1; ++i) {
        const double *c = ps->pos + 3 * i;
        double r = ps->radius[i];
        if (!isfinite(c[0]) || !isfinite(c[1]) || !isfinite(c[2]) || !(r > 0.0) || !isfinite(r))
            return i;
    }
    return i1;
}

/* One particle's centre finite and radius finite and > 0; particle_error names what is not. */
static inline bool particle_ok(const insitu__particle_set *ps, size_t i)
{
    const double *c = ps->pos + 3 * i;
    double r = ps->radius[i];
    return isfinite(c[0]) && isfinite(c[1]) && isfinite(c[2]) && r > 0.0 && isfinite(r);
}

static insitu_result particle_error(const insitu__particle_set *ps, size_t i, insitu__msg *m)
{
    const double *c = ps->pos + 3 * i;
    double r = ps->radius[i];
    if (!isfinite(c[0]) || !isfinite(c[1]) || !isfinite(c[2]))
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "particle %zu: position (%g, %g, %g) is not finite", i, c[0], c[1],
                            c[2]);
    return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                        "particle %zu: radius %g must be finite and > 0", i, r);
}

/* each: false: only the count and the pointers (the caller scans the particles). */
static insitu_result check_particles(const insitu__particle_set *ps, bool each, insitu__msg *m)
{
    if (ps->count > UINT32_MAX)
        return insitu__fail(m, INSITU_ERR_OVERFLOW,
                            "octree build: %zu particles: indices are 32-bit (at most %lu)",
                            ps->count, (unsigned long)UINT32_MAX);
    if (ps->count > 0 && (!ps->pos || !ps->radius))
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "octree build: %zu particles but pos or radius is NULL", ps->count);
    for (size_t i = each ? 0 : ps->count; i < ps->count; ++i)
        if (!particle_ok(ps, i))
            return particle_error(ps, i, m);
    return INSITU_OK;
}

insitu_result insitu__octree_validate_particles(const insitu__particle_set *ps, insitu__msg *m)
{
    return check_particles(ps, true, m);
}

insitu_result insitu__octree_validate(const insitu__particle_set *ps, int leaf_threshold,
                                      int max_depth, bool each, insitu__octree **out,
                                      insitu__msg *m)
{
    if (!out)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "octree build: out is NULL");
    *out = NULL;
    if (!ps)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT, "octree build: particle set is NULL");
    if (leaf_threshold < 1)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "octree build: leaf_threshold %d: must be >= 1", leaf_threshold);
    if (max_depth < 1 || max_depth > MAX_DEPTH_LIMIT)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "octree build: max_depth %d: must be in 1..%d", max_depth,
                            MAX_DEPTH_LIMIT);
    return check_particles(ps, each, m);
}

/* The spheres' box (lo, hi per axis) and smallest radius of particles [i0, i1), into
 * box[0..2], box[3..5], box[6]. */
static void sphere_box(const insitu__particle_set *ps, size_t i0, size_t i1, double box[7])
{
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    double rmin = INFINITY;
    for (size_t i = i0; i < i1; ++i) {
        const double *c = ps->pos + 3 * i;
        double r = ps->radius[i];
        for (int k = 0; k < 3; ++k) {
            double a = c[k] - r, b = c[k] + r;
            if (a < lo[k]) lo[k] = a;
            if (b > hi[k]) hi[k] = b;
        }
        if (r < rmin) rmin = r;
    }
    for (int k = 0; k < 3; ++k) {
        box[k] = lo[k];
        box[3 + k] = hi[k];
    }
    box[6] = rmin;
}

/* Whether centres [i0, i1) pass the root's test (relative to t's root_min, in [0, size]). */
static bool centres_fit(const insitu__particle_set *ps, const insitu__octree *t, size_t i0,
                        size_t i1)
{
    const double size = t->root_size;
    for (size_t i = i0; i < i1; ++i) {
        const double *c = ps->pos + 3 * i;
        for (int k = 0; k < 3; ++k) {
            double p = c[k] - t->root_min[k];
            if (!(p >= 0.0 && p <= size))
                return false;
        }
    }
    return true;
}

/* A threaded build's first pass: the particles' checks and sphere_box, in pieces. */
typedef struct scan_pass {
    const insitu__particle_set *ps;
    size_t pieces;
    size_t bad[ORDER_CHUNKS];  /* first bad particle of the piece, or its end */
    double box[ORDER_CHUNKS][7];
} scan_pass;

static void scan_fn(void *ctx, size_t k)
{
    scan_pass *sp = ctx;
    size_t n = sp->ps->count;
    size_t i0 = n * k / sp->pieces, i1 = n * (k + 1) / sp->pieces;
    sp->bad[k] = first_bad(sp->ps, i0, i1);
    if (sp->bad[k] == i1)
        sphere_box(sp->ps, i0, i1, sp->box[k]);
}

/* Checks the particles and finds their box (sphere_box) on `threads` threads; on bad input
 * the sequential check's message. Min and max are exact, so the box is the same. */
insitu_result insitu__octree_scan_particles(const insitu__particle_set *ps, int threads,
                                            double box[7], insitu__msg *m)
{
    scan_pass sp = {0};
    sp.ps = ps;
    sp.pieces = ORDER_CHUNKS;
    insitu__run_pieces(threads, sp.pieces, scan_fn, &sp);
    size_t n = ps->count;
    for (size_t k = 0; k < sp.pieces; ++k)
        if (sp.bad[k] != n * (k + 1) / sp.pieces)
            return insitu__octree_validate_particles(ps, m);
    memcpy(box, sp.box[0], 7 * sizeof *box);
    for (size_t k = 1; k < sp.pieces; ++k) {
        if (n * (k + 1) / sp.pieces == n * k / sp.pieces)
            continue;                      /* an empty piece */
        for (int a = 0; a < 3; ++a) {
            if (sp.box[k][a] < box[a]) box[a] = sp.box[k][a];
            if (sp.box[k][3 + a] > box[3 + a]) box[3 + a] = sp.box[k][3 + a];
        }
        if (sp.box[k][6] < box[6]) box[6] = sp.box[k][6];
    }
    return INSITU_OK;
}

typedef struct fit_pass {
    const insitu__particle_set *ps;
    const insitu__octree *t;
    _Atomic bool bad;
} fit_pass;

static void fit_fn(void *ctx, size_t k)
{
    fit_pass *f = ctx;
    size_t n = f->ps->count;
    if (!atomic_load(&f->bad) &&
        !centres_fit(f->ps, f->t, n * k / ORDER_CHUNKS, n * (k + 1) / ORDER_CHUNKS))
        atomic_store(&f->bad, true);
}

static bool centres_fit_threads(const insitu__particle_set *ps, const insitu__octree *t,
                                int threads)
{
    fit_pass f = {0};
    f.ps = ps;
    f.t = t;
    insitu__run_pieces(threads, ORDER_CHUNKS, fit_fn, &f);
    return !atomic_load(&f.bad);
}

/* box: sphere_box of all particles, or NULL (found here); threads: for the check that every
 * centre fits. */
insitu_result insitu__octree_fit_root_box(const insitu__particle_set *ps, insitu__octree *t,
                                          const double *box, int threads, insitu__msg *m)
{
    size_t n = ps->count;
    if (n == 0) {
        t->root_min[0] = t->root_min[1] = t->root_min[2] = 0.0;
        t->root_size = 1.0;
        return INSITU_OK;
    }
    double all[7];
    if (!box) {
        sphere_box(ps, 0, n, all);
        box = all;
    }
    memcpy(t->sbox, box, sizeof t->sbox);
    t->sbox_first = false;
    double lo[3] = {box[0], box[1], box[2]}, hi[3] = {box[3], box[4], box[5]};
    double rmin = box[6];
    double ext = 0.0, mag = 0.0;
    for (int k = 0; k < 3; ++k) {
        double e = hi[k] - lo[k];
        if (!isfinite(lo[k]) || !isfinite(hi[k]) || !(e < DBL_MAX / 4))
            return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                                "particles: the spheres' bounding box on axis %d, [%g, %g], "
                                "is too large for double (extent >= DBL_MAX / 4)", k, lo[k],
                                hi[k]);
        if (e > ext) ext = e;
        if (fabs(lo[k]) > mag) mag = fabs(lo[k]);
        if (fabs(hi[k]) > mag) mag = fabs(hi[k]);
    }
    /* Snap the spheres' box outwards to the grid of G = 2^(ilogb(ext) - ROOT_SNAP_BITS) (ROOT
     * BOX above), then take the cube centred on the snapped box. */
    double slo[3], shi[3], size = 0.0;
    double g = isnormal(ext) ? ldexp(1.0, ilogb(ext) - ROOT_SNAP_BITS) : 0.0;
    for (int k = 0; k < 3; ++k) {
        slo[k] = lo[k];
        shi[k] = hi[k];
        if (g > 0.0 && isnormal(g) && mag / g < 0x1p52) {
            slo[k] = floor(lo[k] / g) * g;
            shi[k] = ceil(hi[k] / g) * g;
        }
        if (shi[k] - slo[k] > size)
            size = shi[k] - slo[k];
    }
    if (!(size > 0.0))
        size = rmin;
    for (int k = 0; k < 3; ++k) {
        lo[k] = slo[k];
        hi[k] = shi[k];
    }
    /* Grow until every sphere lies in the cube and every centre passes the root's test. */
    for (int attempt = 0; attempt < 64; ++attempt) {
        if (!isfinite(size))
            break;
        bool ok = true;
        for (int k = 0; k < 3 && ok; ++k) {
            double centre = lo[k] + (hi[k] - lo[k]) * 0.5;
            t->root_min[k] = centre - size * 0.5;
            if (!(t->root_min[k] <= lo[k] && t->root_min[k] + size >= hi[k]))
                ok = false;
        }
        t->root_size = size;
        if (ok)
            ok = threads > 1 ? centres_fit_threads(ps, t, threads) : centres_fit(ps, t, 0, n);
        if (ok) {
            t->sbox_first = attempt == 0;
            return INSITU_OK;
        }
        size += fmax(fmax(size * 0x1p-20, mag * DBL_EPSILON * 4.0), DBL_TRUE_MIN);
    }
    return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                        "particles: cannot fit a root cube around spheres spanning [%g, %g] x "
                        "[%g, %g] x [%g, %g] in double", lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]);
}

/* Whether the root fitted to the particles after a listed update (slots list[0 .. n), the only
 * ones that differ between prev and next) is t's, found from those slots alone: when t's
 * root came from the first cube tried, no old sphere of a listed slot touched the spheres'
 * box (so the others still make every face of it and its smallest radius), and every new
 * one lies in that box with its centre passing the root's test, then next's spheres have
 * the same box and the same first cube fits every centre: the same root. False: unknown
 * (fit_root over all particles decides). */
bool insitu__octree_listed_root_same(const insitu__octree *t, const insitu__particle_set *prev,
                                     const insitu__particle_set *next, const uint32_t *list,
                                     size_t n)
{
    if (!t->sbox_first)
        return false;
    const double *b = t->sbox;
    for (size_t k = 0; k < n; ++k) {
        size_t s = list[k];
        if (k + LISTED_AHEAD < n)
            prefetch_particle(prev, list[k + LISTED_AHEAD]);
        if (s < prev->count) {
            const double *c = prev->pos + 3 * s;
            double r = prev->radius[s];
            if (!(r > b[6]))
                return false;
            for (int a = 0; a < 3; ++a)
                if (!(c[a] - r > b[a] && c[a] + r < b[3 + a]))
                    return false;
        }
        if (s < next->count) {
            const double *c = next->pos + 3 * s;
            double r = next->radius[s];
            if (!(r >= b[6]))
                return false;
            for (int a = 0; a < 3; ++a) {
                double p = c[a] - t->root_min[a];
                if (!(c[a] - r >= b[a] && c[a] + r <= b[3 + a] && p >= 0.0 && p <= t->root_size))
                    return false;
            }
        }
    }
    return true;
}

/* insitu__octree_validate_particles for the listed slots below ps->count alone. */
insitu_result insitu__octree_validate_listed(const insitu__particle_set *ps, const uint32_t *list,
                                             size_t n, insitu__msg *m)
{
    if (ps->count > UINT32_MAX)
        return insitu__octree_validate_particles(ps, m);
    if (ps->count > 0 && (!ps->pos || !ps->radius))
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "octree build: %zu particles but pos or radius is NULL", ps->count);
    for (size_t k = 0; k < n; ++k) {
        size_t i = list[k];
        if (k + LISTED_AHEAD < n)
            prefetch_particle(ps, list[k + LISTED_AHEAD]);
        if (i >= ps->count)
            continue;
        if (!particle_ok(ps, i))
            return particle_error(ps, i, m);
    }
    return INSITU_OK;
}
