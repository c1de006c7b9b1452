/* test_ids.c -- particle ids handed over in place: strided, 32- and 64-bit, signed and unsigned
 * (insitu_particles.ids, ids_stride, ids_dtype). */
#define _GNU_SOURCE
#include "check.h"

#include <insitu.h>

#include <stdbool.h>
#include <stdint.h>
#include <sys/stat.h>
#include <unistd.h>

static char dir[512];

/* A simulation's own particle struct, its id inside (as REBOUND keeps its uint32_t hash). */
typedef struct body {
    double x, y, z, vx, vy, vz, m, r;
    uint32_t hash;
    int32_t tag;
    int64_t id64;
    uint64_t uid;
} body;

enum { N = 600 };
static body bodies[N];

typedef struct log_record {
    char step_line[2048];
} log_record;

static void logger(void *user, insitu_log_level level, const char *msg)
{
    log_record *r = user;
    if (level == INSITU_LOG_INFO && strstr(msg, "octree"))
        snprintf(r->step_line, sizeof r->step_line, "%s", msg);
}

static insitu_context *make(const char *name, log_record *lr)
{
    snprintf(dir, sizeof dir, "%s/ids_%s_%d", INSITU_TEST_TMP, name, (int)getpid());
    mkdir(INSITU_TEST_TMP, 0777);
    mkdir(dir, 0777);
    char text[2048];
    snprintf(text, sizeof text,
             "[output]\ndirectory = %s\npattern = {camera}_{step}.exr\nlog_level = info\n"
             "[camera main]\nposition = 0.5, 0.5, 3\nlook_at = 0.5, 0.5, 0.5\nwidth = 32\nheight = 24\n"
             "[particles]\nsigma = 20\n",
             dir);
    insitu_desc d = {0};
    d.params_text = text;
    d.params_name = "ids.ini";
    d.log = logger;
    d.log_user = lr;
    insitu_context *ctx = NULL;
    insitu_result r = insitu_create(&d, &ctx);
    if (r == INSITU_ERR_NO_DISPLAY) {
        printf("skip: no EGL display: %s\n", insitu_last_error(NULL));
        exit(77);
    }
    CHECK_MSG(r == INSITU_OK, "%s", insitu_last_error(NULL));
    return ctx;
}

static void fill(void)
{
    uint64_t s = 12345;
    for (int i = 0; i < N; ++i) {
        body *b = &bodies[i];
        memset(b, 0, sizeof *b);
        double v[3];
        for (int a = 0; a < 3; ++a) {
            s = s * 6364136223846793005ull + 1442695040888963407ull;
            v[a] = (double)(s >> 11) / 9007199254740992.0;
        }
        b->x = v[0], b->y = v[1], b->z = v[2];
        b->r = 0.01 + 0.02 * v[0];
        b->hash = 4000000000u - (uint32_t)(7 * i);             /* above INT32_MAX */
        b->tag = -1000 + 3 * i;                                /* negative ones too */
        b->id64 = ((int64_t)i << 33) - 5;                      /* distinct only above bit 32 */
        b->uid = UINT64_MAX - (uint64_t)(11 * i);              /* above INT64_MAX */
    }
}

static insitu_particles particles_of(insitu_dtype t)
{
    insitu_particles p = {0};
    p.count = N;
    p.position_dtype = INSITU_FLOAT64;
    p.xyz = &bodies[0].x;
    p.stride = sizeof(body);
    p.radius_dtype = INSITU_FLOAT64;
    p.radius = &bodies[0].r;
    p.radius_stride = sizeof(body);
    p.ids_stride = sizeof(body);
    p.ids_dtype = t;
    p.ids = t == INSITU_UINT32 ? (const void *)&bodies[0].hash
            : t == INSITU_INT32 ? (const void *)&bodies[0].tag
            : t == INSITU_UINT64 ? (const void *)&bodies[0].uid
                                 : (const void *)&bodies[0].id64;
    return p;
}

