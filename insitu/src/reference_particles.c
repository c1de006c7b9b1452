/* reference_particles.c -- the particles the reference renderer traces: a merged copy of
 * the scene's (particles at the same place with the same radius are one, which is exact in
 * this model), a BVH over the spheres, and per ray the chords it meets, sorted and merged
 * (reference_int.h). */
#include "reference_int.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static bool particle_usable(const pset *P, size_t i)
{
    const double *c = P->pos + 3 * i;
    double r = P->radius[i], s = P->sigma[i];
    return isfinite(c[0]) && isfinite(c[1]) && isfinite(c[2]) && isfinite(r) && r > 0.0 &&
           isfinite(s) && s > 0.0;
}

/* The chord of particle i on ray o + s d; false if the ray misses it (or only behind). */
static bool ray_particle(const pset *P, size_t i, const double o[3], const double d[3], hit *h)
{
    const double *c = P->pos + 3 * i;
    double r = P->radius[i];
    double w[3] = {c[0] - o[0], c[1] - o[1], c[2] - o[2]};
    double sc = w[0] * d[0] + w[1] * d[1] + w[2] * d[2];
    double v[3];
    for (int a = 0; a < 3; ++a)
        v[a] = w[a] - sc * d[a];
    /* one correction step keeps v orthogonal to d when |w| >> r */
    double corr = v[0] * d[0] + v[1] * d[1] + v[2] * d[2];
    sc += corr;
    for (int a = 0; a < 3; ++a)
        v[a] = w[a] - sc * d[a];
    double d2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    double dd, hh;
    if (isfinite(d2) && isfinite(r * r) && r * r > 0.0) {
        if (!(d2 < r * r))
            return false;
        dd = sqrt(d2);
        hh = sqrt((r - dd) * (r + dd));
    } else {
        /* Far out (points/outliers.c: a particle at 1e300 with a radius to match), where the
         * squares overflow double: the impact in units of the radius. */
        double u[3];
        for (int a = 0; a < 3; ++a)
            u[a] = v[a] / r;
        double q2 = u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
        if (!(q2 < 1.0))
            return false;
        double qd = sqrt(q2);
        dd = qd * r;
        hh = sqrt((1.0 - qd) * (1.0 + qd)) * r;
    }
    double s_out = sc + hh;
    double s_in = sc - hh;
    if (!(s_out > 0.0))
        return false;
    if (s_in < 0.0)
        s_in = 0.0;
    if (!(s_in < s_out))
        return false;
    double q = (dd / r) * (dd / r);
    double kappa = P->kappa;
    double e0 = P->sigma[i] * exp(-kappa * q);
    if (!(e0 > 0.0))
        return false;
    h->s_in = s_in;
    h->s_out = s_out;
    h->sc = sc;
    h->q = q;
    h->r = r;
    h->inv_r = 1.0 / r;
    h->hr = hh / r;
    if (h->hr > 1.0)
        h->hr = 1.0;
    h->e0 = e0;
    for (int k = 0; k < 3; ++k) {
        double col = P->rgb[3 * i + k];
        h->erg[k] = isfinite(col) ? e0 * col : 0.0;
    }
    return true;
}

static int cmp_hit(const void *pa, const void *pb)
{
    const hit *a = pa, *b = pb;
    if (a->s_in != b->s_in) return a->s_in < b->s_in ? -1 : 1;
    if (a->sc != b->sc) return a->sc < b->sc ? -1 : 1;
    if (a->q != b->q) return a->q < b->q ? -1 : 1;
    if (a->r != b->r) return a->r < b->r ? -1 : 1;
    if (a->s_out != b->s_out) return a->s_out < b->s_out ? -1 : 1;
    return 0;
}

/* ------------------------------------------------------------------ BVH build / traversal */

static double part_key(const pset *P, uint32_t i, int axis)
{
    return axis < 3 ? P->pos[3 * (size_t)i + axis] : P->radius[i];
}

/* Rearranges idx[lo..hi) so that idx[k] holds the k-th smallest key, smaller keys before it
 * and larger after (quickselect with a three-way partition, so equal keys always progress). */
