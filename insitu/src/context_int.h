/* context_int.h -- the context behind the public API, shared by context.c (create/destroy,
 * errors, log, step scheduling), scene.c (what insitu_set_grid / insitu_set_particles were
 * handed -> the step's grid view and particle set) and frame.c (one camera's frame).
 * Never installed. */
#ifndef INSITU_CONTEXT_INT_H
#define INSITU_CONTEXT_INT_H

#include "util.h"
#include "params.h"
#include "scene.h"
#include "gl/egl_context.h"
#include "gl/renderer.h"

struct insitu_context {
    insitu__config cfg;
    insitu__gl *gl;
    insitu__renderer *renderer;
    bool software_gl;          /* the GL renderer is a software rasteriser (llvmpipe) */
    insitu_log_fn log;
    void *log_user;
    int log_level;
    bool disabled;
    long pid;                  /* the creating process (getpid), for the fork check */
    char error[sizeof(((insitu__msg *)0)->text)];
    /* borrowed until the next insitu_step */
    bool grid_set;
    insitu_grid grid;
    bool particles_set;
    insitu_particles particles;
    insitu_attribute *attributes;
    size_t attributes_cap;
    /* owned per-step data */
    insitu__particle_set pset;
    size_t pset_cap;
    int64_t *ids_copy;         /* pset.ids for ids that are not packed int64_t */
    size_t ids_cap;
    insitu_step_stats stats;
    struct insitu__writer *writer; /* [output] write = background, else NULL (writer.h) */
};

/* Logs through the user's callback, if there is one and `level` is within the context's
 * log level (context.c). */
void insitu__log(insitu_context *ctx, insitu_log_level level, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;
/* Records an error on the context (insitu_last_error) and logs it; returns r (context.c). */
insitu_result insitu__set_error(insitu_context *ctx, insitu_result r, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;
/* INSITU_ERR_INVALID_ARGUMENT for NULL, INSITU_ERR_DISABLED once on_error = disable has
 * disabled the context, else INSITU_OK (context.c). */
insitu_result insitu__check_context(insitu_context *ctx);

#endif /* INSITU_CONTEXT_INT_H */
