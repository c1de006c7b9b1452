/* points/outliers.c -- RUNAWAY PARTICLES: particles far outside the rest, kept out of the octree.
 *
 * The octree's root box is a cube fitted to every sphere (octree/root_box.c), and the GPU works
 * in float relative to it. One escaped particle at 1e5 box lengths made that cube 1e5 times the
 * bulk: the bulk fell into a handful of leaves at max_depth holding thousands of particles each
 * (every ray through them ran out of its shader loop budget: the step failed), and its scene
 * coordinates kept about 17 bits less (at 1e300 the radii rounded to zero in float: an empty
 * frame). So a particle far out is taken out before the tree is built: the tree, its root box
 * and the float scene space are the bulk's alone, and the far ones are drawn by the far-field
 * splat pass (gl/splat.c), each splat the exact projected integral of its particle, composited
 * with the raycast at its projection on the pixel's ray.
 *
 * WHO IS FAR OUT (a function of the particle set alone, so a restart gives the same picture).
 * Up to 1024 centres sampled at fixed strides give, per axis, the quartiles (so a quarter of
 * all particles may be far out on each side);
 * w = the widest of those spans (or, when all samples coincide, the largest sampled radius);
 * the bulk box B is the quantiles' box grown by FAR_SPANS w on every side. A particle whose
 * centre lies outside B is a candidate. The candidates' spheres must then clear the box E, the
 * remaining particles' spheres' box grown by its largest side on every side (the octree's root
 * cube lies inside E: root_box.c snaps by at most 1/8 of the extent, and the cube grows a side
 * to the largest); a candidate that touches E goes back to the bulk and E is made again, until
 * none does. So every far particle's sphere is disjoint from the root cube holding every other
 * sphere: along any ray its chord lies wholly before or wholly after the tree's, and
 * compositing its splat at its projection is the exact integral (gl/splat.c's splats are exact
 * for one particle; several far particles on one pixel's ray are composited in distance
 * order, and all of them at the nearest one's depth: a pixel that sees far particles both in
 * front of and behind the bulk is approximate, as is a grid that reaches a far particle).
 * Scenes without any such particle take the old path untouched (one pass over the centres).
 *
 * BEYOND FLOAT. A far particle more than FAR_LIMIT times the bulk's extent from the bulk's
 * centre c0 is moved along the ray from c0 to that distance, its radius scaled by the same
 * factor f and its sigma by 1 / f (the projected integral sigma r g(d / r) and the angle it
 * subtends are unchanged; the direction seen from an eye at distance e from c0 moves by about
 * e / (FAR_LIMIT ext) radians); one whose radius then falls below 2^-100 of the bulk's extent
 * subtends less than 1e-42 radians, meets no pixel's ray in float and is left out. */
#include "points/points.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define FAR_SAMPLES 1024
#define FAR_SPANS 64.0
#define FAR_LIMIT 0x1p40

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* Distance from c to box [lo, hi] (scaled by its largest component before squaring: far out,
 * the square overflows double). */
static double box_dist(const double *c, const double lo[3], const double hi[3])
{
    double d[3], big = 0.0, s = 0.0;
    for (int a = 0; a < 3; ++a) {
        d[a] = c[a] < lo[a] ? lo[a] - c[a] : (c[a] > hi[a] ? c[a] - hi[a] : 0.0);
        if (d[a] > big)
            big = d[a];
    }
    if (!(big > 0.0))
        return big;
    for (int a = 0; a < 3; ++a)
        s += (d[a] / big) * (d[a] / big);
    return big * sqrt(s);
}

/* The spheres' box of the particles not flagged far. */
static void bulk_box(const insitu__particle_set *ps, const uint8_t *far, double lo[3], double hi[3])
{
    for (int a = 0; a < 3; ++a) {
        lo[a] = INFINITY;
        hi[a] = -INFINITY;
    }
    for (size_t i = 0; i < ps->count; ++i) {
        if (far[i])
            continue;
        const double *c = ps->pos + 3 * i;
        double r = ps->radius[i];
        for (int a = 0; a < 3; ++a) {
            if (c[a] - r < lo[a]) lo[a] = c[a] - r;
            if (c[a] + r > hi[a]) hi[a] = c[a] + r;
        }
    }
}

