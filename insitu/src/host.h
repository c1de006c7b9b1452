/* host.h -- what the host process allows: the memory a frame may still take (host.c).
 * Never installed. */
#ifndef INSITU_HOST_H
#define INSITU_HOST_H

#include "util.h"

typedef struct insitu__memory_budget {
    bool known;                /* false: no limit found (bytes is 0) */
    uint64_t bytes;            /* the tightest of the limits below, less what is in use */
    char source[512];          /* which limit, e.g. "cgroup v2 /sys/fs/cgroup/job: memory.max ..." */
} insitu__memory_budget;

/* The host memory this process may still allocate before something kills it or malloc
 * fails: the tightest of its cgroup's (v2 memory.max at every level up, v1
 * memory.limit_in_bytes) less the memory in use there (without the reclaimable inactive file
 * cache), /proc/meminfo's MemAvailable, and RLIMIT_AS less the address space mapped. A test
 * hook (testing.h) replaces all of them. Reads a few small files (tens of microseconds). */
void insitu__memory_budget_get(insitu__memory_budget *b);

#endif /* INSITU_HOST_H */
