/* points/slots.c -- SLOTS, and the change scan.
 *
 * The particle buffers and the tree's entries are indexed by slot, not by the order the
 * simulation hands the particles over in. Matched by id (insitu_particles.ids), a particle
 * keeps its slot from step to step however the simulation reorders its arrays; without ids
 * slot = index. Slots stay dense, 0 .. count - 1: survivors keep their slot when it is below
 * the new count, and the free slots below it go, in ascending order, first to the survivors
 * whose slot is not, then to the newborn (in the order handed over). A particle whose centre
 * or radius changed (or that took over a slot) goes to insitu__octree_update; one whose colour
 * or sigma changed is re-uploaded in place.
 *
 * find_changes reads every slot's old and new words (64 bytes each a particle, at memory
 * speed): on the tree's threads, in pieces, when there are FIND_MIN slots or more (tests:
 * insitu__renderer_set_find_min; docs/renderer_notes.md has the timing). The pieces' lists are
 * then closed up, in order, so they are the one pass's. */
#include "points/points.h"
#include "memory.h"
#include "parallel.h"

#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void insitu__particle_set_free(insitu__particle_set *ps)
{
    free(ps->pos);
    free(ps->radius);
    free(ps->sigma);
    free(ps->rgb);
    memset(ps, 0, sizeof *ps);
}

static bool grow_u32(uint32_t **v, size_t *cap, size_t n)
{
    if (n <= *cap && *v)
        return true;
    size_t c = n + n / 4 + 16;
    uint32_t *nv = insitu__big_realloc(*v, c * sizeof *nv);
    if (!nv)
        return false;
    *v = nv;
    *cap = c;
    return true;
}


void insitu__points_free(insitu__points *p)
{
    insitu__octree_free(&p->tree);
    free(p->pt_changed);
    p->pt_changed = NULL;
    p->pt_changed_n = p->pt_changed_cap = 0;
    free(p->pt_what);
    p->pt_what = NULL;
    p->pt_what_cap = 0;
    free(p->moved_slots);
    p->moved_slots = NULL;
    p->moved_cap = 0;
    free(p->coin_table);
    p->coin_table = NULL;
    p->coin_cap = 0;
    p->coin_valid = false;
    insitu__particle_set_free(&p->slots);
    insitu__particle_set_free(&p->scratch_set);
    insitu__particle_set_free(&p->merged);
    insitu__particle_set_free(&p->far_set);
    p->far_bulk = p->far_n = 0;
    free(p->slot_src);
    free(p->scratch_src);
    free(p->slot_id);
    free(p->scratch_id);
    p->slot_src = p->scratch_src = NULL;
    p->slot_id = p->scratch_id = NULL;
    p->slots_cap = p->scratch_cap = 0;
    p->slots_valid = false;
}

static bool grow_set(insitu__particle_set *ps, size_t *cap, uint32_t **src, int64_t **ids, size_t n)
{
    if (n <= *cap && ps->pos)
        return true;
    size_t c = n + n / 4 + 16;
    /* (large: huge pages, insitu__big_realloc; at 1,000,000 particles these are 2 x 76 MB,
     * whose first writes at 4 KiB pages were slow: docs/renderer_notes.md) */
    double *pos = insitu__big_realloc(ps->pos, 3 * c * sizeof *pos);
    if (pos) ps->pos = pos;
    double *rad = insitu__big_realloc(ps->radius, c * sizeof *rad);
    if (rad) ps->radius = rad;
    double *sig = insitu__big_realloc(ps->sigma, c * sizeof *sig);
    if (sig) ps->sigma = sig;
    double *rgb = insitu__big_realloc(ps->rgb, 3 * c * sizeof *rgb);
    if (rgb) ps->rgb = rgb;
    uint32_t *sr = insitu__big_realloc(*src, c * sizeof *sr);
    if (sr) *src = sr;
    int64_t *id = insitu__big_realloc(*ids, c * sizeof *id);
    if (id) *ids = id;
    if (!pos || !rad || !sig || !rgb || !sr || !id)
        return false;
    *cap = c;
    return true;
}

