/* memory.c -- large allocations on huge pages (memory.h).
 *
 * The octree build's large buffers (the particles in build order, the lists, the entries) are
 * written once, front to back, right after they are allocated; at 4 KiB pages the page
 * faults of those first touches were a large part of the build (a fault costs microseconds
 * in a VM; docs/octree_notes.md). On Linux a buffer of 2 MiB and more is aligned to 2 MiB and asked for transparent huge
 * pages (the "madvise" mode most distributions ship), one fault per 2 MiB. free() frees it. */
#define _DEFAULT_SOURCE 1      /* posix_memalign, madvise (MADV_HUGEPAGE) */
#include "memory.h"

#include <stdint.h>
#include <stdlib.h>
#if defined(__linux__)
#include <sys/mman.h>
#endif

#define BIG_ALLOC ((size_t)2 << 20)
static void *big_malloc(size_t bytes)
{
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    if (bytes >= BIG_ALLOC) {
        void *p = NULL;
        if (posix_memalign(&p, BIG_ALLOC, bytes) != 0)
            return NULL;
        (void)madvise(p, bytes & ~(BIG_ALLOC - 1), MADV_HUGEPAGE);  /* a hint: errors harmless */
        return p;
    }
#endif
    return malloc(bytes ? bytes : 1);
}

void *insitu__big_malloc(size_t bytes)
{
    return big_malloc(bytes);
}

void *insitu__big_realloc(void *p, size_t bytes)
{
    if (!p)
        return big_malloc(bytes);
    void *q = realloc(p, bytes ? bytes : 1);
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    /* a block realloc moved out of the heap into a mapping of its own has no advice: its
     * whole 2 MiB pieces get it now, for the pages not written yet */
    if (q && bytes >= 2 * BIG_ALLOC) {
        uintptr_t a = ((uintptr_t)q + BIG_ALLOC - 1) & ~(uintptr_t)(BIG_ALLOC - 1);
        uintptr_t b = ((uintptr_t)q + bytes) & ~(uintptr_t)(BIG_ALLOC - 1);
        if (b > a)
            (void)madvise((void *)a, b - a, MADV_HUGEPAGE);   /* a hint: errors harmless */
    }
#endif
    return q;
}
