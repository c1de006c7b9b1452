/* octree/update_ranges.c -- the last step of an update: the node slots and entry words it
 * wrote, as the delta's sorted and merged word ranges (what the renderer uploads).
 *
 * RANGE RUNS. The threaded list edits note their ranges in runs already in order: each worker
 * takes its leaves in the order of their lists, in pieces taken in order, and a leaf's edits go
 * up its list (edit_dense). So an update's entry ranges are a few long ascending runs (one a
 * worker) and a few hundred short ones (lists split or merged after), which merge in fewer
 * steps than a radix sort of them all takes (docs/octree_notes.md). sort_runs sorts the short
 * runs' ranges (qsort), then merges them with the long ones, pairs at a time, by their first
 * word (the order of ranges with the same first word is of no matter to coalesce). False, for
 * the radix sort, when there are more than RUNS_MERGE long runs, the short ones hold more than
 * an eighth of the ranges, or no memory. */
#include "octree/octree_int.h"

static int cmp_range(const void *a, const void *b)
{
    const insitu__word_range *x = a, *y = b;
    return x->first < y->first ? -1 : x->first > y->first;
}

/* Sorts ranges by first word with a radix sort on (first << 32 | index) (qsort's calls were
 * most of insitu__octree_finish_delta: thousands of ranges a step); false when the keys do not
 * fit or out of memory (then the caller uses qsort). */
static bool radix_sort_ranges(insitu__word_range *r, size_t n, u64vec *keys)
{
    if (n >= ((size_t)1 << 32))
        return false;
    /* keys: 2n keys (and the sort's other half), then a copy of the n ranges */
    size_t words = 2 * n + (n * sizeof *r + sizeof(uint64_t) - 1) / sizeof(uint64_t);
    if (!grow((void **)&keys->v, &keys->cap, words, sizeof *keys->v))
        return false;
    uint64_t *k = keys->v;
    insitu__word_range *c = (insitu__word_range *)(void *)(keys->v + 2 * n);
    bool ok = true;
    for (size_t i = 0; ok && i < n; ++i) {
        if (r[i].first >= ((size_t)1 << 32))
            ok = false;
        else
            k[i] = (uint64_t)r[i].first << 32 | i;
    }
    if (ok) {
        /* by the first word only: the sort is stable, and the index (low half) rides along */
        insitu__radix_sort_u64_from(k, k + n, n, 32);
        memcpy(c, r, n * sizeof *c);
        for (size_t i = 0; i < n; ++i)
            r[i] = c[k[i] & 0xffffffffu];
    }
    return ok;
}

#define RUNS_MERGE 16
#define RUN_LONG 256

/* The end of the ascending run of r[0 .. n) that starts at i. */
static size_t run_end(const insitu__word_range *r, size_t i, size_t n)
{
    for (++i; i < n && r[i].first >= r[i - 1].first; ++i) {
    }
    return i;
}

static bool sort_runs(insitu__word_range *r, size_t n, u64vec *keys)
{
    size_t start[RUNS_MERGE + 2], runs = 0, shorts = 0;
    for (size_t b = 0, i; b < n; b = i) {   /* the runs: long ones counted, short summed */
        i = run_end(r, b, n);
        if (i - b >= RUN_LONG) {
            if (runs == RUNS_MERGE)
                return false;
            runs++;
        } else {
            shorts += i - b;
        }
    }
    if (runs == 1 && shorts == 0)
        return true;
    if (shorts > n / 8)
        return false;
    size_t words = (2 * n * sizeof *r + sizeof(uint64_t) - 1) / sizeof(uint64_t);
    if (!grow((void **)&keys->v, &keys->cap, words, sizeof *keys->v))
        return false;
    /* the long runs to the front of buf, in order, the short ones' ranges after them */
    insitu__word_range *buf = (insitu__word_range *)(void *)keys->v, *other = buf + n;
    size_t at = 0, sh = n - shorts, k = 0;
    for (size_t b = 0, i; b < n; b = i) {
        i = run_end(r, b, n);
        if (i - b >= RUN_LONG) {
            start[k++] = at;
            memcpy(buf + at, r + b, (i - b) * sizeof *r);
            at += i - b;
        } else {
            memcpy(buf + sh, r + b, (i - b) * sizeof *r);
            sh += i - b;
        }
    }
    if (shorts) {
        qsort(buf + at, shorts, sizeof *buf, cmp_range);
        start[k++] = at;
    }
    start[k] = n;
    runs = k;
    insitu__word_range *src = buf, *dst = other;
    while (runs > 1) {   /* pairs of runs merged, src to dst, until one is left */
        size_t out = 0;
        for (size_t q = 0; q < runs; q += 2) {
            size_t a = start[q], ae = start[q + 1], b = ae, be = q + 1 < runs ? start[q + 2] : ae;
            size_t o = a;
            while (a < ae && b < be)
                dst[o++] = src[b].first < src[a].first ? src[b++] : src[a++];
            while (a < ae)
                dst[o++] = src[a++];
            while (b < be)
                dst[o++] = src[b++];
            start[out++] = start[q];
        }
        start[out] = n;
        runs = out;
        insitu__word_range *x = src;
        src = dst;
        dst = x;
    }
    memcpy(r, src, n * sizeof *r);
    return true;
}