static uint64_t hash_id(int64_t id)
{
    uint64_t h = (uint64_t)id * 0x9E3779B97F4A7C15ull;
    return h ^ (h >> 31);
}

/* Fills p->scratch_set (and scratch_src, scratch_id) with `in` in slot order, matched against
 * the current slots. *matched: false when there was nothing to match against (every slot new). */
insitu_result insitu__points_assign_slots(insitu__points *p, const insitu__particle_set *in, bool *matched,
                                          insitu__msg *m)
{
    size_t n = in->count;
    if (!grow_set(&p->scratch_set, &p->scratch_cap, &p->scratch_src, &p->scratch_id, n))
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory for %zu particle slots", n);
    uint32_t *src = p->scratch_src;
    bool by_id = in->ids != NULL;
    *matched = p->slots_valid && p->slots_by_id == by_id;
    if (!by_id || !*matched) {
        for (size_t i = 0; i < n; ++i)
            src[i] = (uint32_t)i;
    }
    /* The ids in the slots' order, none born (a simulation that keeps its arrays' order):
     * every particle keeps its slot, and the ids are unique since the slots' were. */
    bool same_order = by_id && *matched && n <= p->slots.count &&
                      (n == 0 || memcmp(in->ids, p->slot_id, n * sizeof *in->ids) == 0);
    if (same_order)
        for (size_t i = 0; i < n; ++i)
            src[i] = (uint32_t)i;
    if (by_id && !same_order) {
        size_t nold = *matched ? p->slots.count : 0, cap = 16;
        while (cap < 2 * (n + nold))
            cap *= 2;
        /* id -> (old slot or NONE, input index that claimed it or NONE) */
        struct ent { int64_t id; uint32_t slot, claimed; } *tab = insitu__big_malloc(cap * sizeof *tab);
        uint32_t *mt = malloc((n ? n : 1) * sizeof *mt);
        unsigned char *kept = calloc(n ? n : 1, 1);
        if (!tab || !mt || !kept) {
            free(tab); free(mt); free(kept);
            return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory matching particle ids");
        }
        for (size_t i = 0; i < cap; ++i)
            tab[i].slot = tab[i].claimed = UINT32_MAX, tab[i].id = 0;
        for (size_t s = 0; s < nold; ++s) {
            size_t h = hash_id(p->slot_id[s]) & (cap - 1);
            while (tab[h].slot != UINT32_MAX || tab[h].claimed != UINT32_MAX)
                h = (h + 1) & (cap - 1);
            tab[h].id = p->slot_id[s];
            tab[h].slot = (uint32_t)s;
        }
        insitu_result res = INSITU_OK;
        for (size_t i = 0; i < n && res == INSITU_OK; ++i) {
            int64_t id = in->ids[i];
            size_t h = hash_id(id) & (cap - 1);
            while ((tab[h].slot != UINT32_MAX || tab[h].claimed != UINT32_MAX) && tab[h].id != id)
                h = (h + 1) & (cap - 1);
            if (tab[h].claimed != UINT32_MAX) {
                char name[24];
                if (in->ids_unsigned)
                    snprintf(name, sizeof name, "%llu", (unsigned long long)(uint64_t)id);
                else
                    snprintf(name, sizeof name, "%lld", (long long)id);
                res = insitu__fail(m, INSITU_ERR_INVALID_ARGUMENT,
                                   "particles: id %s is given twice (particles %lu and %zu); ids "
                                   "must be unique", name, (unsigned long)tab[h].claimed, i);
                break;
            }
            tab[h].id = id;
            tab[h].claimed = (uint32_t)i;
            mt[i] = tab[h].slot;   /* UINT32_MAX: newborn */
        }
        if (res == INSITU_OK && *matched) {
            /* Survivors below the new count keep their slot; the rest fill the holes. */
            for (size_t i = 0; i < n; ++i)
                if (mt[i] < n) {
                    kept[mt[i]] = 1;
                    src[mt[i]] = (uint32_t)i;
                }
            size_t hole = 0;
            for (int pass = 0; pass < 2; ++pass)
                for (size_t i = 0; i < n; ++i) {
                    bool mine = pass == 0 ? (mt[i] != UINT32_MAX && mt[i] >= n) : mt[i] == UINT32_MAX;
                    if (!mine)
                        continue;
                    while (kept[hole])
                        hole++;
                    kept[hole] = 1;
                    src[hole] = (uint32_t)i;
                }
        }
        free(tab); free(mt); free(kept);
        if (res != INSITU_OK)
            return res;
    }
    insitu__particle_set *ps = &p->scratch_set;
    ps->count = n;
    ps->kappa = in->kappa;
    ps->ids = NULL;
    for (size_t s = 0; s < n; ++s) {
        size_t i = src[s];
        memcpy(ps->pos + 3 * s, in->pos + 3 * i, 3 * sizeof(double));
        ps->radius[s] = in->radius[i];
        ps->sigma[s] = in->sigma[i];
        memcpy(ps->rgb + 3 * s, in->rgb + 3 * i, 3 * sizeof(double));
        p->scratch_id[s] = by_id ? in->ids[i] : (int64_t)s;
    }
    return INSITU_OK;
}

