/* reference.c -- the independent double-precision CPU reference renderer.
 *
 * Each ray is cut at every point where the integrand is not smooth: the grid box faces,
 * the cell-centre planes (trilinear derivative jumps), the points where the interpolated
 * scalar crosses a transfer-function knot (roots of a cubic per cell), the particle chord
 * ends (the kernel's jump at |x - c| = r) and, for sharp kernels, the chords' midpoints.
 * Every piece is integrated front to back by adaptive Gauss-Kronrod (G7/K15) panels.
 * In a panel, T at the nodes comes from the analytic particle optical depths plus the
 * grid's optical depth from spectral (Lagrange) integration of xi_g through the nodes;
 * the panel's error estimate is |K15 - G7| on every output plus the mismatch between the
 * quadrature of xi T and the exact 1 - exp(-tau), which catches panels too coarse to see
 * T fall (opaque media). A panel is accepted when its error is below
 * tol/2 * (its share of the opacity + its share of the ray's length), so the errors of a
 * ray sum to at most tol. Particles hitting a ray are gathered through a BVH, and those
 * identical along the ray (coincident copies) are merged, which is exact in this model. */
#define _POSIX_C_SOURCE 200809L
#include "reference_int.h"
#include "reference.h"
#include "util.h"

#include <float.h>
#include <math.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define NK 15
#define NG 7
#define MAX_DEPTH 64
#define T_STOP 1e-12
#define MAX_PANELS 4000000L

/* ------------------------------------------------------------------ quadrature tables */

static const double kr_x[8] = {
    0.991455371120812639206854697526329, 0.949107912342758524526189684047851,
    0.864864423359769072789712788640926, 0.741531185599394439863864773280788,
    0.586087235467691130294144845693013, 0.405845151377397166906606412076961,
    0.207784955007898467600689403773245, 0.000000000000000000000000000000000};
static const double kr_w[8] = {
    0.022935322010529224963732008058970, 0.063092092629978553290700663189204,
    0.104790010322250183839876322541518, 0.140653259715525918745189590510238,
    0.169004726639267902826583426598550, 0.190350578064785409913256402421014,
    0.204432940075298892414161999234649, 0.209482141084727828012999174891714};
static const double ga_w[4] = {
    0.129484966168869693270611432679082, 0.279705391489276667901467771423780,
    0.381830050505118944950369775488975, 0.417959183673469387755102040816327};

static const double kr7_x[4] = {
    0.960491268708020283423507092629080, 0.774596669241483377035853079956480,
    0.434243749346802558002071502844628, 0.000000000000000000000000000000000};
static const double kr7_w[4] = {
    0.104656226026467265193823857192073, 0.268488089868333440728569280666710,
    0.401397414775962222905051818618432, 0.450916538658474142345110087045571};
static const double ga3_w[2] = {
    0.555555555555555555555555555555556, 0.888888888888888888888888888888889};

/* An embedded pair: n Kronrod nodes ascending on [-1, 1], the Gauss ones at the odd indices.
 * S[i][j] integrates the Lagrange basis polynomial j of the n nodes from -1 to node i; SG the
 * same for the Gauss nodes alone. Integrating xi through them gives tau at every node. */
typedef struct rule {
    int n, ng;
    double x[NK], w[NK], wg[NG];
    double S[NK][NK], SG[NG][NG];
} rule;

static rule K15, K7;
static pthread_once_t tables_once = PTHREAD_ONCE_INIT;

static double lagrange(const double *x, int n, int j, double y)
{
    double p = 1.0;
    for (int m = 0; m < n; ++m)
        if (m != j)
            p *= (y - x[m]) / (x[j] - x[m]);
    return p;
}

static void cumulative_matrix(const double *x, int n, double *S, int stride)
{
    /* K15 integrates polynomials up to degree 22 exactly; L_j has degree n - 1 <= 14. */
    for (int i = 0; i < n; ++i) {
        double half = 0.5 * (x[i] + 1.0);
        for (int j = 0; j < n; ++j) {
            double s = 0.0;
            for (int k = 0; k < NK; ++k)
                s += K15.w[k] * lagrange(x, n, j, -1.0 + half * (K15.x[k] + 1.0));
            S[i * stride + j] = half * s;
        }
    }
}

static void make_rule(rule *q, int n, const double *kx, const double *kw, const double *gw)
{
    int h = n / 2;
    q->n = n;
    q->ng = h;
    for (int k = 0; k < h; ++k) {
        q->x[k] = -kx[k];
        q->x[n - 1 - k] = kx[k];
        q->w[k] = q->w[n - 1 - k] = kw[k];
    }
    q->x[h] = 0.0;
    q->w[h] = kw[h];
    double xg[NG];
    for (int g = 0; g < h; ++g) {
        xg[g] = q->x[2 * g + 1];
        q->wg[g] = gw[g < (h + 1) / 2 ? g : h - 1 - g];
    }
    cumulative_matrix(q->x, n, &q->S[0][0], NK);
    cumulative_matrix(xg, h, &q->SG[0][0], NG);
}

