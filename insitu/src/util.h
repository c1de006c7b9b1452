/* util.h -- messages, overflow checks, clocks, files (util.c). Never installed. */
#ifndef INSITU_UTIL_H
#define INSITU_UTIL_H

#include "insitu.h"
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define INSITU__PI 3.14159265358979323846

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

/* Overflow-checked a*b into *out; false on overflow. */
bool insitu__mul_size(size_t a, size_t b, size_t *out);
/* Monotonic clock in milliseconds. */
double insitu__now_ms(void);
/* Reads a whole file into a NUL-terminated malloc'd buffer. */
insitu_result insitu__read_file(const char *path, char **text, size_t *len, insitu__msg *m);
/* dir + "/" + rel unless rel is absolute or dir is empty; into out (size n). false if too long. */
bool insitu__join_path(const char *dir, const char *rel, char *out, size_t n);

#endif /* INSITU_UTIL_H */
