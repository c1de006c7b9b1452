/* check.h -- the small test harness every test program uses.
 * A test program holds several cases; `prog NAME` runs one (CTest runs each in its own
 * process), `prog` alone runs them all. Assertions print both values and the tolerance. */
#ifndef INSITU_TEST_CHECK_H
#define INSITU_TEST_CHECK_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int check_failures = 0;

#define CHECK(cond)                                                                     \
    do {                                                                                \
        if (!(cond)) {                                                                  \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond);    \
            check_failures++;                                                           \
        }                                                                               \
    } while (0)

#define CHECK_MSG(cond, ...)                                                            \
    do {                                                                                \
        if (!(cond)) {                                                                  \
            fprintf(stderr, "%s:%d: CHECK failed: %s: ", __FILE__, __LINE__, #cond);    \
            fprintf(stderr, __VA_ARGS__);                                               \
            fputc('\n', stderr);                                                        \
            check_failures++;                                                           \
        }                                                                               \
    } while (0)

/* |got - want| <= tol, and neither is NaN. */
#define CHECK_NEAR(got, want, tol)                                                      \
    do {                                                                                \
        double g_ = (double)(got), w_ = (double)(want), t_ = (double)(tol);             \
        if (!(fabs(g_ - w_) <= t_)) {                                                   \
            fprintf(stderr, "%s:%d: %s: got %.9g, want %.9g +- %.3g (diff %.3g)\n",      \
                    __FILE__, __LINE__, #got, g_, w_, t_, fabs(g_ - w_));               \
            check_failures++;                                                           \
        }                                                                               \
    } while (0)

/* got <= limit, printed either way when verbose. */
#define CHECK_LE(got, limit)                                                            \
    do {                                                                                \
        double g_ = (double)(got), l_ = (double)(limit);                                \
        if (!(g_ <= l_)) {                                                              \
            fprintf(stderr, "%s:%d: %s: got %.9g, want <= %.9g\n", __FILE__, __LINE__,  \
                    #got, g_, l_);                                                      \
            check_failures++;                                                           \
        }                                                                               \
    } while (0)

/* An error held to its documented figure: got <= margin x figure, where `figure` is what the
 * case measured on the reference machine (Mesa llvmpipe, the README's "What the accuracy tests
 * hold" table lists every one) and `margin` says how much worse it may get before the test
 * fails (CHECK_MARGIN, 2, unless the case states another). A NaN fails. Printed either way,
 * so a run shows each case's error against its bound. */
#define CHECK_MARGIN 2.0
#define CHECK_FIGURE_M(got, figure, margin)                                             \
    do {                                                                                \
        double g_ = (double)(got), f_ = (double)(figure), m_ = (double)(margin);        \
        int ok_ = g_ <= f_ * m_;                                                        \
        fprintf(ok_ ? stdout : stderr, "%s:%d: %s%s: got %.3g, want <= %.3g (%g x the figure %.3g)\n", \
                __FILE__, __LINE__, ok_ ? "" : "CHECK failed: ", #got, g_, f_ * m_, m_, f_); \
        if (!ok_)                                                                       \
            check_failures++;                                                           \
    } while (0)
#define CHECK_FIGURE(got, figure) CHECK_FIGURE_M(got, figure, CHECK_MARGIN)

#define CHECK_EQ_INT(got, want)                                                         \
    do {                                                                                \
        long long g_ = (long long)(got), w_ = (long long)(want);                        \
        if (g_ != w_) {                                                                 \
            fprintf(stderr, "%s:%d: %s: got %lld, want %lld\n", __FILE__, __LINE__,     \
                    #got, g_, w_);                                                      \
            check_failures++;                                                           \
        }                                                                               \
    } while (0)

typedef struct check_case {
    const char *name;
    void (*fn)(void);
} check_case;

/* Exit codes: 0 pass, 1 fail, 2 unknown case, 77 skip (a case may call check_skip). */
static inline void check_skip(const char *why)
{
    printf("SKIP: %s\n", why);
    fflush(stdout);
    exit(77);
}

/* A check that later steps depend on (a read whose result is then indexed, a handle then
 * used): on failure the case stops here, failed, instead of going on into a crash. */
#define CHECK_REQUIRE(cond, ...)                                                        \
    do {                                                                                \
        if (!(cond)) {                                                                  \
            fprintf(stderr, "%s:%d: CHECK failed: %s: ", __FILE__, __LINE__, #cond);    \
            fprintf(stderr, __VA_ARGS__);                                               \
            fprintf(stderr, "\n(the case stops here: what follows depends on it)\n");   \
            exit(1);                                                                    \
        }                                                                               \
    } while (0)

/* Real simulation data the case reads (../shared/data beside the project, or the folder the
 * build was configured with, -DINSITU_DATA_DIR=...): when a file is absent, the case skips
 * (CTest's skip code) naming the data and where it comes from, never fails on it. */
static inline void check_need_data(const char *path, const char *what)
{
    FILE *f = fopen(path, "rb");
    if (f) {
        fclose(f);
        return;
    }
    printf("SKIP: needs %s, %s, which is absent. The real data sets live in ../shared/data beside "
           "the project (../shared/data/README.md says what each is and where it comes from); "
           "configure with -DINSITU_DATA_DIR=FOLDER to read them from elsewhere\n", what, path);
    fflush(stdout);
    exit(77);
}

static inline int check_main(int argc, char **argv, const check_case *cases, size_t n)
{
    int ran = 0;
    for (size_t i = 0; i < n; ++i) {
        if (argc > 1 && strcmp(argv[1], cases[i].name) != 0)
            continue;
        int before = check_failures;
        cases[i].fn();
        printf("%s %s\n", check_failures == before ? "PASS" : "FAIL", cases[i].name);
        fflush(stdout);
        ran++;
    }
    if (ran == 0) {
        fprintf(stderr, "unknown test case '%s'\n", argc > 1 ? argv[1] : "");
        return 2;
    }
    return check_failures ? 1 : 0;
}

#define CHECK_MAIN(...)                                                                 \
    int main(int argc, char **argv)                                                     \
    {                                                                                   \
        static const check_case cases_[] = {__VA_ARGS__};                               \
        return check_main(argc, argv, cases_, sizeof cases_ / sizeof cases_[0]);        \
    }

#endif
