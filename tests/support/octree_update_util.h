/* octree_update_util.h -- shared by the incremental octree's tests (octree/test_octree_update.c,
 * on the CPU alone, and gl/test_octree_update_gl.c, through the renderer): a seeded random
 * sequence, a changing particle list, leaf sets compared against a fresh build. */
#ifndef INSITU_TEST_OCTREE_UPDATE_UTIL_H
#define INSITU_TEST_OCTREE_UPDATE_UTIL_H

#include "check.h"
#include "util.h"
#include "scene.h"
#include "octree/octree.h"
#include "testing.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ------------------------------------------------------------------ random numbers */

static uint64_t rng_s = 0x0C7EEULL;
static double ur(void)
{
    rng_s ^= rng_s << 13;
    rng_s ^= rng_s >> 7;
    rng_s ^= rng_s << 17;
    return (double)(rng_s >> 11) / 9007199254740992.0;
}
static double nr(void)
{
    double u = ur(), v = ur();
    return sqrt(-2.0 * log(u > 1e-300 ? u : 1e-300)) * cos(2 * INSITU__PI * v);
}
static size_t ui(size_t n)
{
    return n ? (size_t)(ur() * (double)n) % n : 0;
}

/* ------------------------------------------------------------------ a changing particle list */

typedef struct plist {
    size_t n, cap;
    double *pos, *radius, *sigma, *rgb;
    int64_t *ids;
    int64_t next_id;
    double centre[4][3];
} plist;

static void pl_reserve(plist *p, size_t n)
{
    if (n <= p->cap)
        return;
    size_t c = 2 * n + 16;
    p->pos = realloc(p->pos, 3 * c * sizeof(double));
    p->radius = realloc(p->radius, c * sizeof(double));
    p->sigma = realloc(p->sigma, c * sizeof(double));
    p->rgb = realloc(p->rgb, 3 * c * sizeof(double));
    p->ids = realloc(p->ids, c * sizeof(int64_t));
    p->cap = c;
}

static void pl_place(plist *p, size_t i)
{
    const double *c = p->centre[ui(4)];
    for (int k = 0; k < 3; ++k)
        p->pos[3 * i + k] = fmin(fmax(c[k] + 0.08 * nr(), 0.0), 1.0);
}

static void pl_add(plist *p)
{
    pl_reserve(p, p->n + 1);
    size_t i = p->n++;
    pl_place(p, i);
    p->radius[i] = 0.004 * pow(6.0, ur());
    p->sigma[i] = 20 + 40 * ur();
    for (int k = 0; k < 3; ++k)
        p->rgb[3 * i + k] = ur();
    p->ids[i] = p->next_id++;
}

static void pl_init(plist *p, size_t n)
{
    memset(p, 0, sizeof *p);
    p->next_id = 1000;
    for (int b = 0; b < 4; ++b)
        for (int k = 0; k < 3; ++k)
            p->centre[b][k] = 0.25 + 0.5 * ur();
    for (size_t i = 0; i < n; ++i)
        pl_add(p);
}

static void pl_free(plist *p)
{
    free(p->pos); free(p->radius); free(p->sigma); free(p->rgb); free(p->ids);
    memset(p, 0, sizeof *p);
}

static void pl_swap(plist *p, size_t a, size_t b)
{
    for (int k = 0; k < 3; ++k) {
        double t = p->pos[3 * a + k]; p->pos[3 * a + k] = p->pos[3 * b + k]; p->pos[3 * b + k] = t;
        t = p->rgb[3 * a + k]; p->rgb[3 * a + k] = p->rgb[3 * b + k]; p->rgb[3 * b + k] = t;
    }
    double t = p->radius[a]; p->radius[a] = p->radius[b]; p->radius[b] = t;
    t = p->sigma[a]; p->sigma[a] = p->sigma[b]; p->sigma[b] = t;
    int64_t id = p->ids[a]; p->ids[a] = p->ids[b]; p->ids[b] = id;
}

static void pl_set(const plist *p, insitu__particle_set *ps, bool with_ids)
{
    memset(ps, 0, sizeof *ps);
    ps->count = p->n;
    ps->pos = p->pos;
    ps->radius = p->radius;
    ps->sigma = p->sigma;
    ps->rgb = p->rgb;
    ps->ids = with_ids ? p->ids : NULL;
    ps->kappa = 3.0;
}

enum { ACT_SMALL, ACT_JUMP, ACT_BIRTH, ACT_DEATH, ACT_REORDER, ACT_RADIUS, ACT_LEAVE,
       ACT_COLOUR, ACT_COUNT };
