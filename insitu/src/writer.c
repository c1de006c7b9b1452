/* writer.c -- [output] write = background (writer.h): one thread per context takes the frames
 * its steps hand over, oldest first, and writes each with insitu__exr_write (temporary file,
 * then rename, SIGXFSZ blocked: the thread blocks every signal anyway). It never calls the
 * user's log callback (which belongs to the thread that calls into the context): failures
 * wait on the writer until the context's next call collects them. */
#define _GNU_SOURCE 1          /* pthread_setname_np */
#include "writer.h"

#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef struct job_node {
    insitu__write_job job;
    struct job_node *next;
} job_node;

struct insitu__writer {
    pthread_t thread;
    pthread_mutex_t lock;
    pthread_cond_t changed;    /* a job queued, a job done, or stop */
    job_node *head, *tail;
    int held, queue;           /* frames queued or being written; the most allowed */
    uint64_t held_bytes;
    bool stop;
    int failed;
    insitu_result first_result;
    insitu__msg first, last;
    double ms;
    long frames;
};

static _Atomic int delay_ms;

void insitu__writer_set_delay_ms(int ms)
{
    delay_ms = ms;
}

static void write_one(insitu__writer *w, insitu__write_job *j)
{
    int d = delay_ms;
    if (d > 0) {
        struct timespec ts = {d / 1000, (long)(d % 1000) * 1000000L};
        while (nanosleep(&ts, &ts) != 0)
            ;
    }
    insitu__msg m = {{0}};
    insitu__locale_saved ls;
    insitu__locale_begin(&ls);
    double t0 = insitu__now_ms();
    insitu_result r = insitu__exr_write(j->path, &j->img, &m);
    double t = insitu__now_ms() - t0;
    insitu__locale_end(&ls);
    pthread_mutex_lock(&w->lock);
    w->ms += t;
    w->frames++;
    if (r != INSITU_OK) {
        insitu__msg *dst = w->failed == 0 ? &w->first : &w->last;
        snprintf(dst->text, sizeof dst->text, "step %lld, camera %s: background write failed: %.1900s",
                 (long long)j->step, j->camera, m.text);
        if (w->failed == 0)
            w->first_result = r;
        w->failed++;
    }
    pthread_mutex_unlock(&w->lock);
}

static void *writer_main(void *p)
{
    insitu__writer *w = p;
    pthread_mutex_lock(&w->lock);
    for (;;) {
        while (!w->head && !w->stop)
            pthread_cond_wait(&w->changed, &w->lock);
        job_node *n = w->head;
        if (!n)
            break; /* stop, and nothing left: the queue is finished */
        pthread_mutex_unlock(&w->lock);
        write_one(w, &n->job);
        free(n->job.pixels);
        pthread_mutex_lock(&w->lock);
        w->head = n->next;
        if (!w->head)
            w->tail = NULL;
        w->held--;
        w->held_bytes -= n->job.bytes;
        free(n);
        pthread_cond_broadcast(&w->changed);
    }
    pthread_mutex_unlock(&w->lock);
    return NULL;
}

insitu_result insitu__writer_start(int queue, insitu__writer **out, insitu__msg *m)
{
    *out = NULL;
    insitu__writer *w = calloc(1, sizeof *w);
    if (!w)
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "[output] write = background: out of memory");
    w->queue = queue < 1 ? 1 : queue;
    if (pthread_mutex_init(&w->lock, NULL) != 0) {
        free(w);
        return insitu__fail(m, INSITU_ERR_INTERNAL, "[output] write = background: cannot make a mutex");
    }
    if (pthread_cond_init(&w->changed, NULL) != 0) {
        pthread_mutex_destroy(&w->lock);
        free(w);
        return insitu__fail(m, INSITU_ERR_INTERNAL, "[output] write = background: cannot make a condition variable");
    }
    /* The simulation's signal handlers must never run on our thread: it starts with every
     * signal blocked (as parallel.c's threads do) and keeps them blocked. */
    sigset_t all, old;
    sigfillset(&all);
    bool masked = pthread_sigmask(SIG_SETMASK, &all, &old) == 0;
    int e = pthread_create(&w->thread, NULL, writer_main, w);
    if (masked)
        pthread_sigmask(SIG_SETMASK, &old, NULL);
    if (e != 0) {
        pthread_cond_destroy(&w->changed);
        pthread_mutex_destroy(&w->lock);
        free(w);
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY,
                            "[output] write = background: cannot start the writer thread: %s", strerror(e));
    }
    pthread_setname_np(w->thread, "insitu-writer");
    *out = w;
    return INSITU_OK;
}

insitu_result insitu__writer_submit(insitu__writer *w, const insitu__write_job *job, double *waited_ms,
                                    insitu__msg *m)
{
    *waited_ms = 0;
    job_node *n = malloc(sizeof *n);
    if (!n) {
        free(job->pixels);
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory queueing the frame for the background writer");
    }
    n->job = *job;
    n->next = NULL;
    pthread_mutex_lock(&w->lock);
    if (w->held >= w->queue) {
        double t0 = insitu__now_ms();
        while (w->held >= w->queue)
            pthread_cond_wait(&w->changed, &w->lock);
        *waited_ms = insitu__now_ms() - t0;
    }
    if (w->tail)
        w->tail->next = n;
    else
        w->head = n;
    w->tail = n;
    w->held++;
    w->held_bytes += job->bytes;
    pthread_cond_broadcast(&w->changed);
    pthread_mutex_unlock(&w->lock);
    return INSITU_OK;
}

int insitu__writer_take_errors(insitu__writer *w, insitu_result *first, insitu__msg *first_msg,
                               insitu__msg *last_msg)
{
    pthread_mutex_lock(&w->lock);
    int n = w->failed;
    if (n) {
        *first = w->first_result;
        *first_msg = w->first;
        if (last_msg)
            *last_msg = w->last;
        w->failed = 0;
    }
    pthread_mutex_unlock(&w->lock);
    return n;
}

uint64_t insitu__writer_held_bytes(insitu__writer *w)
{
    pthread_mutex_lock(&w->lock);
    uint64_t b = w->held_bytes;
    pthread_mutex_unlock(&w->lock);
    return b;
}

void insitu__writer_drain(insitu__writer *w)
{
    pthread_mutex_lock(&w->lock);
    while (w->held > 0)
        pthread_cond_wait(&w->changed, &w->lock);
    pthread_mutex_unlock(&w->lock);
}

void insitu__writer_totals(insitu__writer *w, double *ms, long *frames)
{
    pthread_mutex_lock(&w->lock);
    *ms = w->ms;
    *frames = w->frames;
    pthread_mutex_unlock(&w->lock);
}

void insitu__writer_finish(insitu__writer **pw)
{
    insitu__writer *w = *pw;
    if (!w)
        return;
    pthread_mutex_lock(&w->lock);
    w->stop = true;
    pthread_cond_broadcast(&w->changed);
    pthread_mutex_unlock(&w->lock);
    pthread_join(w->thread, NULL);
    pthread_cond_destroy(&w->changed);
    pthread_mutex_destroy(&w->lock);
    free(w);
    *pw = NULL;
}
