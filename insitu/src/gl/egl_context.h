/* gl/egl_context.h -- headless EGL display + OpenGL 4.5 core context (egl_context.c). Never installed. */
#ifndef INSITU_GL_EGL_CONTEXT_H
#define INSITU_GL_EGL_CONTEXT_H

#include "util.h"

typedef struct insitu__gl insitu__gl;  /* EGL display + context (egl_context.c) */

/* Opens a headless display: EGL_EXT_platform_device (device index from `device`, or the
 * environment variable INSITU_EGL_DEVICE, default 0), falling back to
 * EGL_MESA_platform_surfaceless; creates an OpenGL 4.5 core context with no surface.
 * INSITU_ERR_NO_DISPLAY with the reason when neither works. */
insitu_result insitu__gl_open(int device, insitu__gl **out, insitu__msg *m);
void insitu__gl_close(insitu__gl **gl);
insitu_result insitu__gl_make_current(insitu__gl *gl, insitu__msg *m);
/* What was current on the calling thread before insitu made its context current: the
 * simulation's own EGL context (if it has one) must find itself current again, and our
 * context must not stay bound to a thread that may exit or hand the context on. */
typedef struct insitu__gl_saved {
    unsigned api;              /* EGLenum: eglQueryAPI() */
    void *display, *draw, *read, *context;
    bool ours;                 /* our context was already current: nothing to restore */
} insitu__gl_saved;
/* Saves what is current on this thread (and binds EGL_OPENGL_API) without changing it. */
void insitu__gl_save(insitu__gl_saved *s);
/* insitu__gl_make_current after saving what was current into *s. */
insitu_result insitu__gl_begin(insitu__gl *gl, insitu__gl_saved *s, insitu__msg *m);
/* Puts back what insitu__gl_begin / insitu__gl_save found (or releases our context if nothing
 * was current). gl may be NULL (after a failed open). */
void insitu__gl_end(insitu__gl *gl, const insitu__gl_saved *s);
/* "llvmpipe (LLVM 15.0.6, 256 bits)", "NVIDIA H100 ..." etc. */
const char *insitu__gl_renderer(const insitu__gl *gl);
const char *insitu__gl_platform(const insitu__gl *gl); /* "device" or "surfaceless" */

#endif /* INSITU_GL_EGL_CONTEXT_H */
