/* util.h -- messages, overflow checks, clocks, files (util.c). Never installed. */
#ifndef INSITU_UTIL_H
#define INSITU_UTIL_H

#include "insitu.h"
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define INSITU__PI 3.14159265358979323846

/* World coordinates of grid boxes and the camera stay within +-1e30, and extinctions (opacity
 * times opacity_scale, sigma) at most 1e30, so that what the GPU computes in float (3.4e38 at
 * most, with room for products) stays finite. Particles may be anywhere finite: the GPU sees
 * them relative to their bulk's root box, and runaway ones apart (points/outliers.c). */
#define INSITU__MAX_COORD 1e30
#define INSITU__MAX_EXTINCTION 1e30
/* The largest params file or params text (README "Params file"). */
#define INSITU__MAX_PARAMS_BYTES ((size_t)1 << 20)

typedef struct insitu__msg {
    char text[2048];
} insitu__msg;

/* printf-style into m->text (truncating). Returns `r` so callers can write
 * `return insitu__fail(m, INSITU_ERR_IO, "cannot open %s", path);`. Only ever called with
 * literal format strings: user text (patterns, names) goes in as %s arguments. */
insitu_result insitu__fail(insitu__msg *m, insitu_result r, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

/* Numbers in and out independent of the process's locale: between begin and end the calling
 * thread (only it) uses the C locale; end puts back the thread's own. Cheap (a per-thread
 * pointer swap); nests. If the C locale cannot be had (out of memory), nothing changes. */
typedef struct insitu__locale_saved {
    void *old;                 /* locale_t */
    bool active;
} insitu__locale_saved;
void insitu__locale_begin(insitu__locale_saved *s);
void insitu__locale_end(insitu__locale_saved *s);

/* Overflow-checked a*b into *out; false on overflow. */
bool insitu__mul_size(size_t a, size_t b, size_t *out);
/* Monotonic clock in milliseconds. */
double insitu__now_ms(void);
/* Reads a whole file into a NUL-terminated malloc'd buffer. */
insitu_result insitu__read_file(const char *path, char **text, size_t *len, insitu__msg *m);
/* Reads a params file: refuses anything that is not a regular file (a FIFO, a device such as
 * /dev/zero, a folder) without blocking on it, and a file over INSITU__MAX_PARAMS_BYTES; *len
 * is the bytes read (a NUL byte inside is the parser's to refuse). */
insitu_result insitu__read_params_file(const char *path, char **text, size_t *len, insitu__msg *m);
/* dir + "/" + rel unless rel is absolute or dir is empty; into out (size n). false if too long. */
bool insitu__join_path(const char *dir, const char *rel, char *out, size_t n);

#endif /* INSITU_UTIL_H */