static void init_tables(void)
{
    /* K15's own nodes and weights first: cumulative_matrix integrates with them */
    for (int k = 0; k < 7; ++k) {
        K15.x[k] = -kr_x[k];
        K15.x[14 - k] = kr_x[k];
        K15.w[k] = K15.w[14 - k] = kr_w[k];
    }
    K15.x[7] = 0.0;
    K15.w[7] = kr_w[7];
    make_rule(&K15, 15, kr_x, kr_w, ga_w);
    make_rule(&K7, 7, kr7_x, kr7_w, ga3_w);
}

/* ------------------------------------------------------------------ grid */

typedef struct gridray {
    const insitu__grid_view *g;
    const insitu__transfer *tf;
    double u0[3], du[3];       /* node-index coordinates along the ray: u0 + s du */
    double s_in, s_out;        /* the box */
    bool hit;
} gridray;

/* State of one cell piece: corner values and f_a(s) = f0[a] + (s - a) df[a]. */
typedef struct cellctx {
    double a;
    double f0[3], df[3];
    double t[8];
    unsigned char valid[8];
    int nvalid;
    double tmin, tmax;
} cellctx;

static double grid_value(const insitu__grid_view *g, int64_t i, int64_t j, int64_t k)
{
    size_t idx = (size_t)i + (size_t)g->dims[0] * ((size_t)j + (size_t)g->dims[1] * (size_t)k);
    if (g->dtype == INSITU_FLOAT64)
        return ((const double *)g->values)[idx];
    return (double)((const float *)g->values)[idx];
}

static bool grid_usable(const insitu__grid_view *g, const insitu__transfer *tf)
{
    if (!g || !tf || !g->values || (g->dtype != INSITU_FLOAT32 && g->dtype != INSITU_FLOAT64))
        return false;
    size_t n = 1;
    for (int a = 0; a < 3; ++a) {
        if (g->dims[a] < 1 || (uint64_t)g->dims[a] > SIZE_MAX ||
            !insitu__mul_size(n, (size_t)g->dims[a], &n))
            return false;
        if (!(g->spacing[a] > 0.0) || !isfinite(g->spacing[a]) || !isfinite(g->origin[a]))
            return false;
    }
    return true;
}

static void grid_setup(const insitu__grid_view *g, const insitu__transfer *tf, const double o[3],
                       const double d[3], gridray *G)
{
    G->g = g;
    G->tf = tf;
    G->hit = false;
    if (!grid_usable(g, tf))
        return;
    double s0 = 0.0, s1 = INFINITY;
    for (int a = 0; a < 3; ++a) {
        G->u0[a] = (o[a] - g->origin[a]) / g->spacing[a];
        G->du[a] = d[a] / g->spacing[a];
        double lo = -0.5, hi = (double)g->dims[a] - 0.5;
        if (G->du[a] == 0.0) {
            if (!(G->u0[a] >= lo && G->u0[a] <= hi))
                return;
            continue;
        }
        double ta = (lo - G->u0[a]) / G->du[a], tb = (hi - G->u0[a]) / G->du[a];
        if (ta > tb) { double t = ta; ta = tb; tb = t; }
        if (ta > s0) s0 = ta;
        if (tb < s1) s1 = tb;
    }
    if (!(s0 < s1) || !isfinite(s1))
        return;
    G->s_in = s0;
    G->s_out = s1;
    G->hit = true;
}

static bool grid_planes(const gridray *G, work *w)
{
    if (!insitu__ref_push_bp(w, G->s_in) || !insitu__ref_push_bp(w, G->s_out))
        return false;
    for (int a = 0; a < 3; ++a) {
        if (G->du[a] == 0.0)
            continue;
        double ua = G->u0[a] + G->s_in * G->du[a], ub = G->u0[a] + G->s_out * G->du[a];
        double lo = fmin(ua, ub), hi = fmax(ua, ub);
        double kmax = (double)G->g->dims[a] - 1.0;
        double k0 = fmax(ceil(lo), 0.0), k1 = fmin(floor(hi), kmax);
        for (double k = k0; k <= k1; k += 1.0) {
            double s = (k - G->u0[a]) / G->du[a];
            if (s > G->s_in && s < G->s_out && !insitu__ref_push_bp(w, s))
                return false;
        }
    }
    return true;
}

