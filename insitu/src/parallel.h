/* parallel.h -- threads for pieces of work (parallel.c). Never installed. */
#ifndef INSITU_PARALLEL_H
#define INSITU_PARALLEL_H

#include <stddef.h>

/* The most threads one call runs on. */
#define INSITU__MAX_THREADS 64

/* Runs fn(ctx, id) for id = 0 .. k-1 at once, 0 on the calling thread, with every signal
 * blocked in the others, and returns k when all have returned: want (at most 64), or fewer
 * when a thread could not be started, so fn must take its work in pieces from a shared
 * counter. */
typedef void (*insitu__par_fn)(void *ctx, int id);
int insitu__run_parallel(int want, insitu__par_fn fn, void *ctx);
/* fn(ctx, k) for the pieces k = 0 .. count-1, each once, on up to `threads` threads
 * (insitu__run_parallel; whichever asks next takes the next piece). */
typedef void (*insitu__piece_fn)(void *ctx, size_t k);
void insitu__run_pieces(int threads, size_t count, insitu__piece_fn fn, void *ctx);
/* The CPUs in the calling thread's affinity mask (sched_getaffinity), at most 8; 1 where
 * that cannot be found. */
int insitu__octree_auto_threads(void);

/* Tests (insitu__octree_set_thread_limit, testing.h): later insitu__run_parallel calls start
 * at most k threads of their own (k >= 0), as if pthread_create failed for the rest;
 * process-wide. */
void insitu__set_thread_start_limit(int k);

#endif /* INSITU_PARALLEL_H */