static size_t coalesce(insitu__word_range *r, size_t n, size_t gap, u64vec *keys)
{
    if (n == 0)
        return 0;
    if (n > 64 && (sort_runs(r, n, keys) || radix_sort_ranges(r, n, keys))) {
        /* sorted */
    } else if (n > 1) {
        qsort(r, n, sizeof *r, cmp_range);
    }
    size_t o = 0;
    for (size_t i = 1; i < n; ++i) {
        size_t end = r[o].first + r[o].count;
        if (r[i].first <= end + gap) {
            size_t e2 = r[i].first + r[i].count;
            if (e2 > end)
                r[o].count = e2 - r[o].first;
        } else {
            r[++o] = r[i];
        }
    }
    return o + 1;
}

/* Words: a gap this small between two changed ranges is uploaded rather than split in two
 * (each range is a flush of a mapped span, gl/particle_upload.c's upload_ranges). */
#define NODE_RANGE_GAP 4
#define ENTRY_RANGE_GAP 4

insitu_result insitu__octree_finish_delta(insitu__octree *t, insitu__octree_delta *delta,
                                          insitu__msg *m)
{
    size_t node_words = 2 * (t->node_count - 1);
    size_t nn = t->dirty_nodes.n, ne = t->erange_count;
    if (!grow((void **)&t->ranges, &t->range_cap, nn + ne + 2, sizeof *t->ranges))
        t->dirty_failed = true;
    for (size_t i = 0; i < nn; ++i)
        t->nodes[t->dirty_nodes.v[i]].flags &= (uint8_t)~NODE_DIRTY;
    size_t rn = 0, re = 0;
    if (t->dirty_failed) {
        if (!t->ranges && !grow((void **)&t->ranges, &t->range_cap, 2, sizeof *t->ranges))
            return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "octree update: out of memory");
        t->ranges[0] = (insitu__word_range){0, node_words};
        t->ranges[1] = (insitu__word_range){0, t->entry_count};
        rn = re = 1;
    } else {
        for (size_t i = 0; i < nn; ++i) {
            uint32_t node = t->dirty_nodes.v[i];
            if (node == 0)
                continue;   /* the root has no slot */
            t->ranges[rn++] = (insitu__word_range){2 * ((size_t)node - 1), 2};
        }
        rn = coalesce(t->ranges, rn, NODE_RANGE_GAP, &t->sc.keys);
        if (ne > 0)   /* eranges may be NULL when empty */
            memcpy(t->ranges + rn, t->eranges, ne * sizeof *t->eranges);
        re = coalesce(t->ranges + rn, ne, ENTRY_RANGE_GAP, &t->sc.keys);
    }
    t->dirty_nodes.n = 0;
    t->erange_count = 0;
    delta->node_words = node_words;
    delta->entry_words = t->entry_count;
    delta->node_ranges = t->ranges;
    delta->node_range_count = rn;
    delta->entry_ranges = t->ranges + rn;
    delta->entry_range_count = re;
    return INSITU_OK;
}