/* Sets up the cell holding the piece [a, b]; false if the grid cannot emit or absorb there. */
static bool cell_setup(const gridray *G, double a, double b, cellctx *c)
{
    const insitu__grid_view *g = G->g;
    double m = 0.5 * (a + b);
    int64_t i0[3], i1[3];
    c->a = a;
    for (int ax = 0; ax < 3; ++ax) {
        int64_t n = g->dims[ax];
        double u = G->u0[ax] + m * G->du[ax];
        if (n == 1) {
            i0[ax] = i1[ax] = 0;
            c->f0[ax] = 0.0;
            c->df[ax] = 0.0;
        } else if (u <= 0.0) {
            i0[ax] = 0;
            i1[ax] = 1;
            c->f0[ax] = 0.0;
            c->df[ax] = 0.0;
        } else if (u >= (double)(n - 1)) {
            i0[ax] = n - 2;
            i1[ax] = n - 1;
            c->f0[ax] = 1.0;
            c->df[ax] = 0.0;
        } else {
            int64_t k = (int64_t)floor(u);
            if (k > n - 2) k = n - 2;
            if (k < 0) k = 0;
            i0[ax] = k;
            i1[ax] = k + 1;
            c->f0[ax] = (G->u0[ax] + a * G->du[ax]) - (double)k;
            c->df[ax] = G->du[ax];
        }
    }
    c->nvalid = 0;
    c->tmin = INFINITY;
    c->tmax = -INFINITY;
    for (int n = 0; n < 8; ++n) {
        double v = grid_value(g, (n & 1) ? i1[0] : i0[0], (n & 2) ? i1[1] : i0[1],
                              (n & 4) ? i1[2] : i0[2]);
        double t;
        c->valid[n] = insitu__transfer_scale(G->tf, v, &t);
        c->t[n] = t;
        if (c->valid[n]) {
            c->nvalid++;
            if (t < c->tmin) c->tmin = t;
            if (t > c->tmax) c->tmax = t;
        }
    }
    if (c->nvalid == 0)
        return false;
    /* The largest extinction over the t values the cell can reach (the convex hull of its
     * corners): if it is zero the piece is empty. */
    const insitu__transfer *tf = G->tf;
    double rgb[3], x0, x1;
    insitu__transfer_eval(tf, c->tmin, rgb, &x0);
    insitu__transfer_eval(tf, c->tmax, rgb, &x1);
    double xmax = fmax(x0, x1);
    for (int k = 0; k < tf->curve_count && k < INSITU__MAX_CURVE; ++k)
        if (tf->curve_t[k] > c->tmin && tf->curve_t[k] < c->tmax)
            xmax = fmax(xmax, tf->opacity_scale * tf->curve_xi[k]);
    return xmax > 0.0;
}

static void cell_weights(const cellctx *c, double s, double w[8])
{
    double f[3];
    for (int a = 0; a < 3; ++a) {
        double x = c->f0[a] + (s - c->a) * c->df[a];
        f[a] = x < 0.0 ? 0.0 : (x > 1.0 ? 1.0 : x);
    }
    for (int n = 0; n < 8; ++n)
        w[n] = ((n & 1) ? f[0] : 1.0 - f[0]) * ((n & 2) ? f[1] : 1.0 - f[1]) *
               ((n & 4) ? f[2] : 1.0 - f[2]);
}

/* xi_g at s; eg = xi_g * c_g. */
static double grid_eval(const insitu__transfer *tf, const cellctx *c, double s, double eg[3])
{
    double w[8], N = 0.0, W = 0.0;
    cell_weights(c, s, w);
    for (int n = 0; n < 8; ++n)
        if (c->valid[n]) {
            N += w[n] * c->t[n];
            W += w[n];
        }
    if (!(W > 1e-300)) {
        eg[0] = eg[1] = eg[2] = 0.0;
        return 0.0;
    }
    double t = N / W;
    t = t < 0.0 ? 0.0 : (t > 1.0 ? 1.0 : t);
    double rgb[3], xi;
    insitu__transfer_eval(tf, t, rgb, &xi);
    if (!(xi > 0.0)) {
        eg[0] = eg[1] = eg[2] = 0.0;
        return 0.0;
    }
    if (xi > 1e250)
        xi = 1e250;
    xi *= W;
    for (int k = 0; k < 3; ++k)
        eg[k] = isfinite(rgb[k]) ? xi * rgb[k] : 0.0;
    return xi;
}

static double poly3(const double p[4], double x)
{
    return ((p[3] * x + p[2]) * x + p[1]) * x + p[0];
}

/* Roots of the cubic p in (0, 1), by splitting at its critical points and bisecting. */
static int cubic_roots01(const double p[4], double out[3])
{
    double pts[4];
    int np = 0;
    pts[np++] = 0.0;
    double A = 3.0 * p[3], B = 2.0 * p[2], C = p[1], cr[2];
    int nc = 0;
    if (A == 0.0) {
        if (B != 0.0)
            cr[nc++] = -C / B;
    } else {
        double disc = B * B - 4.0 * A * C;
        if (disc >= 0.0) {
            double qq = -0.5 * (B + copysign(sqrt(disc), B));
            if (qq != 0.0) {
                cr[nc++] = qq / A;
                cr[nc++] = C / qq;
            } else {
                cr[nc++] = 0.0;
            }
        }
    }
    if (nc == 2 && cr[0] > cr[1]) { double t = cr[0]; cr[0] = cr[1]; cr[1] = t; }
    for (int k = 0; k < nc; ++k)
        if (cr[k] > 0.0 && cr[k] < 1.0)
            pts[np++] = cr[k];
    pts[np++] = 1.0;
    int nr = 0;
    for (int k = 0; k + 1 < np; ++k) {
        double lo = pts[k], hi = pts[k + 1], flo = poly3(p, lo), fhi = poly3(p, hi);
        if (flo == 0.0) {
            if (lo > 0.0 && (nr == 0 || out[nr - 1] != lo))
                out[nr++] = lo;
            continue;
        }
        if (!(flo * fhi < 0.0))
            continue;
        for (int it = 0; it < 200 && hi - lo > 1e-15; ++it) {
            double mid = 0.5 * (lo + hi), fm = poly3(p, mid);
            if (fm == 0.0) {
                lo = hi = mid;
                break;
            }
            if ((fm < 0.0) == (flo < 0.0)) {
                lo = mid;
                flo = fm;
            } else {
                hi = mid;
            }
        }
        double x = 0.5 * (lo + hi);
        if (x > 0.0 && x < 1.0)
            out[nr++] = x;
    }
    return nr;
}

