/* memory.h -- large allocations on huge pages (memory.c). Never installed. */
#ifndef INSITU_MEMORY_H
#define INSITU_MEMORY_H

#include <stddef.h>

/* Memory for large arrays written soon after (memory.c says why): from 2 MiB on, aligned
 * to 2 MiB and asked for transparent huge pages (one page fault per 2 MiB instead of 512).
 * insitu__big_realloc grows such a block (or any malloc'd one; NULL: a new one). free() frees
 * them. */
void *insitu__big_malloc(size_t bytes);
void *insitu__big_realloc(void *p, size_t bytes);

#endif /* INSITU_MEMORY_H */
