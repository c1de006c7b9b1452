/* util.c -- messages, overflow checks, clocks, files. */
#define _POSIX_C_SOURCE 200809L
#include "util.h"

#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

insitu_result insitu__fail(insitu__msg *m, insitu_result r, const char *fmt, ...)
{
    if (m) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(m->text, sizeof m->text, fmt, ap);
        va_end(ap);
    }
    return r;
}

bool insitu__mul_size(size_t a, size_t b, size_t *out)
{
    if (a != 0 && b > SIZE_MAX / a)
        return false;
    *out = a * b;
    return true;
}

double insitu__now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}

insitu_result insitu__read_file(const char *path, char **text, size_t *len, insitu__msg *m)
{
    *text = NULL;
    FILE *f = fopen(path, "rb");
    if (!f)
        return insitu__fail(m, INSITU_ERR_IO, "cannot open '%s': %s", path, strerror(errno));
    size_t cap = 4096, n = 0;
    char *buf = malloc(cap);
    if (!buf) {
        fclose(f);
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory reading '%s'", path);
    }
    for (;;) {
        if (n + 1 >= cap) {
            if (cap > SIZE_MAX / 2) {
                free(buf);
                fclose(f);
                return insitu__fail(m, INSITU_ERR_OVERFLOW, "'%s' is too large", path);
            }
            char *nb = realloc(buf, cap * 2);
            if (!nb) {
                free(buf);
                fclose(f);
                return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory reading '%s'", path);
            }
            buf = nb;
            cap *= 2;
        }
        size_t got = fread(buf + n, 1, cap - 1 - n, f);
        n += got;
        if (got == 0) {
            if (ferror(f)) {
                int e = errno;
                free(buf);
                fclose(f);
                return insitu__fail(m, INSITU_ERR_IO, "cannot read '%s': %s", path, strerror(e));
            }
            break;
        }
    }
    fclose(f);
    buf[n] = '\0';
    *text = buf;
    if (len)
        *len = n;
    return INSITU_OK;
}

bool insitu__join_path(const char *dir, const char *rel, char *out, size_t n)
{
    int k;
    if (rel[0] == '/' || !dir || !dir[0])
        k = snprintf(out, n, "%s", rel);
    else
        k = snprintf(out, n, "%s/%s", dir, rel);
    return k >= 0 && (size_t)k < n;
}