static int cmp_double(const void *pa, const void *pb)
{
    double a = *(const double *)pa, b = *(const double *)pb;
    return a < b ? -1 : (a > b ? 1 : 0);
}

/* Appends to w->bp (from index w->nbp on) the points in (a, b) where the interpolated
 * scalar crosses a knot of the opacity curve or of the colormap. */
static bool cell_kinks(const gridray *G, const cellctx *c, double a, double b, work *w)
{
    const insitu__transfer *tf = G->tf;
    if (!(c->tmax > c->tmin))
        return true;
    /* corner weights as cubics in x = (s - a)/(b - a) */
    double L = b - a, N[4] = {0, 0, 0, 0}, W[4] = {0, 0, 0, 0};
    for (int n = 0; n < 8; ++n) {
        if (!c->valid[n])
            continue;
        double p[4] = {1, 0, 0, 0};
        for (int ax = 0; ax < 3; ++ax) {
            double al = c->f0[ax], be = L * c->df[ax];
            if (!((n >> ax) & 1)) {
                al = 1.0 - al;
                be = -be;
            }
            double q[4] = {p[0] * al, p[1] * al + p[0] * be, p[2] * al + p[1] * be,
                           p[3] * al + p[2] * be};
            memcpy(p, q, sizeof q);
        }
        for (int k = 0; k < 4; ++k) {
            N[k] += c->t[n] * p[k];
            W[k] += p[k];
        }
    }
    int nk = tf->curve_count > 1 ? tf->curve_count : 0;
    if (nk > INSITU__MAX_CURVE)
        nk = INSITU__MAX_CURVE;
    int nc = (tf->cmap.count > 2 && tf->cmap.x) ? tf->cmap.count - 2 : 0;
    for (int k = 0; k < nk + nc; ++k) {
        double knot = k < nk ? tf->curve_t[k] : tf->cmap.x[k - nk + 1];
        if (!(knot > c->tmin && knot < c->tmax))
            continue;
        double p[4], roots[3];
        for (int j = 0; j < 4; ++j)
            p[j] = N[j] - knot * W[j];
        int nr = cubic_roots01(p, roots);
        for (int j = 0; j < nr; ++j) {
            double s = a + roots[j] * L;
            if (s > a && s < b && !insitu__ref_push_bp(w, s))
                return false;
        }
    }
    return true;
}

/* ------------------------------------------------------------------ integration */

typedef struct rayctx {
    const insitu__transfer *tf;
    const cellctx *cell;       /* NULL: no grid on this piece */
    const hit *hits;
    const uint32_t *act;
    size_t nact;
    double kappa, sqk, tauk;   /* sqrt(kappa); (1/2) sqrt(pi/kappa) (0 for kappa = 0) */
    double tol, inv_span;
    double tau;                /* optical depth so far */
    double c[3], gc[3], ga;
    double depth;
    bool depth_done, stopped;
    long panels;               /* refinements so far: a backstop against runaway inputs */
} rayctx;

typedef struct panel {
    double tau, c[3], gc[3], ga, err;
    double scale;              /* what rounding is relative to: the sums' sizes, and the
                                * absolute error of plain erf differences (eps * fac) */
    double xmax;               /* largest extinction at a node */
} panel;

/* erf(y) - erf(x) for x <= y close together: 5-point Gauss-Legendre of (2/sqrt(pi)) e^{-t^2}
 * over [x, y], accurate to rounding for y - x <= 0.05 (where the difference of two erf
 * values would cancel). */
static double erf_diff_close(double x, double y)
{
    static const double gx[3] = {0.0, 0.538469310105683091036314420700208,
                                 0.906179845938663992797626878299393};
    static const double gw[3] = {0.568888888888888888888888888888889,
                                 0.478628670499366468041291514835638,
                                 0.236926885056189087514264040719918};
    double m = 0.5 * (x + y), h = 0.5 * (y - x), t = m + h * gx[1], u = m - h * gx[1],
           v = m + h * gx[2], w = m - h * gx[2];
    double sum = gw[0] * exp(-m * m) + gw[1] * (exp(-t * t) + exp(-u * u)) +
                 gw[2] * (exp(-v * v) + exp(-w * w));
    return 1.12837916709551257389615890312154517 * h * sum;
}

