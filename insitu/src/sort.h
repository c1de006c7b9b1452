/* sort.h -- integer sorts (sort.c). Never installed. */
#ifndef INSITU_SORT_H
#define INSITU_SORT_H

#include <stddef.h>
#include <stdint.h>

/* Insertion sorts, ascending: for short runs. */
void insitu__insertion_sort_u64(uint64_t *a, size_t n);
void insitu__insertion_sort_u32(uint32_t *e, size_t n);
/* Sorts n (key << 32 | payload) words by their distinct keys (the high halves): insertion
 * sort for short runs, else a radix sort on the key bytes that differ; tmp holds n. */
void insitu__sort_pairs(uint64_t *a, uint64_t *tmp, size_t n);
/* Sorts n uint32 ascending: insertion sort for short runs, else a radix sort on the bytes
 * that differ; tmp holds n. */
void insitu__sort_u32(uint32_t *a, uint32_t *tmp, size_t n);
/* LSD radix sort of 64-bit keys on their bits from `from` up, stable (keys equal in those
 * bits keep their order); tmp holds n keys. */
void insitu__radix_sort_u64_from(uint64_t *a, uint64_t *tmp, size_t n, int from);
void insitu__radix_sort_u64(uint64_t *a, uint64_t *tmp, size_t n);

#endif /* INSITU_SORT_H */