static void reverse(void)
{
    for (int i = 0; i < N / 2; ++i) {
        body t = bodies[i];
        bodies[i] = bodies[N - 1 - i];
        bodies[N - 1 - i] = t;
    }
}

/* Step 1, then the same particles in reverse order at step 2: matched by id, none changed. */
static void run_reversed(insitu_dtype t, bool with_ids, const char *name)
{
    fill();
    log_record lr = {{0}};
    insitu_context *ctx = make(name, &lr);
    if (!ctx)
        return;
    insitu_particles p = particles_of(t);
    if (!with_ids)
        p.ids = NULL;
    insitu_result r = insitu_set_particles(ctx, &p);
    CHECK_MSG(r == INSITU_OK, "%s", insitu_last_error(ctx));
    r = insitu_step(ctx, 1, 1.0);
    CHECK_MSG(r == INSITU_OK, "step 1: %s", insitu_last_error(ctx));
    reverse();
    r = insitu_set_particles(ctx, &p);
    CHECK_MSG(r == INSITU_OK, "%s", insitu_last_error(ctx));
    lr.step_line[0] = 0;
    r = insitu_step(ctx, 2, 2.0);
    CHECK_MSG(r == INSITU_OK, "step 2: %s", insitu_last_error(ctx));
    bool none_changed = strstr(lr.step_line, "(0 changed") != NULL;
    printf("%s, %s: step 2: %s\n", name, with_ids ? "ids" : "no ids", lr.step_line);
    if (with_ids)
        CHECK_MSG(none_changed, "%s: reversed arrays matched by id should change nothing, log: '%s'", name,
                  lr.step_line);
    else
        CHECK_MSG(!none_changed && strstr(lr.step_line, "changed"),
                  "%s: without ids a reversal must change particles, log: '%s'", name, lr.step_line);
    insitu_destroy(&ctx);
}

static void strided_matched(void)
{
    run_reversed(INSITU_UINT32, false, "uint32_noids"); /* the contrast: the test can tell */
    run_reversed(INSITU_UINT32, true, "uint32");
    run_reversed(INSITU_INT32, true, "int32");
    run_reversed(INSITU_INT64, true, "int64");
    run_reversed(INSITU_UINT64, true, "uint64");
    run_reversed(0, true, "default_int64");
}

/* Two particles given one id: the step fails naming the id, as its type prints it, and both. */
static void expect_duplicate(insitu_dtype t, int a, int b, const char *want)
{
    fill();
    switch (t) {
    case INSITU_UINT32: bodies[b].hash = bodies[a].hash; break;
    case INSITU_INT32: bodies[b].tag = bodies[a].tag; break;
    case INSITU_UINT64: bodies[b].uid = bodies[a].uid; break;
    default: bodies[b].id64 = bodies[a].id64; break;
    }
    log_record lr = {{0}};
    insitu_context *ctx = make("dup", &lr);
    if (!ctx)
        return;
    insitu_particles p = particles_of(t);
    insitu_result r = insitu_set_particles(ctx, &p);
    CHECK_MSG(r == INSITU_OK, "%s", insitu_last_error(ctx));
    r = insitu_step(ctx, 1, 1.0);
    const char *msg = insitu_last_error(ctx);
    printf("dtype %d, ids %d and %d equal: %s: %s\n", (int)t, a, b, insitu_result_string(r), msg);
    CHECK_MSG(r == INSITU_ERR_INVALID_ARGUMENT, "got %s, want INSITU_ERR_INVALID_ARGUMENT", insitu_result_string(r));
    CHECK_MSG(strstr(msg, want) != NULL, "message '%s' should contain '%s'", msg, want);
    insitu_destroy(&ctx);
}