#define ERF_CLOSE 0.05

/* erf(y) - erf(x) for x <= y without cancellation, in the tails or for close arguments. */
static double erf_diff(double x, double y)
{
    if (y - x <= ERF_CLOSE)
        return erf_diff_close(x, y);
    if (x >= 0.0)
        return erfc(x) - erfc(y);
    if (y <= 0.0)
        return erfc(-y) - erfc(-x);
    return erf(y) - erf(x);
}

static double clampu(const hit *h, double s)
{
    double u = (s - h->sc) * h->inv_r;
    return u < -h->hr ? -h->hr : (u > h->hr ? h->hr : u);
}

/* Optical depth of hit h over [a, b] (a <= b), analytic. */
static double hit_tau(const rayctx *R, const hit *h, double a, double b)
{
    double ua = clampu(h, a), ub = clampu(h, b);
    if (R->kappa > 0.0)
        return h->e0 * h->r * R->tauk * erf_diff(R->sqk * ua, R->sqk * ub);
    return h->e0 * h->r * (ub - ua);
}

static double xi_at(const rayctx *R, double s)
{
    double x = 0.0, eg[3];
    if (R->cell)
        x += grid_eval(R->tf, R->cell, s, eg);
    for (size_t k = 0; k < R->nact; ++k) {
        const hit *h = &R->hits[R->act[k]];
        double u = (s - h->sc) * h->inv_r;
        x += h->e0 * exp(-R->kappa * u * u);
    }
    return x;
}

/* Optical depth from l to s: particles analytic, grid by K15 (the piece is smooth). */
static double tau_between(const rayctx *R, double l, double s)
{
    double t = 0.0;
    for (size_t k = 0; k < R->nact; ++k)
        t += hit_tau(R, &R->hits[R->act[k]], l, s);
    if (R->cell && s > l) {
        double half = 0.5 * (s - l), mid = 0.5 * (s + l), eg[3], g = 0.0;
        for (int k = 0; k < NK; ++k)
            g += K15.w[k] * grid_eval(R->tf, R->cell, mid + half * K15.x[k], eg);
        t += half * g;
    }
    return t;
}

