/* parallel.h -- threads for pieces of work (parallel.c). Never installed. */
#ifndef INSITU_PARALLEL_H
#define INSITU_PARALLEL_H

#include <stddef.h>

/* Runs fn(ctx, id) for id = 0 .. k-1 at once, 0 on the calling thread, with every signal
 * blocked in the others, and returns k when all have returned: want (at most 64), or fewer
 * when a thread could not be started, so fn must take its work in pieces from a shared
 * counter (octree.c's run_parallel). */
typedef void (*insitu__par_fn)(void *ctx, int id);
int insitu__run_parallel(int want, insitu__par_fn fn, void *ctx);
/* fn(ctx, k) for the pieces k = 0 .. count-1, each once, on up to `threads` threads
 * (insitu__run_parallel; whichever asks next takes the next piece). */
typedef void (*insitu__piece_fn)(void *ctx, size_t k);
void insitu__run_pieces(int threads, size_t count, insitu__piece_fn fn, void *ctx);
/* The CPUs in the calling thread's affinity mask (sched_getaffinity), at most 8; 1 where
 * that cannot be found. */
int insitu__octree_auto_threads(void);

#endif /* INSITU_PARALLEL_H */
