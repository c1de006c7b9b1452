/* reference_int.h -- private to the reference renderer: the particles it traces (a merged
 * copy with a BVH) and a thread's workspace, made in reference_particles.c and used by the
 * integration in reference.c. Never installed. */
#ifndef INSITU_REFERENCE_INT_H
#define INSITU_REFERENCE_INT_H

#include "reference.h"
#include "util.h"

/* Particles as the renderer uses them: either the scene's arrays as they are, or a merged
 * copy (exact duplicates combined) with a BVH over the spheres. */
typedef struct bvh_node {
    double lo[3], hi[3];
    uint32_t right;            /* internal: index of the second child (the first is next) */
    uint32_t start, count;     /* leaf when count > 0 */
} bvh_node;

typedef struct pset {
    size_t count;
    const double *pos, *radius, *sigma, *rgb;
    double kappa;
    bvh_node *nodes;           /* NULL: test every particle */
    uint32_t *order;           /* BVH leaf order */
    double *owned;             /* storage of the merged copy */
} pset;

/* A particle's chord on one ray: xi(s) = e0 exp(-kappa ((s - sc)/r)^2) for s_in < s < s_out. */
typedef struct hit {
    double s_in, s_out;        /* clipped to s >= 0 */
    double sc, q, r, inv_r, hr;/* closest approach, (d/r)^2, radius, 1/r, h/r */
    double e0, erg[3];         /* sigma exp(-kappa q), and that times the colour */
} hit;

typedef struct work {
    hit *hits;
    size_t nhits, cap_hits;
    double *bp;
    size_t nbp, cap_bp;
    uint32_t *active;
    size_t cap_active;
    uint32_t *stack;
    size_t cap_stack;
    bool oom;
} work;

/* Grows *p (capacity *cap elements of elem bytes, doubling from 64) to hold `need`; false
 * when out of memory, *p unchanged. */
bool insitu__ref_grow(void **p, size_t *cap, size_t need, size_t elem);
void insitu__ref_work_free(work *w);
/* Appends breakpoint s to w->bp; false when out of memory. */
bool insitu__ref_push_bp(work *w, double s);
/* The chords of P's usable particles on the ray o + s d (d unit), into w->hits, through the
 * BVH where P has one; false when out of memory. */
bool insitu__ref_gather_hits(const pset *P, const double o[3], const double d[3], work *w);
/* Sorts w's hits by entry and merges those that are the same function along the ray. */
void insitu__ref_sort_merge_hits(work *w);
/* The merged copy of ps (coincident particles become one) and its BVH; an empty set for NULL
 * or no particles. */
insitu_result insitu__ref_pset_build(const insitu__particle_set *ps, pset *out, insitu__msg *m);
void insitu__ref_pset_free(pset *P);

#endif /* INSITU_REFERENCE_INT_H */