static void eval_panel(const rayctx *R, const rule *Q, double l, double r, panel *P)
{
    const int n = Q->n, ng = Q->ng;
    double half = 0.5 * (r - l), mid = 0.5 * (l + r);
    double s[NK], xg[NK], eg[NK][3], xp[NK], ep[NK][3], tp[NK], tp_tot = 0.0, fac_plain = 0.0;
    for (int k = 0; k < n; ++k) {
        s[k] = mid + half * Q->x[k];
        xp[k] = tp[k] = 0.0;
        ep[k][0] = ep[k][1] = ep[k][2] = 0.0;
        if (R->cell) {
            xg[k] = grid_eval(R->tf, R->cell, s[k], eg[k]);
        } else {
            xg[k] = 0.0;
            eg[k][0] = eg[k][1] = eg[k][2] = 0.0;
        }
    }
    for (size_t j = 0; j < R->nact; ++j) {
        const hit *h = &R->hits[R->act[j]];
        double ul = R->sqk * clampu(h, l), ur = R->sqk * clampu(h, r);
        double fac = R->kappa > 0.0 ? h->e0 * h->r * R->tauk : h->e0 * h->r;
        /* At the nodes tau only needs to be accurate in absolute terms (it goes into T), and
         * the plain erf differences are, to about eps * fac; the close-argument form is
         * needed only where fac is large. The panel total always uses the accurate form. */
        bool close_ok = fac > 256.0;
        if (!close_ok)
            fac_plain += fac;
        double ecl = 0.0, ecml = 0.0, el = 0.0;
        if (ul >= 0.0) {
            ecl = erfc(ul);
        } else {
            ecml = erfc(-ul);
            el = ecml - 1.0;
        }
        tp_tot += R->kappa > 0.0 ? fac * erf_diff(ul, ur) : fac * (ur - ul);
        for (int k = 0; k < n; ++k) {
            double u = (s[k] - h->sc) * h->inv_r;
            double g = exp(-R->kappa * u * u);
            xp[k] += h->e0 * g;
            for (int c = 0; c < 3; ++c)
                ep[k][c] += h->erg[c] * g;
            double uk = R->sqk * clampu(h, s[k]), dtau;
            if (R->kappa > 0.0) {
                if (close_ok && uk - ul <= ERF_CLOSE)
                    dtau = erf_diff_close(ul, uk);
                else if (ul >= 0.0)
                    dtau = ecl - erfc(uk);
                else if (uk <= 0.0)
                    dtau = erfc(-uk) - ecml;
                else
                    dtau = erf(uk) - el;
            } else {
                dtau = uk - ul;
            }
            tp[k] += fac * dtau;
        }
    }
    /* grid optical depth at the nodes, K15 and G7 versions */
    double tgK[NK], tgG[NG], tgK_tot = 0.0, tgG_tot = 0.0;
    for (int i = 0; i < n; ++i) {
        double a = 0.0;
        for (int j = 0; j < n; ++j)
            a += Q->S[i][j] * xg[j];
        tgK[i] = half * a;
        tgK_tot += Q->w[i] * xg[i];
    }
    for (int i = 0; i < ng; ++i) {
        double a = 0.0;
        for (int j = 0; j < ng; ++j)
            a += Q->SG[i][j] * xg[2 * j + 1];
        tgG[i] = half * a;
        tgG_tot += Q->wg[i] * xg[2 * i + 1];
    }
    tgK_tot *= half;
    tgG_tot *= half;
    double cK[3] = {0, 0, 0}, gcK[3] = {0, 0, 0}, gaK = 0.0, aK = 0.0;
    double cG[3] = {0, 0, 0}, gcG[3] = {0, 0, 0}, gaG = 0.0;
    for (int k = 0; k < n; ++k) {
        double T = exp(-(tgK[k] + tp[k]));
        double w = Q->w[k] * T;
        for (int c = 0; c < 3; ++c) {
            cK[c] += w * (eg[k][c] + ep[k][c]);
            gcK[c] += w * eg[k][c];
        }
        gaK += w * xg[k];
        aK += w * (xg[k] + xp[k]);
    }
    for (int g = 0; g < ng; ++g) {
        int k = 2 * g + 1;
        double T = exp(-(tgG[g] + tp[k]));
        double w = Q->wg[g] * T;
        for (int c = 0; c < 3; ++c) {
            cG[c] += w * (eg[k][c] + ep[k][c]);
            gcG[c] += w * eg[k][c];
        }
        gaG += w * xg[k];
    }
    double tauK = tgK_tot + tp_tot, tauG = tgG_tot + tp_tot;
    double alK = -expm1(-tauK), alG = -expm1(-tauG);
    double err = fabs(alK - alG);
    err = fmax(err, fabs(half * aK - alK));
    for (int c = 0; c < 3; ++c) {
        err = fmax(err, half * fabs(cK[c] - cG[c]));
        err = fmax(err, half * fabs(gcK[c] - gcG[c]));
    }
    err = fmax(err, half * fabs(gaK - gaG));
    P->tau = tauK;
    for (int c = 0; c < 3; ++c) {
        P->c[c] = half * cK[c];
        P->gc[c] = half * gcK[c];
    }
    P->ga = half * gaK;
    P->err = isfinite(err) ? err : INFINITY;
    double mag = 0.0, xmax = 0.0;
    for (int k = 0; k < n; ++k) {
        mag += Q->w[k] * (xg[k] + xp[k]);
        xmax = fmax(xmax, xg[k] + xp[k]);
    }
    P->scale = fmax(alK, half * mag) + 4.0 * fac_plain;
    P->xmax = xmax;
}

/* s in [l, r] where the optical depth from l reaches target (0 <= target < tau(l, r)). */
static double find_depth(const rayctx *R, double l, double r, double target, double tau_lr)
{
    double lo = l, hi = r;
    double s = l + (r - l) * (tau_lr > 0.0 ? target / tau_lr : 0.5);
    for (int it = 0; it < 100; ++it) {
        double f = tau_between(R, l, s) - target;
        if (fabs(f) <= 1e-14 * (1.0 + target))
            break;
        if (f < 0.0)
            lo = s;
        else
            hi = s;
        if (!(hi - lo > 4.0 * DBL_EPSILON * fmax(fabs(lo), fabs(hi))))
            break;
        double x = xi_at(R, s), sn = x > 0.0 ? s - f / x : NAN;
        s = (sn > lo && sn < hi) ? sn : 0.5 * (lo + hi);
    }
    return s;
}

static void accept(rayctx *R, double l, double r, const panel *P, double Tin)
{
    for (int c = 0; c < 3; ++c) {
        R->c[c] += Tin * P->c[c];
        R->gc[c] += Tin * P->gc[c];
    }
    R->ga += Tin * P->ga;
    const double ln2 = 0.69314718055994530942;
    if (!R->depth_done && R->tau + P->tau > ln2) {
        R->depth = find_depth(R, l, r, ln2 - R->tau, P->tau);
        R->depth_done = true;
    }
    R->tau += P->tau;
    if (R->tau > -log(T_STOP))
        R->stopped = true;
}

static bool panel_ok(const rayctx *R, const panel *P, double l, double r, double Tin)
{
    double budget = 0.5 * R->tol * (Tin * -expm1(-P->tau) + (r - l) * R->inv_span);
    /* Below rounding level the estimate is noise and halving would not help: rounding of
     * the sums, and of the node positions themselves (an ulp of s, whatever the width). */
    double noise = 64.0 * P->scale + 8.0 * fmax(fabs(l), fabs(r)) * P->xmax;
    return Tin * P->err <= budget + Tin * DBL_EPSILON * noise;
}