static void select_kth(const pset *P, uint32_t *idx, size_t lo, size_t hi, size_t k, int axis)
{
    while (hi - lo > 1) {
        size_t mid = lo + (hi - lo) / 2;
        double a = part_key(P, idx[lo], axis), b = part_key(P, idx[mid], axis),
               c = part_key(P, idx[hi - 1], axis);
        double pivot = a < b ? (b < c ? b : (a < c ? c : a)) : (a < c ? a : (b < c ? c : b));
        size_t lt = lo, i = lo, gt = hi; /* [lo,lt) < pivot, [lt,i) == pivot, [gt,hi) > pivot */
        while (i < gt) {
            double x = part_key(P, idx[i], axis);
            if (x < pivot) {
                uint32_t t = idx[i]; idx[i] = idx[lt]; idx[lt] = t;
                ++lt;
                ++i;
            } else if (x > pivot) {
                --gt;
                uint32_t t = idx[i]; idx[i] = idx[gt]; idx[gt] = t;
            } else {
                ++i;
            }
        }
        if (k < lt)
            hi = lt;
        else if (k >= gt)
            lo = gt;
        else
            return;
    }
}

typedef struct bvh_build {
    const pset *P;
    uint32_t *idx;
    bvh_node *nodes;
    uint32_t used;
} bvh_build;

static void sphere_box(const pset *P, uint32_t i, double lo[3], double hi[3])
{
    const double *c = P->pos + 3 * (size_t)i;
    double r = P->radius[i];
    for (int a = 0; a < 3; ++a) {
        /* padded so that rounding in the slab test never loses a sphere */
        double pad = r * 1e-9 + (fabs(c[a]) + r) * 1e-13;
        lo[a] = c[a] - r - pad;
        hi[a] = c[a] + r + pad;
    }
}

static uint32_t bvh_recurse(bvh_build *B, size_t lo, size_t hi)
{
    uint32_t me = B->used++;
    bvh_node *n = &B->nodes[me];
    double clo[3] = {INFINITY, INFINITY, INFINITY}, chi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int a = 0; a < 3; ++a) {
        n->lo[a] = INFINITY;
        n->hi[a] = -INFINITY;
    }
    double rmin = INFINITY, rmax = -INFINITY;
    for (size_t k = lo; k < hi; ++k) {
        uint32_t i = B->idx[k];
        double blo[3], bhi[3];
        sphere_box(B->P, i, blo, bhi);
        for (int a = 0; a < 3; ++a) {
            if (blo[a] < n->lo[a]) n->lo[a] = blo[a];
            if (bhi[a] > n->hi[a]) n->hi[a] = bhi[a];
            double c = B->P->pos[3 * (size_t)i + a];
            if (c < clo[a]) clo[a] = c;
            if (c > chi[a]) chi[a] = c;
        }
        double r = B->P->radius[i];
        if (r < rmin) rmin = r;
        if (r > rmax) rmax = r;
    }
    int axis = 0;
    double ext = chi[0] - clo[0];
    for (int a = 1; a < 3; ++a)
        if (chi[a] - clo[a] > ext) {
            ext = chi[a] - clo[a];
            axis = a;
        }
    if (!(ext > 0.0))
        axis = 3; /* same centre: split by radius, so small spheres get small boxes */
    if (hi - lo <= 4 || (axis == 3 && !(rmax > rmin))) {
        n->start = (uint32_t)lo;
        n->count = (uint32_t)(hi - lo);
        n->right = 0;
        return me;
    }
    size_t mid = lo + (hi - lo) / 2;
    select_kth(B->P, B->idx, lo, hi, mid, axis);
    n->count = 0;
    n->start = 0;
    bvh_recurse(B, lo, mid);
    uint32_t right = bvh_recurse(B, mid, hi);
    B->nodes[me].right = right;
    return me;
}

