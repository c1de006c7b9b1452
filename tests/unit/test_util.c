/* test_util.c -- overflow checks and path joining. */
#include "check.h"
#include "util.h"

#include <stdint.h>

static void overflow(void)
{
    size_t r = 0;
    CHECK(insitu__mul_size(3, 4, &r) && r == 12);
    CHECK(insitu__mul_size(0, SIZE_MAX, &r) && r == 0);
    CHECK(!insitu__mul_size(SIZE_MAX / 2 + 1, 2, &r));
    CHECK(insitu__mul_size(SIZE_MAX / 2, 2, &r));
}

static void join_path(void)
{
    char out[16];
    CHECK(insitu__join_path("a", "b", out, sizeof out) && !strcmp(out, "a/b"));
    CHECK(insitu__join_path("a", "/abs", out, sizeof out) && !strcmp(out, "/abs"));
    CHECK(insitu__join_path("", "rel", out, sizeof out) && !strcmp(out, "rel"));
    CHECK(!insitu__join_path("0123456789", "0123456789", out, sizeof out));
}

CHECK_MAIN({"overflow", overflow}, {"join_path", join_path})