/* K7 first (most pieces are short and smooth), then K15, then halves. */
static void integrate(rayctx *R, double l, double r, int depth)
{
    if (R->stopped)
        return;
    panel P;
    double Tin = exp(-R->tau);
    eval_panel(R, &K7, l, r, &P);
    if (!panel_ok(R, &P, l, r, Tin)) {
        eval_panel(R, &K15, l, r, &P);
        double m = 0.5 * (l + r);
        R->panels += 2;
        if (!panel_ok(R, &P, l, r, Tin) && depth < MAX_DEPTH && m > l && m < r &&
            R->panels < MAX_PANELS) {
            integrate(R, l, m, depth + 1);
            integrate(R, m, r, depth + 1);
            return;
        }
    }
    accept(R, l, r, &P, Tin);
}

static bool trace(const insitu__ref_scene *sc, const pset *P, work *w, const double o[3],
                  const double dir[3], double rgba[4], double grid_rgba[4], double *depth)
{
    pthread_once(&tables_once, init_tables);
    double d[3] = {dir[0], dir[1], dir[2]};
    double dl = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    rayctx R;
    memset(&R, 0, sizeof R);
    R.depth = INFINITY;
    bool ok = true;
    if (!(dl > 0.0) || !isfinite(dl) || !isfinite(o[0]) || !isfinite(o[1]) || !isfinite(o[2]))
        goto done;
    for (int a = 0; a < 3; ++a)
        d[a] /= dl;

    gridray G;
    memset(&G, 0, sizeof G);
    grid_setup(sc->grid, sc->grid_tf, o, d, &G);
    if (!insitu__ref_gather_hits(P, o, d, w)) {
        ok = false;
        goto done;
    }
    insitu__ref_sort_merge_hits(w);
    double kappa = P ? P->kappa : 0.0;
    if (!(kappa > 0.0) || !isfinite(kappa))
        kappa = 0.0;
    w->nbp = 0;
    if (G.hit && !grid_planes(&G, w)) {
        ok = false;
        goto done;
    }
    for (size_t i = 0; i < w->nhits; ++i) {
        const hit *h = &w->hits[i];
        if (!insitu__ref_push_bp(w, h->s_in) || !insitu__ref_push_bp(w, h->s_out) ||
            (kappa > 2.0 && h->sc > h->s_in && h->sc < h->s_out && !insitu__ref_push_bp(w, h->sc))) {
            ok = false;
            goto done;
        }
    }
    if (w->nbp < 2)
        goto done;
    qsort(w->bp, w->nbp, sizeof(double), cmp_double);
    size_t nb = 1;
    for (size_t i = 1; i < w->nbp; ++i)
        if (w->bp[i] != w->bp[nb - 1])
            w->bp[nb++] = w->bp[i];
    w->nbp = nb;
    if (!insitu__ref_grow((void **)&w->active, &w->cap_active, w->nhits + 1, sizeof(uint32_t))) {
        ok = false;
        goto done;
    }

    R.tf = sc->grid_tf;
    R.hits = w->hits;
    R.act = w->active;
    R.kappa = kappa;
    R.sqk = sqrt(kappa);
    R.tauk = kappa > 0.0 ? 0.5 * sqrt(INSITU__PI / kappa) : 0.0;
    R.tol = sc->tolerance > 0.0 && isfinite(sc->tolerance) ? sc->tolerance : 1e-6;
    if (R.tol < 1e-15)
        R.tol = 1e-15;
    double span = w->bp[nb - 1] - w->bp[0];
    R.inv_span = span > 0.0 ? 1.0 / span : 0.0;

    size_t next = 0, nact = 0;
    size_t nsegs = nb; /* the kink points of a cell go after the breakpoints */
    for (size_t i = 0; i + 1 < nsegs && !R.stopped; ++i) {
        double a = w->bp[i], b = w->bp[i + 1];
        while (next < w->nhits && w->hits[next].s_in <= a)
            w->active[nact++] = (uint32_t)next++;
        size_t keep = 0;
        for (size_t k = 0; k < nact; ++k)
            if (w->hits[w->active[k]].s_out > a)
                w->active[keep++] = w->active[k];
        nact = keep;
        cellctx cell;
        bool grid_on = G.hit && a >= G.s_in && b <= G.s_out && cell_setup(&G, a, b, &cell);
        if (!grid_on && nact == 0)
            continue;
        R.cell = grid_on ? &cell : NULL;
        R.nact = nact;
        size_t base = w->nbp;
        if (grid_on) {
            if (!cell_kinks(&G, &cell, a, b, w)) {
                ok = false;
                goto done;
            }
            qsort(w->bp + base, w->nbp - base, sizeof(double), cmp_double);
        }
        double lo = a;
        for (size_t k = base; k <= w->nbp && !R.stopped; ++k) {
            double hi = k < w->nbp ? w->bp[k] : b;
            if (hi > lo) {
                integrate(&R, lo, hi, 0);
                lo = hi;
            }
        }
        w->nbp = base;
    }

done:
    rgba[0] = ok ? R.c[0] : 0.0;
    rgba[1] = ok ? R.c[1] : 0.0;
    rgba[2] = ok ? R.c[2] : 0.0;
    rgba[3] = ok ? -expm1(-R.tau) : 0.0;
    if (grid_rgba) {
        grid_rgba[0] = ok ? R.gc[0] : 0.0;
        grid_rgba[1] = ok ? R.gc[1] : 0.0;
        grid_rgba[2] = ok ? R.gc[2] : 0.0;
        grid_rgba[3] = ok ? R.ga : 0.0;
    }
    if (depth)
        *depth = ok ? R.depth : INFINITY;
    return ok;
}

