/* points/coincidence.c -- COINCIDENCE, STEP TO STEP.
 *
 * Particles at exactly the same place with exactly the same radius are one kernel with the
 * summed extinction and the extinction-weighted colour: exact for this model (the kernels
 * add), and it keeps a pile of coincident particles from becoming a leaf that no ray can
 * afford to walk (merge_coincident).
 *
 * Matched by index, a step can only make two particles coincide through a particle whose
 * centre or radius changed (the others did not coincide last step). So the table
 * merge_coincident made for the slots is kept (coin_valid) and brought to the new step by
 * taking out the changed slots (their old keys, from prev; backward-shift deletion, so no
 * tombstones) and putting them back with their new keys (from next): a collision there is a
 * coincidence. insitu__points_coin_update returns false when the table cannot answer (grown
 * past half full, or a key missing, which cannot happen); the caller then runs
 * merge_coincident. */
#include "points/points.h"
#include "memory.h"

#include <stdlib.h>
#include <string.h>

static uint64_t hash_particle(const double *p, double r)
{
    uint64_t h = 1469598103934665603ull, w[4];
    memcpy(&w[0], &p[0], 8); memcpy(&w[1], &p[1], 8); memcpy(&w[2], &p[2], 8); memcpy(&w[3], &r, 8);
    for (int i = 0; i < 4; ++i) {
        h ^= w[i];
        h *= 1099511628211ull;
        h ^= h >> 29;
    }
    return h;
}

#define COIN_EMPTY UINT32_MAX
/* A table entry: the particle's index, and above it the low 32 bits of its hash_particle, so
 * that a probe compares hashes before it reads a particle's centre (a cache miss each at
 * 1,000,000 particles) and a deletion finds an entry's home without hashing its centre. */
static inline uint64_t coin_entry(uint32_t i, uint64_t hash)
{
    return (uint64_t)(uint32_t)hash << 32 | i;
}

static inline uint32_t coin_index(uint64_t e)
{
    return (uint32_t)e;
}

/* An entry's home slot: from its stored hash bits when the table has at most 2^32 slots. */
static inline size_t coin_home(uint64_t e, size_t mask, const insitu__particle_set *ps)
{
    if ((uint64_t)mask <= UINT32_MAX)
        return (size_t)(e >> 32) & mask;
    uint32_t i = coin_index(e);
    return (size_t)hash_particle(&ps->pos[3 * (size_t)i], ps->radius[i]) & mask;
}

/* keep (may be NULL): *keep takes the table (cap entries: coin_entry, or COIN_EMPTY as the
 * index; linear probing from hash_particle), for coin_update when nothing was merged (the
 * caller knows: *merged). A table already there of the size needed is written over: at
 * 1,000,000 particles a new one was 16 MB of fresh pages a rebuild, 4,000 page faults (a tenth
 * of the merge's time or more in a VM). rep, each particle's kernel, is made at the first
 * coincidence (the particles before it are kernels 0, 1, ...): most steps have none. */
insitu_result insitu__points_merge_coincident(const insitu__particle_set *ps, insitu__particle_set *out,
                                              bool *merged, uint64_t **keep, size_t *keep_cap,
                                              insitu__msg *m)
{
    *merged = false;
    memset(out, 0, sizeof *out);
    size_t n = ps->count, cap = 16;
    while (cap < 2 * n)
        cap *= 2;
    uint64_t *table = NULL;
    if (keep && *keep && *keep_cap == cap) {
        table = *keep;
        *keep = NULL;
        *keep_cap = 0;
    } else if (!(table = insitu__big_malloc(cap * sizeof *table))) {
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory merging particles");
    }
    size_t *rep = NULL;
    memset(table, 0xff, cap * sizeof *table);   /* COIN_EMPTY indices */
    size_t unique = 0;
    /* The probes miss the cache (the table is 16 to 32 bytes a particle): each slot is asked
     * for AHEAD particles before it is read. */
    enum { AHEAD = 16 };
    uint64_t ring[AHEAD];
    for (size_t i = 0; i < n && i < AHEAD; ++i) {
        ring[i] = hash_particle(&ps->pos[3 * i], ps->radius[i]);
        __builtin_prefetch(&table[ring[i] & (cap - 1)]);
    }
    for (size_t i = 0; i < n; ++i) {
        const double *p = &ps->pos[3 * i];
        uint64_t hash = ring[i % AHEAD];
        size_t h = (size_t)hash & (cap - 1);
        if (i + AHEAD < n) {
            uint64_t a = hash_particle(&ps->pos[3 * (i + AHEAD)], ps->radius[i + AHEAD]);
            ring[i % AHEAD] = a;
            __builtin_prefetch(&table[a & (cap - 1)]);
        }
        for (;;) {
            uint64_t e = table[h];
            uint32_t j = coin_index(e);
            if (j == COIN_EMPTY) {
                table[h] = coin_entry((uint32_t)i, hash);
                if (rep)
                    rep[i] = unique;
                unique++;
                break;
            }
            const double *q = &ps->pos[3 * j];
            if ((uint32_t)(e >> 32) == (uint32_t)hash && q[0] == p[0] && q[1] == p[1] &&
                q[2] == p[2] && ps->radius[j] == ps->radius[i]) {
                if (!rep) {
                    if (!(rep = malloc(n * sizeof *rep))) {
                        free(table);
                        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                                            "out of memory merging particles");
                    }
                    for (size_t k = 0; k < i; ++k)
                        rep[k] = k;
                }
                rep[i] = rep[j];
                break;
            }
            h = (h + 1) & (cap - 1);
        }
    }
    if (keep) {
        free(*keep);
        *keep = table;
        *keep_cap = cap;
    } else {
        free(table);
    }
    if (unique == n) {
        free(rep);
        return INSITU_OK;
    }
    out->count = unique;
    out->kappa = ps->kappa;
    out->pos = calloc(3 * unique, sizeof(double));
    out->radius = calloc(unique, sizeof(double));
    out->sigma = calloc(unique, sizeof(double));
    out->rgb = calloc(3 * unique, sizeof(double));
    if (!out->pos || !out->radius || !out->sigma || !out->rgb) {
        free(rep);
        free(out->pos); free(out->radius); free(out->sigma); free(out->rgb);
        memset(out, 0, sizeof *out);
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory merging particles");
    }
    for (size_t i = 0; i < n; ++i) {
        size_t k = rep[i];
        memcpy(&out->pos[3 * k], &ps->pos[3 * i], 3 * sizeof(double));
        out->radius[k] = ps->radius[i];
        out->sigma[k] += ps->sigma[i];
        for (int a = 0; a < 3; ++a)
            out->rgb[3 * k + a] += ps->sigma[i] * ps->rgb[3 * i + a];
    }
    for (size_t k = 0; k < unique; ++k)
        for (int a = 0; a < 3; ++a)
            out->rgb[3 * k + a] = out->sigma[k] > 0 ? out->rgb[3 * k + a] / out->sigma[k] : 0.0;
    free(rep);
    *merged = true;
    return INSITU_OK;
}
static bool coin_find(const uint64_t *tab, size_t mask, const insitu__particle_set *ps, uint32_t s,
                      size_t *at)
{
    size_t h = (size_t)hash_particle(&ps->pos[3 * (size_t)s], ps->radius[s]) & mask;
    for (size_t probes = 0; probes <= mask; ++probes) {
        uint32_t j = coin_index(tab[h]);
        if (j == s) {
            *at = h;
            return true;
        }
        if (j == COIN_EMPTY)
            return false;
        h = (h + 1) & mask;
    }
    return false;
}

