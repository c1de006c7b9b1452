/* sort.c -- integer sorts (sort.h): insertion sorts for short runs, LSD radix sorts that skip
 * the bytes every key shares. */
#include "sort.h"

#include <string.h>

void insitu__insertion_sort_u64(uint64_t *a, size_t n)
{
    for (size_t j = 1; j < n; ++j) {
        uint64_t v = a[j];
        size_t k = j;
        for (; k > 0 && a[k - 1] > v; --k)
            a[k] = a[k - 1];
        a[k] = v;
    }
}

void insitu__insertion_sort_u32(uint32_t *e, size_t n)
{
    for (size_t j = 1; j < n; ++j) {
        uint32_t v = e[j];
        size_t k = j;
        for (; k > 0 && e[k - 1] > v; --k)
            e[k] = e[k - 1];
        e[k] = v;
    }
}

/* Sorts n (index << 32 | list position) pairs by index (distinct): insertion sort for short runs,
 * else a radix sort on the index bytes that differ; tmp holds n pairs. */
void insitu__sort_pairs(uint64_t *a, uint64_t *tmp, size_t n)
{
    if (n <= 48) {
        insitu__insertion_sort_u64(a, n);
        return;
    }
    /* Only the bytes that differ somewhere get a histogram and a pass: counting a byte that
     * is the same everywhere (the top one, below 2^24 particles) is a chain of increments of
     * one counter, which was most of this sort's time. */
    uint32_t any = 0, all = ~0u;
    for (size_t j = 0; j < n; ++j) {
        uint32_t v = (uint32_t)(a[j] >> 32);
        any |= v;
        all &= v;
    }
    uint32_t differ = any ^ all;
    size_t hist[4][256];
    uint64_t *src = a, *dst = tmp;
    for (int d = 0; d < 4; ++d) {
        if (((differ >> (8 * d)) & 0xffu) == 0)
            continue;
        size_t *h = hist[d], sum = 0;
        memset(h, 0, sizeof hist[d]);
        for (size_t j = 0; j < n; ++j)
            h[(src[j] >> (32 + 8 * d)) & 0xffu]++;
        for (int k = 0; k < 256; ++k) {
            size_t c = h[k];
            h[k] = sum;
            sum += c;
        }
        for (size_t j = 0; j < n; ++j)
            dst[h[(src[j] >> (32 + 8 * d)) & 0xffu]++] = src[j];
        uint64_t *sw = src;
        src = dst;
        dst = sw;
    }
    if (src != a)
        memcpy(a, src, n * sizeof *a);
}

/* Sorts n uint32 ascending: insertion sort for short runs, else a radix sort on the bytes
 * that differ (as insitu__sort_pairs); tmp holds n. */
void insitu__sort_u32(uint32_t *a, uint32_t *tmp, size_t n)
{
    if (n <= 48) {
        insitu__insertion_sort_u32(a, n);
        return;
    }
    uint32_t any = 0, all = ~0u;
    for (size_t j = 0; j < n; ++j) {
        any |= a[j];
        all &= a[j];
    }
    uint32_t differ = any ^ all, *src = a, *dst = tmp;
    for (int d = 0; d < 4; ++d) {
        if (((differ >> (8 * d)) & 0xffu) == 0)
            continue;
        size_t h[256] = {0}, sum = 0;
        for (size_t j = 0; j < n; ++j)
            h[(src[j] >> (8 * d)) & 0xffu]++;
        for (int k = 0; k < 256; ++k) {
            size_t c = h[k];
            h[k] = sum;
            sum += c;
        }
        for (size_t j = 0; j < n; ++j)
            dst[h[(src[j] >> (8 * d)) & 0xffu]++] = src[j];
        uint32_t *sw = src;
        src = dst;
        dst = sw;
    }
    if (src != a)
        memcpy(a, src, n * sizeof *a);
}

/* LSD radix sort of 64-bit keys on their bits from `from` up (passes of 8 bits, leaving out the
 * passes where every key has the same byte; stable, so keys equal in those bits keep their
 * order); tmp holds n keys. */
void insitu__radix_sort_u64_from(uint64_t *a, uint64_t *tmp, size_t n, int from)
{
    if (n < 2)
        return;   /* (and a and tmp may be NULL: memcpy must not see them) */
    uint64_t all_or = 0, all_and = ~(uint64_t)0;
    for (size_t i = 0; i < n; ++i) {
        all_or |= a[i];
        all_and &= a[i];
    }
    uint64_t *src = a, *dst = tmp;
    for (int shift = from; shift < 64; shift += 8) {
        if ((((all_or ^ all_and) >> shift) & 0xffu) == 0)
            continue;
        size_t hist[256] = {0};
        for (size_t i = 0; i < n; ++i)
            hist[(src[i] >> shift) & 0xffu]++;
        size_t sum = 0;
        for (int b = 0; b < 256; ++b) {
            size_t c = hist[b];
            hist[b] = sum;
            sum += c;
        }
        for (size_t i = 0; i < n; ++i)
            dst[hist[(src[i] >> shift) & 0xffu]++] = src[i];
        uint64_t *sw = src;
        src = dst;
        dst = sw;
    }
    if (src != a)
        memcpy(a, src, n * sizeof *a);
}

void insitu__radix_sort_u64(uint64_t *a, uint64_t *tmp, size_t n)
{
    insitu__radix_sort_u64_from(a, tmp, n, 0);
}