void insitu__points_swap_slots(insitu__points *p, bool by_id)
{
    insitu__particle_set ts = p->slots; p->slots = p->scratch_set; p->scratch_set = ts;
    size_t tc = p->slots_cap; p->slots_cap = p->scratch_cap; p->scratch_cap = tc;
    uint32_t *tsrc = p->slot_src; p->slot_src = p->scratch_src; p->scratch_src = tsrc;
    int64_t *tid = p->slot_id; p->slot_id = p->scratch_id; p->scratch_id = tid;
    p->slots_valid = true;
    p->slots_by_id = by_id;
}

/* Changed centres or radii (what the update's cost grows with; moved_slots gets them, deaths
 * included) and the slots whose point data changed (pt_changed: centre, radius, colour or
 * sigma, births included; all that an update uploads of the point buffers), in one pass. */
/* Slots s0 .. s1 - 1 of find_changes: their changed slots into pt_changed / pt_what from
 * min(s0, n) and their moved slots into moved_slots from s0 (a piece never writes past its own
 * slots there); *np, *moved: how many. */
static void scan_changes(insitu__points *p, const insitu__particle_set *next, size_t s0,
                         size_t s1, size_t *np_out, size_t *moved_out)
{
    size_t n = next->count, nold = p->slots.count, changed = 0, np = 0;
    const insitu__particle_set *o = &p->slots;
    size_t p0 = s0 < n ? s0 : n;
    uint32_t *mv = p->moved_slots + s0, *pc = p->pt_changed + p0;
    uint8_t *pw = p->pt_what + p0;
    for (size_t s = s0; s < s1; ++s) {
        if (s >= n || s >= nold) {
            mv[changed++] = (uint32_t)s;
            if (s < n) {
                pw[np] = INSITU__PT_CENTRE | INSITU__PT_COLOUR;
                pc[np++] = (uint32_t)s;
            }
            continue;
        }
        const double *a = o->pos + 3 * s, *b = next->pos + 3 * s;
        bool moved = (a[0] != b[0]) | (a[1] != b[1]) | (a[2] != b[2]) | (o->radius[s] != next->radius[s]);
        mv[changed] = (uint32_t)s;   /* (kept only when moved: the count advances) */
        changed += moved;
        bool col = o->sigma[s] != next->sigma[s] || o->rgb[3 * s] != next->rgb[3 * s] ||
                   o->rgb[3 * s + 1] != next->rgb[3 * s + 1] || o->rgb[3 * s + 2] != next->rgb[3 * s + 2];
        if (moved || col) {
            pw[np] = (uint8_t)((moved ? INSITU__PT_CENTRE : 0) | (col ? INSITU__PT_COLOUR : 0));
            pc[np++] = (uint32_t)s;
        }
    }
    *np_out = np;
    *moved_out = changed;
}

