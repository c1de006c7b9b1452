/* util.c -- messages, overflow checks, clocks, files. */
#define _POSIX_C_SOURCE 200809L
#include "util.h"

#include <errno.h>
#include <fcntl.h>
#include <locale.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

static locale_t c_locale;
static pthread_once_t c_locale_once = PTHREAD_ONCE_INIT;

static void make_c_locale(void)
{
    c_locale = newlocale(LC_ALL_MASK, "C", (locale_t)0);
}

void insitu__locale_begin(insitu__locale_saved *s)
{
    s->active = false;
    pthread_once(&c_locale_once, make_c_locale);
    if (!c_locale)
        return;
    locale_t old = uselocale(c_locale);
    if (old == (locale_t)0)
        return;
    s->old = (void *)old;
    s->active = true;
}

void insitu__locale_end(insitu__locale_saved *s)
{
    if (s->active)
        uselocale((locale_t)s->old);
    s->active = false;
}

insitu_result insitu__fail(insitu__msg *m, insitu_result r, const char *fmt, ...)
{
    if (m) {
        insitu__locale_saved ls;
        insitu__locale_begin(&ls);
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(m->text, sizeof m->text, fmt, ap);
        va_end(ap);
        insitu__locale_end(&ls);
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

insitu_result insitu__read_params_file(const char *path, char **text, size_t *len, insitu__msg *m)
{
    *text = NULL;
    *len = 0;
    /* O_NONBLOCK: opening a FIFO must not wait for a writer */
    int fd = open(path, O_RDONLY | O_NONBLOCK | O_CLOEXEC | O_NOCTTY);
    if (fd < 0)
        return insitu__fail(m, INSITU_ERR_IO, "cannot open '%s': %s", path, strerror(errno));
    struct stat st;
    if (fstat(fd, &st) != 0) {
        int e = errno;
        close(fd);
        return insitu__fail(m, INSITU_ERR_IO, "cannot read '%s': %s", path, strerror(e));
    }
    if (!S_ISREG(st.st_mode)) {
        close(fd);
        const char *kind = S_ISFIFO(st.st_mode) ? "a FIFO" : S_ISDIR(st.st_mode) ? "a folder"
                         : S_ISCHR(st.st_mode) || S_ISBLK(st.st_mode) ? "a device" : S_ISSOCK(st.st_mode) ? "a socket"
                         : "not a regular file";
        return insitu__fail(m, INSITU_ERR_IO, "'%s' is %s: a params file must be a regular file", path, kind);
    }
    if ((uint64_t)st.st_size > INSITU__MAX_PARAMS_BYTES) {
        close(fd);
        return insitu__fail(m, INSITU_ERR_PARAMS, "'%s' is %lld bytes: a params file may be at most %zu bytes (1 MiB); "
                            "is it the right file?", path, (long long)st.st_size, INSITU__MAX_PARAMS_BYTES);
    }
    /* one byte more than expected tells a file that grew (st_size 0: a file whose size the
     * file system does not say, read up to the cap) */
    size_t n = 0, have = (st.st_size ? (size_t)st.st_size : INSITU__MAX_PARAMS_BYTES) + 1;
    char *buf = malloc(have + 1);
    if (!buf) {
        close(fd);
        return insitu__fail(m, INSITU_ERR_OUT_OF_MEMORY, "out of memory reading '%s'", path);
    }
    while (n < have) {
        ssize_t got = read(fd, buf + n, have - n);
        if (got < 0 && (errno == EINTR || errno == EAGAIN))
            continue;
        if (got < 0) {
            int e = errno;
            free(buf);
            close(fd);
            return insitu__fail(m, INSITU_ERR_IO, "cannot read '%s': %s", path, strerror(e));
        }
        if (got == 0)
            break;
        n += (size_t)got;
    }
    close(fd);
    if (n > INSITU__MAX_PARAMS_BYTES) {
        free(buf);
        return insitu__fail(m, INSITU_ERR_PARAMS, "'%s' is over %zu bytes: a params file may be at most 1 MiB; "
                            "is it the right file?", path, INSITU__MAX_PARAMS_BYTES);
    }
    if (st.st_size && n > (size_t)st.st_size) {
        free(buf);
        return insitu__fail(m, INSITU_ERR_IO, "'%s' grew while it was read: a params file must not change "
                            "while insitu_create reads it", path);
    }
    buf[n] = '\0';
    *text = buf;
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