insitu_result insitu__points_split_far(const insitu__particle_set *ps, insitu__particle_set *out,
                                       size_t *bulk, size_t *far_out, insitu__msg *m)
{
    memset(out, 0, sizeof *out);
    *bulk = ps->count;
    *far_out = 0;
    size_t n = ps->count;
    if (n < 8 || !ps->pos || !ps->radius)
        return INSITU_OK;
    size_t S = n < FAR_SAMPLES ? n : FAR_SAMPLES;
    double v[FAR_SAMPLES];
    double qlo[3], qhi[3], w = 0.0, rmax = 0.0;
    for (int a = 0; a < 3; ++a) {
        for (size_t k = 0; k < S; ++k) {
            size_t i = (size_t)((double)k * (double)n / (double)S);
            v[k] = ps->pos[3 * i + a];
            if (a == 0 && ps->radius[i] > rmax)
                rmax = ps->radius[i];
        }
        qsort(v, S, sizeof *v, cmp_double);
        qlo[a] = v[S / 4];
        qhi[a] = v[S - 1 - S / 4];
        if (!(qhi[a] - qlo[a] <= w))
            w = qhi[a] - qlo[a];
    }
    if (!(w > 0.0))
        w = rmax;
    if (!(w > 0.0) || !isfinite(w))
        return INSITU_OK;       /* non-finite input: the octree's checks name it */
    double blo[3], bhi[3];
    for (int a = 0; a < 3; ++a) {
        blo[a] = qlo[a] - FAR_SPANS * w;
        bhi[a] = qhi[a] + FAR_SPANS * w;
    }
    size_t cand = 0;
    for (size_t i = 0; i < n; ++i) {
        const double *c = ps->pos + 3 * i;
        cand += !(c[0] >= blo[0] && c[0] <= bhi[0] && c[1] >= blo[1] && c[1] <= bhi[1] &&
                  c[2] >= blo[2] && c[2] <= bhi[2]);
    }
    if (cand == 0)
        return INSITU_OK;
    uint8_t *far = calloc(n, 1);
    if (!far)
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory for %zu particles", n);
    for (size_t i = 0; i < n; ++i) {
        const double *c = ps->pos + 3 * i;
        far[i] = !(c[0] >= blo[0] && c[0] <= bhi[0] && c[1] >= blo[1] && c[1] <= bhi[1] &&
                   c[2] >= blo[2] && c[2] <= bhi[2]);
        double r = ps->radius[i];
        if (far[i] && !(isfinite(c[0]) && isfinite(c[1]) && isfinite(c[2]) && r > 0.0 && isfinite(r))) {
            free(far);
            return INSITU_OK;   /* bad input: the octree's checks name it, as without far ones */
        }
    }
    /* Candidates whose sphere touches E go back to the bulk, until none does. */
    double lo[3], hi[3], elo[3], ehi[3], ext = 0.0;
    for (;;) {
        bulk_box(ps, far, lo, hi);
        ext = 0.0;
        for (int a = 0; a < 3; ++a)
            if (hi[a] - lo[a] > ext)
                ext = hi[a] - lo[a];
        for (int a = 0; a < 3; ++a) {
            elo[a] = lo[a] - ext;
            ehi[a] = hi[a] + ext;
        }
        bool moved = false;
        for (size_t i = 0; i < n; ++i) {
            if (!far[i])
                continue;
            double r = ps->radius[i];
            if (!(box_dist(ps->pos + 3 * i, elo, ehi) > r)) {
                far[i] = 0;
                cand--;
                moved = true;
            }
        }
        if (!moved || cand == 0)
            break;
    }
    if (cand == 0 || !(ext > 0.0) || !isfinite(ext)) {
        free(far);
        return INSITU_OK;
    }
    size_t nb = n - cand;
    insitu__particle_set *o = out;
    o->kappa = ps->kappa;
    o->pos = malloc(n * 3 * sizeof *o->pos);
    o->radius = malloc(n * sizeof *o->radius);
    o->sigma = malloc(n * sizeof *o->sigma);
    o->rgb = malloc(n * 3 * sizeof *o->rgb);
    if (!o->pos || !o->radius || !o->sigma || !o->rgb) {
        free(far);
        insitu__particle_set_free(o);
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory for %zu particles", n);
    }
    /* The bulk first, in its own order (the tree the bulk alone would have), then the far ones. */
    double c0[3];
    for (int a = 0; a < 3; ++a)
        c0[a] = lo[a] + 0.5 * (hi[a] - lo[a]);
    size_t kb = 0, kf = nb;
    for (int pass = 0; pass < 2; ++pass) {
        for (size_t i = 0; i < n; ++i) {
            if (far[i] != pass)
                continue;
            size_t k = pass ? kf : kb;
            double r = ps->radius[i], sg = ps->sigma ? ps->sigma[i] : 0.0;
            double p[3];
            memcpy(p, ps->pos + 3 * i, sizeof p);
            if (pass) {
                /* halved (p - c0 may overflow double), scaled by the largest component
                 * before squaring */
                double h[3], big = 0.0, s2 = 0.0;
                for (int a = 0; a < 3; ++a) {
                    h[a] = 0.5 * p[a] - 0.5 * c0[a];
                    if (fabs(h[a]) > big)
                        big = fabs(h[a]);
                }
                for (int a = 0; a < 3; ++a)
                    s2 += (h[a] / big) * (h[a] / big);
                double half = big * sqrt(s2), half_limit = 0.5 * FAR_LIMIT * ext;
                if (half > half_limit) {
                    double f = half_limit / half;   /* FAR_LIMIT ext / |p - c0| */
                    for (int a = 0; a < 3; ++a)
                        p[a] = c0[a] + 2.0 * (h[a] * f);
                    r *= f;
                    sg = fmin(sg / f, 1e30 / ext);
                    if (!(r >= ldexp(ext, -100)))
                        continue;   /* subtends less than 1e-42 radians: no ray meets it */
                }
                kf++;
            } else {
                kb++;
            }
            memcpy(o->pos + 3 * k, p, sizeof p);
            o->radius[k] = r;
            o->sigma[k] = sg;
            if (ps->rgb)
                memcpy(o->rgb + 3 * k, ps->rgb + 3 * i, 3 * sizeof *o->rgb);
            else
                o->rgb[3 * k] = o->rgb[3 * k + 1] = o->rgb[3 * k + 2] = 0.0;
        }
    }
    free(far);
    o->count = kf;
    *bulk = nb;
    *far_out = cand;
    return INSITU_OK;
}
