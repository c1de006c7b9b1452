/* gl/gl_util.h -- the GL plumbing every pass shares (gl_util.c): error checks, shader
 * compiling and linking, GL object counting, buffer uploads. Never installed. */
#ifndef INSITU_GL_GL_UTIL_H
#define INSITU_GL_GL_UTIL_H

#include "util.h"

#include <stddef.h>

/* Every GL object a pass creates is counted in a counter of its own (add where it is
 * created, take away where it is deleted), so the soak benchmark sees a leak (a name
 * overwritten or never deleted) as growth (insitu__renderer_gl_objects). */
#define INSITU__GL_NEW(names, n) (*(names) += (long)(n))
#define INSITU__GL_GONE(names, n) (*(names) -= (long)(n))

/* Drops the errors GL holds (so that the next insitu__gl_check sees only what follows). */
void insitu__gl_clear_errors(void);
/* INSITU_OK, or INSITU_ERR_GL naming `what` and the first GL error (all are drained). The
 * injected fault INSITU__FAULT_GL_OUT_OF_MEMORY reads as GL_OUT_OF_MEMORY. */
insitu_result insitu__gl_check(const char *what, insitu__msg *m);
/* insitu__gl_check(doing), then whether framebuffer fbo (w x h) is complete; `pass`
 * prefixes the message ("" or "splat "). */
insitu_result insitu__gl_check_framebuffer(unsigned fbo, const char *doing, const char *pass, int w, int h,
                                          insitu__msg *m);
/* Compiles a shader of `type` (GLenum) from src with gpu_layout.h and then `defines` inserted
 * after src's #version line; counted in *names. `pass` prefixes the messages ("" or
 * "splat "). */
insitu_result insitu__gl_compile(long *names, const char *pass, unsigned type, const char *src,
                                 const char *defines, unsigned *out, insitu__msg *m);
/* Links a program of n shaders (each detached and deleted afterwards, whatever happens);
 * `what` names it in messages ("raycast", "splat"). Counted in *names. */
insitu_result insitu__gl_link(long *names, const char *what, const unsigned *shaders, int n,
                              unsigned *out, insitu__msg *m);
/* Deletes a buffer, texture or program (0: nothing) and uncounts it; *name becomes 0. */
void insitu__gl_delete_buffer(long *names, unsigned *name);
void insitu__gl_delete_texture(long *names, unsigned *name);
void insitu__gl_delete_program(long *names, unsigned *name);
/* Makes *buf hold at least `bytes` (at least 4: an empty buffer cannot be bound; a buffer too
 * small is made anew, exactly that size) and writes data (NULL: nothing) into its start.
 * `what` names the upload in the GL check. Counted in *names. */
insitu_result insitu__gl_upload(long *names, unsigned *buf, size_t *cap, const void *data,
                                size_t bytes, const char *what, insitu__msg *m);
/* glProgramUniform3f / 1f of doubles, by name. */
void insitu__gl_uniform3(unsigned program, const char *name, const double v[3]);
void insitu__gl_uniform1(unsigned program, const char *name, double v);

#endif /* INSITU_GL_GL_UTIL_H */
