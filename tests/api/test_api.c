/* test_api.c -- the public API: bad arguments, call order, create errors, frames on disk. */
#define _GNU_SOURCE
#include "check.h"
#include "util.h"
#include "exr_read.h"

#include <dirent.h>
#include <locale.h>
#include <stdint.h>
#include <sys/stat.h>
#include <unistd.h>

static char dir[512];

static void fresh_dir(const char *name)
{
    snprintf(dir, sizeof dir, "%s/api_%s_%d", INSITU_TEST_TMP, name, (int)getpid());
    mkdir(INSITU_TEST_TMP, 0777);
    mkdir(dir, 0777);
}

static int count_files(const char *d, const char *needle)
{
    DIR *dp = opendir(d);
    if (!dp)
        return -1;
    int n = 0;
    struct dirent *e;
    while ((e = readdir(dp)))
        if (e->d_name[0] != '.' && strstr(e->d_name, needle))
            n++;
    closedir(dp);
    return n;
}

typedef struct log_record {
    int errors, warnings, infos;
    char last[2048];
    char last_warning[2048];
} log_record;

static void logger(void *user, insitu_log_level level, const char *msg)
{
    log_record *r = user;
    if (level == INSITU_LOG_ERROR) r->errors++;
    if (level == INSITU_LOG_WARNING) {
        r->warnings++;
        snprintf(r->last_warning, sizeof r->last_warning, "%s", msg);
    }
    if (level == INSITU_LOG_INFO) r->infos++;
    snprintf(r->last, sizeof r->last, "%s", msg);
}

static insitu_context *make(const char *extra, log_record *lr)
{
    char text[4096];
    snprintf(text, sizeof text,
             "[output]\ndirectory = %s\npattern = {camera}_{step}.exr\nstep_digits = 4\n%s\n"
             "[camera main]\nposition = 0.5, 0.5, 3\nlook_at = 0.5, 0.5, 0.5\nwidth = 32\nheight = 24\n"
             "[grid]\nopacity = 0:0, 1:8\n",
             dir, extra ? extra : "");
    insitu_desc d = {0};
    d.params_text = text;
    d.params_name = "api.ini";
    d.log = lr ? logger : NULL;
    d.log_user = lr;
    insitu_context *ctx = NULL;
    insitu_result r = insitu_create(&d, &ctx);
    CHECK_MSG(r == INSITU_OK, "%s", insitu_last_error(NULL));
    return ctx;
}

static float field[16 * 16 * 16];

static insitu_grid small_grid(void)
{
    for (int i = 0; i < 16 * 16 * 16; ++i)
        field[i] = (float)(i % 16) / 15.0f;
    insitu_grid g;
    memset(&g, 0, sizeof g);
    g.dims[0] = g.dims[1] = g.dims[2] = 16;
    for (int a = 0; a < 3; ++a) {
        g.spacing[a] = 1.0 / 16;
        g.origin[a] = 0.5 / 16;
    }
    g.dtype = INSITU_FLOAT32;
    g.values = field;
    return g;
}