static const char *act_names[ACT_COUNT] = {"small moves", "large jumps", "births", "deaths",
                                           "reorders", "radius changes", "leaving the box",
                                           "colour changes"};

/* One random step. `reorder` allows shuffles (particles matched by id); without it deaths
 * remove from the tail or swap the last particle in (slot-friendly), never shifting. */
static void pl_step(plist *p, bool reorder, size_t acts[ACT_COUNT])
{
    for (int a = 0; a < ACT_COUNT; ++a) {
        if (ur() > (a == ACT_LEAVE ? 0.12 : a == ACT_REORDER ? 0.25 : 0.4))
            continue;
        if (a == ACT_REORDER && !reorder)
            continue;
        acts[a]++;
        size_t k = 1 + ui(p->n / 20 + 2);
        switch (a) {
        case ACT_SMALL:
            for (size_t j = 0; j < 4 * k; ++j) {
                size_t i = ui(p->n);
                for (int c = 0; c < 3; ++c)
                    p->pos[3 * i + c] = fmin(fmax(p->pos[3 * i + c] + 0.003 * nr(), 0.0), 1.0);
            }
            break;
        case ACT_JUMP:
            for (size_t j = 0; j < k; ++j)
                pl_place(p, ui(p->n));
            break;
        case ACT_BIRTH:
            for (size_t j = 0; j < k; ++j)
                pl_add(p);
            break;
        case ACT_DEATH:
            for (size_t j = 0; j < k && p->n > 10; ++j) {
                size_t i = ur() < 0.5 ? p->n - 1 : ui(p->n);
                pl_swap(p, i, p->n - 1);
                p->n--;
            }
            break;
        case ACT_REORDER:
            if (ur() < 0.3) {
                for (size_t i = p->n - 1; i > 0; --i)
                    pl_swap(p, i, ui(i + 1));
            } else {
                for (size_t j = 0; j < k; ++j)
                    pl_swap(p, ui(p->n), ui(p->n));
            }
            break;
        case ACT_RADIUS:
            for (size_t j = 0; j < k; ++j) {
                size_t i = ui(p->n);
                p->radius[i] = fmin(fmax(p->radius[i] * pow(3.0, 2 * ur() - 1), 0.002), 0.06);
            }
            break;
        case ACT_LEAVE: {
            /* Out of the root box (it grows: a rebuild), or back in (it shrinks). */
            size_t i = ui(p->n);
            for (int c = 0; c < 3; ++c)
                p->pos[3 * i + c] = ur() < 0.5 ? -0.3 * ur() : 1.0 + 0.3 * ur();
            break;
        }
        case ACT_COLOUR:
            for (size_t j = 0; j < k; ++j) {
                size_t i = ui(p->n);
                p->sigma[i] = 20 + 40 * ur();
                p->rgb[3 * i] = ur();
            }
            break;
        }
    }
    /* Wanderers outside the box come back now and then, so the box shrinks again. */
    if (ur() < 0.15)
        for (size_t i = 0; i < p->n; ++i)
            for (int c = 0; c < 3; ++c)
                if (p->pos[3 * i + c] < 0.0 || p->pos[3 * i + c] > 1.0)
                    p->pos[3 * i + c] = fmin(fmax(p->pos[3 * i + c], 0.0), 1.0);
}

/* ------------------------------------------------------------------ leaf sets */

typedef struct leaf {
    int depth;
    uint32_t q[3];
    size_t count;
    uint32_t *list;            /* sorted, in the numbering of the comparison */
} leaf;

typedef struct leafset {
    leaf *v;
    size_t n, cap;
    const uint32_t *map;       /* optional: particle index -> comparison numbering */
} leafset;

static int cmp_u32(const void *a, const void *b)
{
    uint32_t x = *(const uint32_t *)a, y = *(const uint32_t *)b;
    return x < y ? -1 : x > y;
}

static void collect(void *user, const insitu__octree_leaf *l)
{
    leafset *ls = user;
    if (ls->n == ls->cap) {
        ls->cap = ls->cap ? 2 * ls->cap : 256;
        ls->v = realloc(ls->v, ls->cap * sizeof *ls->v);
    }
    leaf *o = &ls->v[ls->n++];
    o->depth = l->depth;
    memcpy(o->q, l->coord, sizeof o->q);
    o->count = l->count;
    o->list = malloc((l->count ? l->count : 1) * sizeof *o->list);
    for (size_t j = 0; j < l->count; ++j)
        o->list[j] = ls->map ? ls->map[l->particles[j]] : l->particles[j];
    qsort(o->list, l->count, sizeof *o->list, cmp_u32);
}