/* (SLOTS above: the pieces) */
#define FIND_MIN 65536
#define FIND_PIECES 16
static _Atomic size_t find_min = FIND_MIN;

void insitu__points_set_find_min(size_t slots)
{
    find_min = slots ? slots : FIND_MIN;
}

typedef struct find_pass {
    insitu__points *p;
    const insitu__particle_set *next;
    size_t nmax;
    size_t np[FIND_PIECES], moved[FIND_PIECES];
} find_pass;

static void find_piece(void *ctx, size_t k)
{
    find_pass *fp = ctx;
    scan_changes(fp->p, fp->next, fp->nmax * k / FIND_PIECES, fp->nmax * (k + 1) / FIND_PIECES,
                 &fp->np[k], &fp->moved[k]);
}

/* The slots whose particle changed since p->slots (ascending): pt_changed (with pt_what) for
 * the point data, moved_slots (centre or radius changed, born or died) for the tree. */
bool insitu__points_find_changes(insitu__points *p, const insitu__particle_set *next, size_t *changed_out)
{
    size_t n = next->count, nold = p->slots.count, nmax = n > nold ? n : nold;
    if (!grow_u32(&p->pt_changed, &p->pt_changed_cap, n) ||
        !grow_u32(&p->moved_slots, &p->moved_cap, nmax))
        return false;
    if (n > p->pt_what_cap) {
        uint8_t *w = insitu__big_realloc(p->pt_what, n);
        if (!w)
            return false;
        p->pt_what = w;
        p->pt_what_cap = n;
    }
    int threads = p->tree ? insitu__octree_threads(p->tree) : 1;
    size_t np = 0, changed = 0;
    if (threads < 2 || nmax < find_min) {
        scan_changes(p, next, 0, nmax, &np, &changed);
    } else {
        find_pass fp = {p, next, nmax, {0}, {0}};
        insitu__run_pieces(threads, FIND_PIECES, find_piece, &fp);
        for (size_t k = 0; k < FIND_PIECES; ++k) {
            size_t s0 = nmax * k / FIND_PIECES, p0 = s0 < n ? s0 : n;
            if (p0 != np) {
                memmove(p->pt_changed + np, p->pt_changed + p0, fp.np[k] * sizeof *p->pt_changed);
                memmove(p->pt_what + np, p->pt_what + p0, fp.np[k]);
            }
            if (s0 != changed)
                memmove(p->moved_slots + changed, p->moved_slots + s0,
                        fp.moved[k] * sizeof *p->moved_slots);
            np += fp.np[k];
            changed += fp.moved[k];
        }
    }
    p->pt_changed_n = np;
    p->moved_n = changed;
    *changed_out = changed;
    return true;
}


bool insitu__points_grow_slots(insitu__points *p, size_t n)
{
    return grow_set(&p->slots, &p->slots_cap, &p->slot_src, &p->slot_id, n);
}

void insitu__points_copy_changed(insitu__points *p, const insitu__particle_set *in, size_t nold)
{
    insitu__particle_set *o = &p->slots;
    for (size_t i = 0; i < p->pt_changed_n; ++i) {
        size_t s = p->pt_changed[i];
        memcpy(o->pos + 3 * s, in->pos + 3 * s, 3 * sizeof(double));
        o->radius[s] = in->radius[s];
        o->sigma[s] = in->sigma[s];
        memcpy(o->rgb + 3 * s, in->rgb + 3 * s, 3 * sizeof(double));
        if (s >= nold) {
            p->slot_src[s] = (uint32_t)s;
            p->slot_id[s] = (int64_t)s;
        }
    }
    o->count = in->count;
    o->kappa = in->kappa;
}