static void bad_arguments(void)
{
    fresh_dir("bad");
    insitu_grid g = small_grid();
    insitu_particles p;
    memset(&p, 0, sizeof p);
    insitu_step_stats st;
    /* NULL context: every function answers, none crashes */
    CHECK_EQ_INT(insitu_set_grid(NULL, &g), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_EQ_INT(insitu_set_particles(NULL, &p), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_EQ_INT(insitu_step(NULL, 0, 0.0), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_EQ_INT(insitu_get_step_stats(NULL, &st), INSITU_ERR_INVALID_ARGUMENT);
    CHECK(insitu_last_error(NULL) != NULL);
    insitu_destroy(NULL);
    insitu_context *none = NULL;
    insitu_destroy(&none);

    insitu_context *ctx = make(NULL, NULL);
    if (!ctx)
        return;
    CHECK_EQ_INT(insitu_get_step_stats(ctx, NULL), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_EQ_INT(insitu_set_grid(ctx, NULL), INSITU_ERR_INVALID_ARGUMENT);
    struct {
        const char *what;
        void (*mutate)(insitu_grid *);
        insitu_result want;
        const char *needle;
    } cases[] = {
        {"zero dim", NULL, INSITU_ERR_INVALID_ARGUMENT, "dims[1] = 0"},
        {"negative dim", NULL, INSITU_ERR_INVALID_ARGUMENT, "dims[2] = -4"},
        {"zero spacing", NULL, INSITU_ERR_INVALID_ARGUMENT, "spacing[0]"},
        {"nan spacing", NULL, INSITU_ERR_INVALID_ARGUMENT, "spacing[1]"},
        {"inf origin", NULL, INSITU_ERR_INVALID_ARGUMENT, "origin"},
        {"bad dtype", NULL, INSITU_ERR_INVALID_ARGUMENT, "dtype"},
        {"null values", NULL, INSITU_ERR_INVALID_ARGUMENT, "values is NULL"},
        {"wrong field", NULL, INSITU_ERR_INVALID_ARGUMENT, "field"},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; ++i) {
        insitu_grid b = small_grid();
        switch (i) {
        case 0: b.dims[1] = 0; break;
        case 1: b.dims[2] = -4; break;
        case 2: b.spacing[0] = 0; break;
        case 3: b.spacing[1] = NAN; break;
        case 4: b.origin[2] = INFINITY; break;
        case 5: b.dtype = (insitu_dtype)7; break;
        case 6: b.values = NULL; break;
        case 7: b.name = "temperature"; break;
        }
        insitu_result r = insitu_set_grid(ctx, &b);
        if (i == 7) {
            /* no [grid] field in these params: any name is accepted */
            CHECK_EQ_INT(r, INSITU_OK);
            continue;
        }
        CHECK_EQ_INT(r, cases[i].want);
        CHECK_MSG(strstr(insitu_last_error(ctx), cases[i].needle), "%s: '%s'", cases[i].what, insitu_last_error(ctx));
    }
    /* particles */
    float xs[4] = {0.1f, 0.2f, 0.3f, 0.4f}, xyz[12] = {0};
    insitu_attribute at[2] = {{"a", INSITU_FLOAT32, xs, 0}, {"a", INSITU_FLOAT32, xs, 0}};
    struct {
        insitu_particles p;
        insitu_result want;
        const char *needle;
    } pc[8];
    memset(pc, 0, sizeof pc);
    for (int i = 0; i < 8; ++i) {
        pc[i].p.count = 4;
        pc[i].p.position_dtype = INSITU_FLOAT32;
        pc[i].p.x = xs; pc[i].p.y = xs; pc[i].p.z = xs;
        pc[i].p.constant_radius = 0.1;
        pc[i].want = INSITU_ERR_INVALID_ARGUMENT;
    }
    pc[0].p.xyz = xyz;                       pc[0].needle = "exactly one layout";
    pc[1].p.y = NULL;                        pc[1].needle = "one of x, y, z is NULL";
    pc[2].p.x = pc[2].p.y = pc[2].p.z = NULL; pc[2].p.xyz = xyz; pc[2].p.stride = 8; pc[2].needle = "stride 8";
    pc[3].p.constant_radius = 0;             pc[3].needle = "constant_radius";
    pc[4].p.position_dtype = (insitu_dtype)0; pc[4].needle = "position_dtype";
    pc[5].p.attribute_count = 2; pc[5].p.attributes = at; pc[5].needle = "given twice";
    pc[6].p.x = pc[6].p.y = pc[6].p.z = NULL; pc[6].p.xyz = xyz; pc[6].p.count = SIZE_MAX / 4;
    pc[6].want = INSITU_ERR_OVERFLOW;        pc[6].needle = "overflows";
    pc[7].p.attribute_count = 1; pc[7].p.attributes = NULL; pc[7].needle = "attributes is NULL";
    for (int i = 0; i < 8; ++i) {
        CHECK_EQ_INT(insitu_set_particles(ctx, &pc[i].p), pc[i].want);
        CHECK_MSG(strstr(insitu_last_error(ctx), pc[i].needle), "case %d: '%s'", i, insitu_last_error(ctx));
    }
    CHECK_EQ_INT(insitu_set_particles(ctx, NULL), INSITU_ERR_INVALID_ARGUMENT);
    insitu_destroy(&ctx);
    CHECK(ctx == NULL);
}

static void step_before_grid(void)
{
    fresh_dir("order");
    insitu_context *ctx = make(NULL, NULL);
    if (!ctx)
        return;
    CHECK_EQ_INT(insitu_step(ctx, 0, 0.0), INSITU_ERR_CALL_ORDER);
    CHECK(strstr(insitu_last_error(ctx), "insitu_set_grid"));
    CHECK_EQ_INT(count_files(dir, ".exr"), 0);
    /* the run goes on: the next step with a grid renders */
    insitu_grid g = small_grid();
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    CHECK_EQ_INT(insitu_step(ctx, 1, 0.1), INSITU_OK);
    CHECK_EQ_INT(count_files(dir, ".exr"), 1);
    /* the view is released by the step: the next step needs a new one */
    CHECK_EQ_INT(insitu_step(ctx, 2, 0.2), INSITU_ERR_CALL_ORDER);
    insitu_destroy(&ctx);
}

static void create_errors(void)
{
    insitu_context *ctx = (insitu_context *)(uintptr_t)1;
    CHECK_EQ_INT(insitu_create(NULL, &ctx), INSITU_ERR_INVALID_ARGUMENT);
    CHECK(ctx == NULL);
    insitu_desc d = {0};
    CHECK_EQ_INT(insitu_create(&d, NULL), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_EQ_INT(insitu_create(&d, &ctx), INSITU_ERR_INVALID_ARGUMENT);
    CHECK(strstr(insitu_last_error(NULL), "exactly one"));
    d.params_path = "/nonexistent/insitu.ini";
    d.params_text = "[grid]\n";
    CHECK_EQ_INT(insitu_create(&d, &ctx), INSITU_ERR_INVALID_ARGUMENT);
    d.params_text = NULL;
    CHECK_EQ_INT(insitu_create(&d, &ctx), INSITU_ERR_IO);
    CHECK(strstr(insitu_last_error(NULL), "/nonexistent/insitu.ini"));
    CHECK(ctx == NULL);
    /* a params file with an error: the path and line in the message, nothing created */
    fresh_dir("create");
    char path[600];
    snprintf(path, sizeof path, "%s/bad.ini", dir);
    FILE *f = fopen(path, "w");
    fputs("[camera a]\nposition = 0,0,3\nlook_at = 0,0,0\n[grid]\nopacity = lots\n", f);
    fclose(f);
    d.params_path = path;
    log_record lr = {0};
    d.log = logger;
    d.log_user = &lr;
    CHECK_EQ_INT(insitu_create(&d, &ctx), INSITU_ERR_PARAMS);
    char want[700];
    snprintf(want, sizeof want, "%s:5: [grid] opacity", path);
    CHECK_MSG(strstr(insitu_last_error(NULL), want), "'%s'", insitu_last_error(NULL));
    CHECK_EQ_INT(lr.errors, 1);
    d.log_level = (insitu_log_level)9;
    CHECK_EQ_INT(insitu_create(&d, &ctx), INSITU_ERR_INVALID_ARGUMENT);
    CHECK(ctx == NULL);
}

static void result_strings(void)
{
    for (int r = 0; r <= INSITU_ERR_FORKED; ++r) {
        const char *s = insitu_result_string((insitu_result)r);
        CHECK(s && !strncmp(s, "INSITU_", 7));
        for (int q = 0; q < r; ++q)
            CHECK(strcmp(s, insitu_result_string((insitu_result)q)) != 0);
    }
    CHECK(!strcmp(insitu_result_string((insitu_result)999), "unknown insitu_result"));
}

static void version(void)
{
    int a = -1, b = -1, c = -1;
    insitu_version_numbers(&a, &b, &c);
    char buf[64];
    snprintf(buf, sizeof buf, "%d.%d.%d", a, b, c);
    CHECK(!strcmp(buf, insitu_version()));
    insitu_version_numbers(NULL, NULL, NULL);
}

static void dims_overflow(void)
{
    fresh_dir("overflow");
    insitu_context *ctx = make(NULL, NULL);
    if (!ctx)
        return;
    insitu_grid g = small_grid();
    g.dims[0] = g.dims[1] = g.dims[2] = (int64_t)1 << 40;
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_ERR_OVERFLOW);
    CHECK(strstr(insitu_last_error(ctx), "overflow"));
    g.dims[0] = (int64_t)1 << 30;
    g.dims[1] = (int64_t)1 << 30;
    g.dims[2] = 4; /* 2^62 values fit size_t, 2^64 bytes of float do not */
    g.dtype = INSITU_FLOAT64;
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_ERR_OVERFLOW);
    /* and a failed set_grid leaves no grid behind */
    CHECK_EQ_INT(insitu_step(ctx, 0, 0.0), INSITU_ERR_CALL_ORDER);
    insitu_destroy(&ctx);
}

static void frame_files(void)
{
    fresh_dir("frames");
    char text[4096];
    snprintf(text, sizeof text,
             "[output]\ndirectory = %s/sub/dir\npattern = run_{camera}_{step}.exr\nstep_digits = 5\n"
             "pixel_type = float\nlayers = Z\n"
             "[camera front]\nposition = 0.5, 0.5, 3\nlook_at = 0.5, 0.5, 0.5\nwidth = 40\nheight = 30\n"
             "[camera side]\nposition = 3, 0.5, 0.5\nlook_at = 0.5, 0.5, 0.5\nwidth = 20\nheight = 10\norbit = 5\n"
             "[grid]\nopacity = 0:1, 1:8\nrange = 0, 1\n",
             dir);
    insitu_desc d = {0};
    d.params_text = text;
    insitu_context *ctx = NULL;
    CHECK_MSG(insitu_create(&d, &ctx) == INSITU_OK, "%s", insitu_last_error(NULL));
    if (!ctx)
        return;
    insitu_grid g = small_grid();
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    CHECK_EQ_INT(insitu_step(ctx, 42, 1.5), INSITU_OK);
    insitu_step_stats st;
    CHECK_EQ_INT(insitu_get_step_stats(ctx, &st), INSITU_OK);
    CHECK_EQ_INT(st.frames_written, 2);
    CHECK_EQ_INT(st.step, 42);
    char sub[700], path[800];
    snprintf(sub, sizeof sub, "%s/sub/dir", dir);
    CHECK_EQ_INT(count_files(sub, ".exr"), 2);
    CHECK_EQ_INT(count_files(sub, ".tmp"), 0);
    snprintf(path, sizeof path, "%s/run_front_00042.exr", sub);
    insitu__exr_readback rb;
    insitu__msg m;
    CHECK_MSG(insitu__exr_read(path, &rb, &m) == INSITU_OK, "%s", m.text);
    CHECK_EQ_INT(rb.width, 40);
    CHECK_EQ_INT(rb.height, 30);
    CHECK_EQ_INT(rb.step, 42);
    CHECK_NEAR(rb.time, 1.5, 0);
    CHECK(rb.params_text && !strcmp(rb.params_text, text));
    CHECK(rb.camera_name && !strcmp(rb.camera_name, "front"));
    CHECK(insitu__exr_find(&rb, "R") && insitu__exr_find(&rb, "A") && insitu__exr_find(&rb, "Z"));
    const float *A = insitu__exr_find(&rb, "A"), *Z = insitu__exr_find(&rb, "Z");
    /* the centre pixel looks through the slab: opaque-ish, with a depth between the faces */
    int c = 15 * 40 + 20;
    CHECK(A && A[c] > 0.5f);
    CHECK(Z && Z[c] > 2.0f && Z[c] < 3.0f);
    CHECK(A && A[0] < 1e-6f); /* a corner misses the volume */
    CHECK(Z && Z[0] > 1e30f);
    insitu__exr_readback_free(&rb);
    snprintf(path, sizeof path, "%s/run_side_00042.exr", sub);
    CHECK(insitu__exr_read(path, &rb, &m) == INSITU_OK);
    CHECK_EQ_INT(rb.width, 20);
    insitu__exr_readback_free(&rb);
    insitu_destroy(&ctx);
}

static void every_n(void)
{
    fresh_dir("every");
    insitu_context *ctx = make("every = 3", NULL);
    if (!ctx)
        return;
    insitu_grid g = small_grid();
    int rendered = 0;
    for (int s = 0; s < 10; ++s) {
        CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
        CHECK_EQ_INT(insitu_step(ctx, s, s * 0.1), INSITU_OK);
        insitu_step_stats st;
        insitu_get_step_stats(ctx, &st);
        if (st.step == s)
            rendered++;
    }
    CHECK_EQ_INT(rendered, 4);
    CHECK_EQ_INT(count_files(dir, ".exr"), 4);
    char path[700];
    for (int s = 0; s < 10; ++s) {
        snprintf(path, sizeof path, "%s/main_%04d.exr", dir, s);
        CHECK_EQ_INT(access(path, F_OK) == 0, s % 3 == 0);
    }
    /* a step that is not due needs no grid */
    CHECK_EQ_INT(insitu_step(ctx, 10, 1.0), INSITU_OK);
    insitu_destroy(&ctx);
}

static void nan_counted_in_log(void)
{
    fresh_dir("nan");
    log_record lr = {0};
    insitu_context *ctx = make(NULL, &lr);
    if (!ctx)
        return;
    insitu_grid g = small_grid();
    field[5] = NAN;
    field[77] = INFINITY;
    field[99] = -INFINITY;
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    CHECK_EQ_INT(insitu_step(ctx, 0, 0.0), INSITU_OK);
    insitu_step_stats st;
    insitu_get_step_stats(ctx, &st);
    CHECK_EQ_INT(st.grid_invalid, 3);
    CHECK_MSG(strstr(lr.last_warning, "3 NaN/Inf grid values"), "'%s'", lr.last_warning);
    CHECK(lr.infos >= 1);
    CHECK_NEAR(st.grid_range[0], 0.0, 1e-7);
    CHECK_NEAR(st.grid_range[1], 1.0, 1e-7);
    insitu_destroy(&ctx);
}

/* With no EGL vendor at all, create fails with a message naming both platforms. */
static void no_display_message(void)
{
    setenv("__EGL_VENDOR_LIBRARY_FILENAMES", "/nonexistent/insitu_no_vendor.json", 1);
    setenv("__EGL_VENDOR_LIBRARY_DIRS", "/nonexistent", 1);
    fresh_dir("nodisplay");
    char text[1024];
    snprintf(text, sizeof text, "[output]\ndirectory = %s\n[camera a]\nposition = 0,0,3\nlook_at = 0,0,0\n[grid]\n", dir);
    insitu_desc d = {0};
    d.params_text = text;
    insitu_context *ctx = NULL;
    insitu_result r = insitu_create(&d, &ctx);
    printf("create without EGL: %s: %s\n", insitu_result_string(r), insitu_last_error(NULL));
    CHECK_EQ_INT(r, INSITU_ERR_NO_DISPLAY);
    CHECK(ctx == NULL);
    CHECK(strstr(insitu_last_error(NULL), "device platform"));
    CHECK(strstr(insitu_last_error(NULL), "surfaceless"));
    /* the simulation that ignores it goes on: */
    insitu_grid g = small_grid();
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_EQ_INT(insitu_step(ctx, 0, 0.0), INSITU_ERR_INVALID_ARGUMENT);
    /* quality = reference needs no display at all */
    snprintf(text, sizeof text,
             "[output]\ndirectory = %s\n[camera a]\nposition = 0.5,0.5,3\nlook_at = 0.5,0.5,0.5\nwidth = 16\nheight = 12\n"
             "[grid]\n[render]\nquality = reference\nreference_tolerance = 1e-4\n", dir);
    r = insitu_create(&d, &ctx);
    CHECK_MSG(r == INSITU_OK, "%s", insitu_last_error(NULL));
    if (ctx) {
        CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
        CHECK_EQ_INT(insitu_step(ctx, 0, 0.0), INSITU_OK);
        CHECK_EQ_INT(count_files(dir, ".exr"), 1);
        insitu_destroy(&ctx);
    }
}

/* A decimal-comma locale set by the host: the params' numbers still parse ("0.5" is a half),
 * messages and log lines still write "0.5", and the process's locale is as the host left it.
 * de_DE.UTF-8 is taken from the system, else made with localedef into the test's own folder
 * (LOCPATH) from the system's locale sources; the test is skipped, saying why, without them. */
static bool numbers_with_points(const char *s, const char *after)
{
    const char *p = strstr(s, after);
    if (!p)
        return false;
    p += strlen(after);
    while (*p >= '0' && *p <= '9')
        p++;
    return *p == '.';
}

static void locale_decimal_comma(void)
{
    fresh_dir("locale");
    if (!setlocale(LC_ALL, "de_DE.UTF-8")) {
        char locdir[700], cmd[1600];
        snprintf(locdir, sizeof locdir, "%s/locales", INSITU_TEST_TMP);
        mkdir(locdir, 0777);
        snprintf(cmd, sizeof cmd, "localedef -i de_DE -f UTF-8 '%s/de_DE.UTF-8' >/dev/null 2>&1", locdir);
        if (access("/usr/share/i18n/locales/de_DE", R_OK) != 0 || system(cmd) != 0)
            check_skip("no de_DE.UTF-8 locale: `locale -a` lacks it and localedef could not make one from "
                       "/usr/share/i18n/locales (Debian's locales package)");
        setenv("LOCPATH", locdir, 1);
        if (!setlocale(LC_ALL, "de_DE.UTF-8"))
            check_skip("de_DE.UTF-8 made by localedef does not load");
    }
    CHECK_MSG(!strcmp(localeconv()->decimal_point, ","), "decimal point '%s'", localeconv()->decimal_point);
    log_record lr;
    memset(&lr, 0, sizeof lr);
    insitu_context *ctx = make("[camera other]\nposition = 3.25, 0.5, 0.5\nlook_at = 0.5, 0.5, 0.5\nfov = 42.5\n"
                               "width = 8\nheight = 8\n[render]\nstep = 0.75\n", &lr);
    if (!ctx)
        return;
    insitu_grid g = small_grid();
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    CHECK_EQ_INT(insitu_step(ctx, 0, 0.5), INSITU_OK);
    CHECK_MSG(numbers_with_points(lr.last, "upload ") && numbers_with_points(lr.last, "render "), "log line '%s'", lr.last);
    insitu_destroy(&ctx);
    /* a message with a number the library formats */
    char text[1024];
    snprintf(text, sizeof text, "[output]\ndirectory = %s\n[camera c]\nposition = 0,0,3\nlook_at = 0,0,0\n[grid]\n"
             "opacity = 0:0, 1:2.5e20\nopacity_scale = 1e20\n", dir);
    insitu_desc d = {0};
    d.params_text = text;
    CHECK_EQ_INT(insitu_create(&d, &ctx), INSITU_ERR_PARAMS);
    CHECK_MSG(strstr(insitu_last_error(NULL), "got 2.5e+20"), "'%s'", insitu_last_error(NULL));
    /* the host's locale untouched, on this thread and process-wide */
    CHECK_MSG(!strcmp(localeconv()->decimal_point, ","), "decimal point '%s' after insitu", localeconv()->decimal_point);
    CHECK(uselocale((locale_t)0) == LC_GLOBAL_LOCALE);
    const char *now = setlocale(LC_NUMERIC, NULL);
    CHECK_MSG(now && !strcmp(now, "de_DE.UTF-8"), "LC_NUMERIC '%s'", now ? now : "(null)");
    setlocale(LC_ALL, "C");
}

CHECK_MAIN({"locale_decimal_comma", locale_decimal_comma}, {"bad_arguments", bad_arguments}, {"step_before_grid", step_before_grid},
           {"create_errors", create_errors}, {"result_strings", result_strings}, {"version", version},
           {"dims_overflow", dims_overflow}, {"frame_files", frame_files}, {"every_n", every_n},
           {"nan_counted_in_log", nan_counted_in_log}, {"no_display_message", no_display_message})