void insitu__reference_ray(const insitu__ref_scene *scene, const double o[3], const double d[3],
                           double rgba[4], double grid_rgba[4], double *depth)
{
    pset P;
    memset(&P, 0, sizeof P);
    const insitu__particle_set *ps = scene ? scene->particles : NULL;
    if (ps && ps->count > 0 && ps->pos && ps->radius && ps->sigma && ps->rgb) {
        P.count = ps->count;
        P.pos = ps->pos;
        P.radius = ps->radius;
        P.sigma = ps->sigma;
        P.rgb = ps->rgb;
        P.kappa = ps->kappa;
    }
    insitu__ref_scene empty;
    memset(&empty, 0, sizeof empty);
    work w;
    memset(&w, 0, sizeof w);
    /* Allocation failure cannot be reported here: the ray comes back transparent. */
    trace(scene ? scene : &empty, &P, &w, o, d, rgba, grid_rgba, depth);
    insitu__ref_work_free(&w);
}

/* ------------------------------------------------------------------ whole views */

typedef struct job {
    const insitu__ref_scene *scene;
    const pset *P;
    const insitu__view *view;
    float *rgba, *grid_rgba, *depth;
    pthread_mutex_t lock;
    int next_row;
    bool oom;
} job;

static void *worker(void *arg)
{
    job *J = arg;
    work w;
    memset(&w, 0, sizeof w);
    const insitu__view *v = J->view;
    for (;;) {
        pthread_mutex_lock(&J->lock);
        int row = J->oom ? v->height : J->next_row++;
        pthread_mutex_unlock(&J->lock);
        if (row >= v->height)
            break;
        for (int i = 0; i < v->width; ++i) {
            double dir[3], c[4], g[4], z;
            insitu__view_ray(v, i + 0.5, row + 0.5, dir);
            if (!trace(J->scene, J->P, &w, v->eye, dir, c, g, &z)) {
                pthread_mutex_lock(&J->lock);
                J->oom = true;
                pthread_mutex_unlock(&J->lock);
                break;
            }
            size_t px = (size_t)row * (size_t)v->width + (size_t)i;
            for (int k = 0; k < 4; ++k) {
                J->rgba[4 * px + k] = (float)c[k];
                if (J->grid_rgba)
                    J->grid_rgba[4 * px + k] = (float)g[k];
            }
            if (J->depth)
                J->depth[px] = (float)z;
        }
    }
    insitu__ref_work_free(&w);
    return NULL;
}

insitu_result insitu__reference_render(const insitu__ref_scene *scene, const insitu__view *view,
                                       int threads, float *rgba, float *grid_rgba, float *depth,
                                       insitu__msg *m)
{
    if (!scene || !view || !rgba)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "reference renderer: NULL scene, view or output");
    if (view->width <= 0 || view->height <= 0)
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "reference renderer: view size %dx%d", view->width, view->height);
    if (scene->grid && !grid_usable(scene->grid, scene->grid_tf))
        return insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                            "reference renderer: grid needs dims >= 1, finite origin, "
                            "spacing > 0, values, a float dtype and a transfer function");
    pthread_once(&tables_once, init_tables);
    pset P;
    insitu_result r = insitu__ref_pset_build(scene->particles, &P, m);
    if (r != INSITU_OK)
        return r;
    job J = {.scene = scene, .P = &P, .view = view, .rgba = rgba, .grid_rgba = grid_rgba,
             .depth = depth, .next_row = 0, .oom = false};
    if (pthread_mutex_init(&J.lock, NULL) != 0) {
        insitu__ref_pset_free(&P);
        return insitu__fail(m, INSITU_ERR_INTERNAL, "reference renderer: pthread_mutex_init failed");
    }
    long nt = threads > 0 ? threads : sysconf(_SC_NPROCESSORS_ONLN);
    if (nt < 1) nt = 1;
    if (nt > 256) nt = 256;
    if (nt > view->height) nt = view->height;
    pthread_t tid[256];
    int started = 0;
    for (long t = 1; t < nt; ++t) {
        if (pthread_create(&tid[started], NULL, worker, &J) != 0)
            break; /* fewer threads, same result */
        started++;
    }
    worker(&J);
    for (int t = 0; t < started; ++t)
        pthread_join(tid[t], NULL);
    pthread_mutex_destroy(&J.lock);
    insitu__ref_pset_free(&P);
    if (J.oom)
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                            "reference renderer: out of memory tracing a %dx%d view",
                            view->width, view->height);
    return INSITU_OK;
}
