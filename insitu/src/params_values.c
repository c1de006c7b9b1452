/* params_values.c -- the params file's values: numbers, lists, booleans, names, ranges,
 * opacity curves (params_values.h). The keys and sections are params.c's. */
#define _POSIX_C_SOURCE 200809L
#include "params_values.h"
#include "util.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

const char *insitu__skip_ws(const char *s)
{
    while (*s && isspace((unsigned char)*s))
        s++;
    return s;
}

bool insitu__parse_double(const char *s, double *out)
{
    s = insitu__skip_ws(s);
    if (!*s)
        return false;
    if (strcasecmp(s, "inf") == 0 || strcasecmp(s, "infinity") == 0) {
        *out = INFINITY;
        return true;
    }
    char *end;
    insitu__locale_saved ls;
    insitu__locale_begin(&ls); /* "0.5" whatever LC_NUMERIC the host set */
    errno = 0;
    double v = strtod(s, &end);
    int e = errno;
    insitu__locale_end(&ls);
    /* ERANGE on underflow (1e-308) keeps the tiny value: the key's own bounds then say why */
    if (end == s || (e == ERANGE && !(fabs(v) < 1.0)))
        return false;
    end = (char *)insitu__skip_ws(end);
    if (*end || !isfinite(v))
        return false;
    *out = v;
    return true;
}

bool insitu__parse_int(const char *s, long lo, long hi, int *out)
{
    s = insitu__skip_ws(s);
    char *end;
    insitu__locale_saved ls;
    insitu__locale_begin(&ls);
    errno = 0;
    long v = strtol(s, &end, 10);
    int e = errno;
    insitu__locale_end(&ls);
    if (end == s || e == ERANGE)
        return false;
    end = (char *)insitu__skip_ws(end);
    if (*end || v < lo || v > hi)
        return false;
    *out = (int)v;
    return true;
}

/* Splits s at commas into up to max doubles; returns the count or -1 on a bad number. */
int insitu__parse_list(const char *s, double *out, int max)
{
    char buf[1024];
    if (strlen(s) >= sizeof buf)
        return -1;
    strcpy(buf, s);
    int n = 0;
    char *save = NULL;
    for (char *tok = strtok_r(buf, ",", &save); tok; tok = strtok_r(NULL, ",", &save)) {
        if (n >= max || !insitu__parse_double(tok, &out[n]) || !isfinite(out[n]))
            return -1;
        n++;
    }
    return n;
}

bool insitu__parse_vec3(const char *s, double v[3])
{
    return insitu__parse_list(s, v, 3) == 3;
}

bool insitu__parse_bool(const char *s, bool *out)
{
    s = insitu__skip_ws(s);
    if (!strcasecmp(s, "true") || !strcasecmp(s, "yes") || !strcasecmp(s, "on") || !strcmp(s, "1")) {
        *out = true;
        return true;
    }
    if (!strcasecmp(s, "false") || !strcasecmp(s, "no") || !strcasecmp(s, "off") || !strcmp(s, "0")) {
        *out = false;
        return true;
    }
    return false;
}

/* Index of s in the NULL-terminated list of names, or -1. */
int insitu__parse_enum(const char *s, const char *const *names)
{
    s = insitu__skip_ws(s);
    for (int i = 0; names[i]; ++i)
        if (!strcasecmp(s, names[i]))
            return i;
    return -1;
}

bool insitu__parse_range(const char *s, bool *is_auto, double range[2])
{
    if (!strcasecmp(insitu__skip_ws(s), "auto")) {
        *is_auto = true;
        return true;
    }
    double v[2];
    if (insitu__parse_list(s, v, 2) != 2 || !(v[0] < v[1]))
        return false;
    *is_auto = false;
    range[0] = v[0];
    range[1] = v[1];
    return true;
}

/* "t:xi, t:xi, ..." with t in [0,1] non-decreasing and xi >= 0, or a single xi. */
bool insitu__parse_curve(const char *s, insitu__transfer *tf)
{
    char buf[1024];
    if (strlen(s) >= sizeof buf)
        return false;
    strcpy(buf, s);
    if (!strchr(buf, ':')) {
        double xi;
        if (!insitu__parse_double(buf, &xi) || !(xi >= 0) || !isfinite(xi))
            return false;
        tf->curve_count = 1;
        tf->curve_t[0] = 0;
        tf->curve_xi[0] = xi;
        return true;
    }
    int n = 0;
    char *save = NULL;
    for (char *tok = strtok_r(buf, ",", &save); tok; tok = strtok_r(NULL, ",", &save)) {
        char *colon = strchr(tok, ':');
        if (!colon || n >= INSITU__MAX_CURVE)
            return false;
        *colon = '\0';
        double t, xi;
        if (!insitu__parse_double(tok, &t) || !insitu__parse_double(colon + 1, &xi))
            return false;
        if (!(t >= 0 && t <= 1) || !(xi >= 0) || !isfinite(xi))
            return false;
        if (n > 0 && t < tf->curve_t[n - 1])
            return false;
        tf->curve_t[n] = t;
        tf->curve_xi[n] = xi;
        n++;
    }
    if (n == 0)
        return false;
    tf->curve_count = n;
    return true;
}

bool insitu__copy_str(char *dst, size_t n, const char *src)
{
    size_t l = strlen(src);
    if (l >= n)
        return false;
    memcpy(dst, src, l + 1);
    return true;
}
