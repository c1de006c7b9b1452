/* parallel.c -- threads for pieces of work (parallel.h): the octree's build and update, the
 * renderer's scans. */
#define _DEFAULT_SOURCE 1      /* pthread_sigmask */
#define _GNU_SOURCE 1          /* sched_getaffinity, CPU_COUNT */
#include "parallel.h"

#include <pthread.h>
#include <sched.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdbool.h>

#define AUTO_THREADS_CAP 8     /* `auto`: the CPUs the process may run on, at most this */

/* Tests: at most this many threads are started by a call (the rest "fail to start"). */
static _Atomic int thread_start_limit = INSITU__MAX_THREADS;

void insitu__set_thread_start_limit(int k)
{
    thread_start_limit = k;
}

int insitu__octree_auto_threads(void)
{
#if defined(__linux__) && defined(CPU_COUNT)
    cpu_set_t set;
    if (sched_getaffinity(0, sizeof set, &set) == 0) {
        int c = CPU_COUNT(&set);
        return c < 1 ? 1 : c > AUTO_THREADS_CAP ? AUTO_THREADS_CAP : c;
    }
#endif
    return 1;
}

typedef void (*par_fn)(void *ctx, int id);
typedef struct par_arg {
    par_fn fn;
    void *ctx;
    int id;
} par_arg;

static void *par_main(void *p)
{
    par_arg *a = p;
    a->fn(a->ctx, a->id);
    return NULL;
}

/* Runs fn(ctx, id) for id = 0 .. k-1 at once, 0 on the calling thread, and returns k when
 * all have returned: want, or fewer when a thread could not be started (fn takes its work in
 * pieces from a shared counter, so any k does all of it). The threads block every signal:
 * the simulation's handlers run on its own threads. None outlives the call. */
static int run_parallel(int want, par_fn fn, void *ctx)
{
    pthread_t th[INSITU__MAX_THREADS];
    par_arg args[INSITU__MAX_THREADS];
    int started = 0, limit = thread_start_limit;
    if (want > INSITU__MAX_THREADS)
        want = INSITU__MAX_THREADS;
    if (want > 1) {
        sigset_t all, old;
        sigfillset(&all);
        bool masked = pthread_sigmask(SIG_SETMASK, &all, &old) == 0;
        for (int i = 1; i < want && started < limit; ++i) {
            args[i] = (par_arg){fn, ctx, i};
            if (pthread_create(&th[i], NULL, par_main, &args[i]) != 0)
                break;
            started++;
        }
        if (masked)
            pthread_sigmask(SIG_SETMASK, &old, NULL);
    }
    fn(ctx, 0);
    for (int i = 1; i <= started; ++i)
        pthread_join(th[i], NULL);
    return started + 1;
}

int insitu__run_parallel(int want, insitu__par_fn fn, void *ctx)
{
    return run_parallel(want, fn, ctx);
}

/* fn(ctx, k) for the pieces k = 0 .. count-1, each taken once, by whichever of `threads`
 * threads (run_parallel) asks for it next. */
typedef void (*piece_fn)(void *ctx, size_t k);
typedef struct pieces_pass {
    piece_fn fn;
    void *ctx;
    size_t count;
    _Atomic size_t next;
} pieces_pass;

static void pieces_worker(void *ctx, int id)
{
    (void)id;
    pieces_pass *pp = ctx;
    for (size_t k; (k = atomic_fetch_add(&pp->next, 1)) < pp->count;)
        pp->fn(pp->ctx, k);
}

static void run_pieces(int threads, size_t count, piece_fn fn, void *ctx)
{
    pieces_pass pp = {fn, ctx, count, 0};
    run_parallel(threads, pieces_worker, &pp);
}

void insitu__run_pieces(int threads, size_t count, insitu__piece_fn fn, void *ctx)
{
    run_pieces(threads, count, fn, ctx);
}
