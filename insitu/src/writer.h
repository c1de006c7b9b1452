/* writer.h -- [output] write = background: a thread of insitu's own that encodes and writes
 * the frames a step hands over (writer.c). Never installed. */
#ifndef INSITU_WRITER_H
#define INSITU_WRITER_H

#include "exr_writer.h"

typedef struct insitu__writer insitu__writer;

/* A frame handed over: img's channels point into `pixels`, which the writer owns (and frees)
 * from insitu__writer_submit on; img's params_text and camera_name must stay valid until
 * insitu__writer_finish. */
typedef struct insitu__write_job {
    insitu__exr_image img;
    float *pixels;
    size_t bytes;              /* what `pixels` holds, for the memory budget */
    char path[4608];
    char camera[64];
    int64_t step;
} insitu__write_job;

/* Starts the writer thread (every signal blocked on it) with room for `queue` frames (queued
 * or being written). */
insitu_result insitu__writer_start(int queue, insitu__writer **out, insitu__msg *m);
/* Hands a job over (*job is copied; its pixels become the writer's, also on failure). Waits
 * while the writer holds `queue` frames; *waited_ms says how long. */
insitu_result insitu__writer_submit(insitu__writer *w, const insitu__write_job *job, double *waited_ms,
                                    insitu__msg *m);
/* Failed frames since the last call: their count, the first one's result and message and
 * the last one's message (NULL when only one failed); 0 when none. Clears them. */
int insitu__writer_take_errors(insitu__writer *w, insitu_result *first, insitu__msg *first_msg,
                               insitu__msg *last_msg);
/* Bytes of the frames the writer holds now. */
uint64_t insitu__writer_held_bytes(insitu__writer *w);
/* Waits until the writer holds no frame (tests, benchmarks). */
void insitu__writer_drain(insitu__writer *w);
/* Time the writer spent encoding and writing, and the frames it wrote (ok or not). */
void insitu__writer_totals(insitu__writer *w, double *ms, long *frames);
/* Writes what is queued, stops the thread, frees; NULL is fine. */
void insitu__writer_finish(insitu__writer **w);

/* Tests: the writer sleeps this long before each frame; process-wide. */
void insitu__writer_set_delay_ms(int ms);

#endif /* INSITU_WRITER_H */