/* The changed slots are scattered, and so are their particles and their table entries (at
 * 1,000,000 particles a miss each): in coin_update's passes over them, a slot's particle
 * (in ps) is asked for COIN_AHEAD slots before it is hashed, its entry COIN_AHEAD / 2 before
 * it is probed. */
#define COIN_AHEAD 16

static inline void coin_prefetch(const uint64_t *tab, size_t mask, const insitu__particle_set *ps,
                                 const uint32_t *changed, size_t nchanged, size_t i)
{
    if (i + COIN_AHEAD < nchanged && changed[i + COIN_AHEAD] < ps->count) {
        __builtin_prefetch(&ps->pos[3 * (size_t)changed[i + COIN_AHEAD]]);
        __builtin_prefetch(&ps->radius[changed[i + COIN_AHEAD]]);
    }
    if (i + COIN_AHEAD / 2 < nchanged && changed[i + COIN_AHEAD / 2] < ps->count) {
        size_t a = changed[i + COIN_AHEAD / 2];
        __builtin_prefetch(&tab[(size_t)hash_particle(&ps->pos[3 * a], ps->radius[a]) & mask]);
    }
}

bool insitu__points_coin_update(insitu__points *pts, const insitu__particle_set *prev,
                                const insitu__particle_set *next, const uint32_t *changed,
                                size_t nchanged, bool *coincident)
{
    *coincident = false;
    uint64_t *tab = pts->coin_table;
    size_t mask = pts->coin_cap - 1;
    if (!tab || 2 * next->count > pts->coin_cap)
        return false;
    for (size_t i = 0; i < nchanged; ++i) {
        uint32_t s = changed[i];
        coin_prefetch(tab, mask, prev, changed, nchanged, i);
        if (s >= prev->count)
            continue;   /* born */
        size_t h;
        if (!coin_find(tab, mask, prev, s, &h))
            return false;
        size_t j = h;
        for (;;) {   /* backward shift: entries after h whose home is not in (h, j] move up */
            j = (j + 1) & mask;
            uint64_t e = tab[j];
            if (coin_index(e) == COIN_EMPTY)
                break;
            size_t k = coin_home(e, mask, prev);
            bool stays = h <= j ? (h < k && k <= j) : (h < k || k <= j);
            if (!stays) {
                tab[h] = e;
                h = j;
            }
        }
        tab[h] = UINT64_MAX;   /* COIN_EMPTY */
    }
    for (size_t i = 0; i < nchanged; ++i) {
        uint32_t s = changed[i];
        coin_prefetch(tab, mask, next, changed, nchanged, i);
        if (s >= next->count)
            continue;   /* died */
        const double *p = &next->pos[3 * (size_t)s];
        double rad = next->radius[s];
        uint64_t hash = hash_particle(p, rad);
        size_t h = (size_t)hash & mask;
        for (;;) {
            uint64_t e = tab[h];
            uint32_t j = coin_index(e);
            if (j == COIN_EMPTY) {
                tab[h] = coin_entry(s, hash);
                break;
            }
            const double *q = &next->pos[3 * (size_t)j];
            if ((uint32_t)(e >> 32) == (uint32_t)hash && q[0] == p[0] && q[1] == p[1] &&
                q[2] == p[2] && next->radius[j] == rad) {
                *coincident = true;
                return true;
            }
            h = (h + 1) & mask;
        }
    }
    return true;
}