static bool ray_box(const double lo[3], const double hi[3], const double o[3], const double d[3],
                    const double inv[3])
{
    double t0 = 0.0, t1 = INFINITY;
    for (int a = 0; a < 3; ++a) {
        if (d[a] == 0.0) {
            if (o[a] < lo[a] || o[a] > hi[a])
                return false;
            continue;
        }
        double ta = (lo[a] - o[a]) * inv[a], tb = (hi[a] - o[a]) * inv[a];
        if (ta > tb) { double t = ta; ta = tb; tb = t; }
        if (ta > t0) t0 = ta;
        if (tb < t1) t1 = tb;
    }
    return t0 <= t1 * (1.0 + 1e-12);
}

/* ------------------------------------------------------------------ per-thread workspace */

void insitu__ref_work_free(work *w)
{
    free(w->hits);
    free(w->bp);
    free(w->active);
    free(w->stack);
    memset(w, 0, sizeof *w);
}

bool insitu__ref_grow(void **p, size_t *cap, size_t need, size_t elem)
{
    if (need <= *cap)
        return true;
    size_t n = *cap ? *cap : 64;
    while (n < need) {
        if (n > SIZE_MAX / 2 / elem)
            return false;
        n *= 2;
    }
    void *q = realloc(*p, n * elem);
    if (!q)
        return false;
    *p = q;
    *cap = n;
    return true;
}

static bool push_hit(work *w, const hit *h)
{
    if (!insitu__ref_grow((void **)&w->hits, &w->cap_hits, w->nhits + 1, sizeof(hit)))
        return false;
    w->hits[w->nhits++] = *h;
    return true;
}

bool insitu__ref_push_bp(work *w, double s)
{
    if (!insitu__ref_grow((void **)&w->bp, &w->cap_bp, w->nbp + 1, sizeof(double)))
        return false;
    w->bp[w->nbp++] = s;
    return true;
}

bool insitu__ref_gather_hits(const pset *P, const double o[3], const double d[3], work *w)
{
    w->nhits = 0;
    if (!P || P->count == 0)
        return true;
    hit h;
    if (!P->nodes) {
        for (size_t i = 0; i < P->count; ++i)
            if (particle_usable(P, i) && ray_particle(P, i, o, d, &h) && !push_hit(w, &h))
                return false;
        return true;
    }
    double inv[3];
    for (int a = 0; a < 3; ++a)
        inv[a] = d[a] != 0.0 ? 1.0 / d[a] : 0.0;
    size_t sp = 0;
    if (!insitu__ref_grow((void **)&w->stack, &w->cap_stack, 128, sizeof(uint32_t)))
        return false;
    w->stack[sp++] = 0;
    while (sp > 0) {
        const bvh_node *n = &P->nodes[w->stack[--sp]];
        if (!ray_box(n->lo, n->hi, o, d, inv))
            continue;
        if (n->count > 0) {
            for (uint32_t k = 0; k < n->count; ++k) {
                uint32_t i = P->order[n->start + k];
                if (ray_particle(P, i, o, d, &h) && !push_hit(w, &h))
                    return false;
            }
            continue;
        }
        if (!insitu__ref_grow((void **)&w->stack, &w->cap_stack, sp + 2, sizeof(uint32_t)))
            return false;
        w->stack[sp++] = n->right;
        w->stack[sp++] = (uint32_t)(n - P->nodes) + 1;
    }
    return true;
}

/* Sorts the hits by entry and merges those that are the same function along the ray. */
void insitu__ref_sort_merge_hits(work *w)
{
    if (w->nhits < 2)
        return;
    qsort(w->hits, w->nhits, sizeof(hit), cmp_hit);
    size_t out = 0;
    for (size_t i = 1; i < w->nhits; ++i) {
        hit *a = &w->hits[out], *b = &w->hits[i];
        if (a->s_in == b->s_in && a->s_out == b->s_out && a->sc == b->sc && a->q == b->q &&
            a->r == b->r) {
            a->e0 += b->e0;
            for (int k = 0; k < 3; ++k)
                a->erg[k] += b->erg[k];
        } else {
            w->hits[++out] = *b;
        }
    }
    w->nhits = out + 1;
}

/* ------------------------------------------------------------------ the merged particle set */

typedef struct pkey {
    double k[4];               /* x, y, z, radius */
    uint32_t i;
} pkey;