static void duplicate_named(void)
{
    char want[128];
    fill();
    snprintf(want, sizeof want, "id %u is given twice (particles 3 and 7)", (unsigned)bodies[3].hash);
    expect_duplicate(INSITU_UINT32, 3, 7, want);
    snprintf(want, sizeof want, "id %d is given twice (particles 5 and 400)", (int)bodies[5].tag);
    expect_duplicate(INSITU_INT32, 5, 400, want);
    snprintf(want, sizeof want, "id %lld is given twice (particles 2 and 9)", (long long)bodies[2].id64);
    expect_duplicate(INSITU_INT64, 2, 9, want);
    snprintf(want, sizeof want, "id %llu is given twice (particles 1 and 599)", (unsigned long long)bodies[1].uid);
    expect_duplicate(INSITU_UINT64, 1, 599, want);
}

static void expect_refused(insitu_context *ctx, const insitu_particles *p, insitu_result want, const char *needle,
                           const char *what)
{
    insitu_result r = insitu_set_particles(ctx, p);
    const char *msg = insitu_last_error(ctx);
    printf("%s: %s: %s\n", what, insitu_result_string(r), msg);
    CHECK_MSG(r == want, "%s: got %s, want %s", what, insitu_result_string(r), insitu_result_string(want));
    CHECK_MSG(strstr(msg, needle) != NULL, "%s: message '%s' should name '%s'", what, msg, needle);
}

static void bad_arguments(void)
{
    fill();
    log_record lr = {{0}};
    insitu_context *ctx = make("bad", &lr);
    if (!ctx)
        return;
    insitu_particles p = particles_of(INSITU_INT32);
    p.ids_dtype = INSITU_FLOAT64;
    expect_refused(ctx, &p, INSITU_ERR_INVALID_ARGUMENT, "ids_dtype", "float ids");
    p.ids_dtype = (insitu_dtype)99;
    expect_refused(ctx, &p, INSITU_ERR_INVALID_ARGUMENT, "ids_dtype", "unknown ids_dtype");
    p = particles_of(INSITU_UINT64);
    p.ids_stride = 4;
    expect_refused(ctx, &p, INSITU_ERR_INVALID_ARGUMENT, "ids_stride", "ids_stride below an id");
    static double xs[1];
    insitu_particles q = {0};
    q.position_dtype = INSITU_FLOAT64;
    q.x = q.y = q.z = xs;
    q.constant_radius = 1;
    q.count = SIZE_MAX / 16;
    q.ids = xs;
    q.ids_dtype = INSITU_INT32;
    q.ids_stride = 64;
    expect_refused(ctx, &q, INSITU_ERR_OVERFLOW, "ids_stride", "count times ids_stride");
    /* the integer types are for ids only */
    p = particles_of(INSITU_INT64);
    p.position_dtype = INSITU_INT64;
    expect_refused(ctx, &p, INSITU_ERR_INVALID_ARGUMENT, "position_dtype", "integer positions");
    p = particles_of(INSITU_INT64);
    p.radius_dtype = INSITU_UINT32;
    expect_refused(ctx, &p, INSITU_ERR_INVALID_ARGUMENT, "radius_dtype", "integer radii");
    p = particles_of(INSITU_INT64);
    insitu_attribute at = {"tag", INSITU_INT32, &bodies[0].tag, sizeof(body)};
    p.attribute_count = 1;
    p.attributes = &at;
    expect_refused(ctx, &p, INSITU_ERR_INVALID_ARGUMENT, "attribute 'tag' has a bad dtype", "integer attribute");
    /* and a good list after all that is taken and renders */
    p = particles_of(INSITU_UINT32);
    insitu_result r = insitu_set_particles(ctx, &p);
    CHECK_MSG(r == INSITU_OK, "%s", insitu_last_error(ctx));
    r = insitu_step(ctx, 1, 1.0);
    CHECK_MSG(r == INSITU_OK, "%s", insitu_last_error(ctx));
    insitu_destroy(&ctx);
}

CHECK_MAIN({"strided_matched", strided_matched}, {"duplicate_named", duplicate_named},
           {"bad_arguments", bad_arguments})