static int cmp_leaf(const void *a, const void *b)
{
    const leaf *x = a, *y = b;
    if (x->depth != y->depth)
        return x->depth < y->depth ? -1 : 1;
    for (int k = 0; k < 3; ++k)
        if (x->q[k] != y->q[k])
            return x->q[k] < y->q[k] ? -1 : 1;
    return 0;
}

static void leafset_free(leafset *ls)
{
    for (size_t i = 0; i < ls->n; ++i)
        free(ls->v[i].list);
    free(ls->v);
    memset(ls, 0, sizeof *ls);
}

/* Number of leaves that differ (cell, count or members); prints the first few. */
static size_t leafsets_diff(leafset *a, leafset *b, const char *what, int step)
{
    qsort(a->v, a->n, sizeof *a->v, cmp_leaf);
    qsort(b->v, b->n, sizeof *b->v, cmp_leaf);
    size_t diff = a->n > b->n ? a->n - b->n : b->n - a->n, printed = 0;
    for (size_t i = 0; i < a->n && i < b->n; ++i) {
        const leaf *x = &a->v[i], *y = &b->v[i];
        if (cmp_leaf(x, y) || x->count != y->count ||
            memcmp(x->list, y->list, x->count * sizeof *x->list)) {
            if (printed++ < 3)
                printf("  step %d %s: leaf %zu: depth %d (%u %u %u) count %zu vs depth %d "
                       "(%u %u %u) count %zu\n", step, what, i, x->depth, x->q[0], x->q[1],
                       x->q[2], x->count, y->depth, y->q[0], y->q[1], y->q[2], y->count);
            diff++;
        }
    }
    if (diff && a->n != b->n)
        printf("  step %d %s: %zu leaves vs %zu\n", step, what, a->n, b->n);
    return diff;
}

/* Leaves as they are stored, lists in their stored order (collect sorts them). */
static void collect_raw(void *user, const insitu__octree_leaf *l)
{
    leafset *ls = user;
    collect(user, l);
    memcpy(ls->v[ls->n - 1].list, l->particles, l->count * sizeof *l->particles);
}

/* prev = p's positions and radii (what an update is given as the previous step). */
static void pl_keep(plist *prev, const plist *p)
{
    pl_reserve(prev, p->n);
    prev->n = p->n;
    memcpy(prev->pos, p->pos, 3 * p->n * sizeof(double));
    memcpy(prev->radius, p->radius, p->n * sizeof(double));
}

/* 8 particles at the corners, bigger than any pl_add makes: while they stay and the others
 * stay in the unit box, the spheres' box (and so the root box) stays. */
static void pl_corners(plist *p)
{
    for (int c = 0; c < 8; ++c) {
        pl_add(p);
        for (int k = 0; k < 3; ++k)
            p->pos[3 * (p->n - 1) + k] = (c >> k) & 1;
        p->radius[p->n - 1] = 0.03;
    }
}

/* The bench's step: k random particles of the first `movable` moved to where another of them
 * is, plus a jitter of 0.01, within the unit box. */
static void pl_move_to_others(plist *p, size_t k, size_t movable)
{
    for (size_t j = 0; j < k; ++j) {
        size_t i = ui(movable), o = ui(movable);
        for (int c = 0; c < 3; ++c)
            p->pos[3 * i + c] = fmin(fmax(p->pos[3 * o + c] + 0.01 * (ur() - 0.5), 0.0), 1.0);
    }
}

/* Leaves of t against a fresh 1-thread build of ps at T (max_depth 16): the differences. */
static size_t diff_fresh(const insitu__octree *t, const insitu__particle_set *ps, int T,
                         const char *what, int step)
{
    insitu__octree *fresh = NULL;
    insitu__msg m = {{0}};
    CHECK_MSG(insitu__octree_build(ps, T, 16, &fresh, &m) == INSITU_OK, "%s", m.text);
    leafset a = {0}, b = {0};
    insitu__octree_for_each_leaf(t, collect, &a);
    insitu__octree_for_each_leaf(fresh, collect, &b);
    size_t diff = leafsets_diff(&a, &b, what, step);
    leafset_free(&a);
    leafset_free(&b);
    insitu__octree_free(&fresh);
    return diff;
}

#endif