static int cmp_pkey(const void *pa, const void *pb)
{
    const pkey *a = pa, *b = pb;
    for (int k = 0; k < 4; ++k)
        if (a->k[k] != b->k[k])
            return a->k[k] < b->k[k] ? -1 : 1;
    return a->i < b->i ? -1 : (a->i > b->i ? 1 : 0);
}

void insitu__ref_pset_free(pset *P)
{
    free(P->owned);
    free(P->nodes);
    free(P->order);
    memset(P, 0, sizeof *P);
}

/* Merged copy (particles at the same place with the same radius become one, sigma summed,
 * colour sigma-weighted: exact, since the model is additive) and its BVH. */
insitu_result insitu__ref_pset_build(const insitu__particle_set *ps, pset *out, insitu__msg *m)
{
    memset(out, 0, sizeof *out);
    if (!ps || ps->count == 0)
        return INSITU_OK;
    if (!ps->pos || !ps->radius || !ps->sigma || !ps->rgb)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "reference renderer: particle set with NULL arrays");
    if (ps->count > UINT32_MAX / 2)
        return insitu__fail(m, INSITU_ERR_OVERFLOW,
                            "reference renderer: %zu particles is more than it indexes",
                            ps->count);
    pset src = {.count = ps->count, .pos = ps->pos, .radius = ps->radius, .sigma = ps->sigma,
                .rgb = ps->rgb, .kappa = ps->kappa};
    size_t n = ps->count, bytes;
    pkey *idx = malloc(n * sizeof(pkey));
    if (!insitu__mul_size(n, 8 * sizeof(double), &bytes) || !idx)
        goto oom;
    size_t nu = 0;
    for (size_t i = 0; i < n; ++i)
        if (particle_usable(&src, i)) {
            pkey *e = &idx[nu++];
            memcpy(e->k, ps->pos + 3 * i, 3 * sizeof(double));
            e->k[3] = ps->radius[i];
            e->i = (uint32_t)i;
        }
    qsort(idx, nu, sizeof(pkey), cmp_pkey);
    out->owned = malloc(bytes > 0 ? bytes : 1);
    if (!out->owned)
        goto oom;
    double *pos = out->owned, *rad = pos + 3 * n, *sig = rad + n, *rgb = sig + n;
    size_t k = 0;
    for (size_t a = 0; a < nu;) {
        size_t b = a;
        double s = 0.0, c[3] = {0, 0, 0};
        while (b < nu && memcmp(idx[a].k, idx[b].k, sizeof idx[a].k) == 0) {
            uint32_t j = idx[b].i;
            s += ps->sigma[j];
            for (int q = 0; q < 3; ++q) {
                double col = ps->rgb[3 * (size_t)j + q];
                c[q] += ps->sigma[j] * (isfinite(col) ? col : 0.0);
            }
            ++b;
        }
        if (isfinite(s) && s > 0.0) {
            memcpy(pos + 3 * k, idx[a].k, 3 * sizeof(double));
            rad[k] = idx[a].k[3];
            sig[k] = s;
            for (int q = 0; q < 3; ++q)
                rgb[3 * k + q] = c[q] / s;
            ++k;
        }
        a = b;
    }
    free(idx);
    idx = NULL;
    out->count = k;
    out->pos = pos;
    out->radius = rad;
    out->sigma = sig;
    out->rgb = rgb;
    out->kappa = ps->kappa;
    if (k == 0)
        return INSITU_OK;
    out->order = malloc(k * sizeof(uint32_t));
    out->nodes = malloc(2 * k * sizeof(bvh_node));
    if (!out->order || !out->nodes)
        goto oom;
    for (size_t i = 0; i < k; ++i)
        out->order[i] = (uint32_t)i;
    bvh_build B = {.P = out, .idx = out->order, .nodes = out->nodes, .used = 0};
    bvh_recurse(&B, 0, k);
    return INSITU_OK;
oom:
    free(idx);
    insitu__ref_pset_free(out);
    return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                        "reference renderer: out of memory preparing %zu particles", n);
}
