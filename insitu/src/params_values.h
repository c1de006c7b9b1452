/* params_values.h -- the params file's value parsers (params_values.c), for params.c.
 * Never installed. The parsers take a key's value as inih hands it over and accept blanks
 * around it; they return false (-1 where they return a count or an index) on a bad value. */
#ifndef INSITU_PARAMS_VALUES_H
#define INSITU_PARAMS_VALUES_H

#include "transfer.h"

/* s past its leading white space. */
const char *insitu__skip_ws(const char *s);
/* A finite number, or inf / infinity. */
bool insitu__parse_double(const char *s, double *out);
/* A decimal integer in [lo, hi]. */
bool insitu__parse_int(const char *s, long lo, long hi, int *out);
/* Splits s at commas into up to max doubles; returns the count or -1 on a bad number. */
int insitu__parse_list(const char *s, double *out, int max);
/* Exactly three numbers, "x, y, z". */
bool insitu__parse_vec3(const char *s, double v[3]);
/* true/yes/on/1 or false/no/off/0 (any case). */
bool insitu__parse_bool(const char *s, bool *out);
/* Index of s in the NULL-terminated list of names, or -1. */
int insitu__parse_enum(const char *s, const char *const *names);
/* "auto", or "lo, hi" with lo < hi. */
bool insitu__parse_range(const char *s, bool *is_auto, double range[2]);
/* "t:xi, t:xi, ..." with t in [0,1] non-decreasing and xi >= 0, or a single xi. */
bool insitu__parse_curve(const char *s, insitu__transfer *tf);
/* src into dst (size n); false, dst untouched, when it does not fit. */
bool insitu__copy_str(char *dst, size_t n, const char *src);

#endif /* INSITU_PARAMS_VALUES_H */
