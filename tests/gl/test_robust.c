/* test_robust.c -- never hurt the host: bad input, failed create, output failures (missing or
 * unwritable folder, file size limit, full disk), on_error, dtype changes, huge frames. Every
 * failure must come back as a named result with no partial or temporary file, earlier frames
 * byte-identical, and the next step writing again once it can. */
#define _GNU_SOURCE
#include "check.h"
#include "files.h"
#include "util.h"
#include "colormap.h"
#include "transfer.h"
#include "camera.h"
#include "params.h"
#include "scene.h"
#include "gl/renderer.h"
#include "testing.h"
#include "exr_read.h"
#include "scene_util.h"
/* scene_util.h helpers this program does not use */
static void (*const unused_su_[])(void) __attribute__((unused)) = {(void (*)(void))su_compare,
                                                                      (void (*)(void))su_grid};

#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <sched.h>
#include <signal.h>
#include <time.h>
#include <stdint.h>
#include <sys/mount.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

static char dir[512];

static void fresh_dir(const char *name)
{
    snprintf(dir, sizeof dir, "%s/robust_%s_%d", INSITU_TEST_TMP, name, (int)getpid());
    mkdir(INSITU_TEST_TMP, 0777);
    mkdir(dir, 0777);
}

/* A grid + particles scene writing uncompressed float frames of w x h into `out_dir`. */
static insitu_context *make_in(const char *out_dir, int w, int h, const char *extra)
{
    char text[4096];
    snprintf(text, sizeof text,
             "[output]\ndirectory = %s\npattern = f_{step}.exr\nstep_digits = 4\npixel_type = float\n"
             "compression = none\n%s\n"
             "[camera main]\nposition = 0.5, 0.5, 3\nlook_at = 0.5, 0.5, 0.5\nwidth = %d\nheight = %d\n"
             "[grid]\nopacity = 0:0, 1:8\n[particles]\nsigma = 40\n",
             out_dir, extra ? extra : "", w, h);
    insitu_desc d = {0};
    d.params_text = text;
    d.params_name = "robust.ini";
    insitu_context *ctx = NULL;
    insitu_result r = insitu_create(&d, &ctx);
    CHECK_MSG(r == INSITU_OK, "%s", insitu_last_error(NULL));
    return ctx;
}

/* make_in's params, created without checking: the result, *out (NULL on failure). */
static insitu_result try_make_in(const char *out_dir, int w, int h, const char *extra, insitu_context **out)
{
    char text[4096];
    snprintf(text, sizeof text,
             "[output]\ndirectory = %s\npattern = f_{step}.exr\nstep_digits = 4\npixel_type = float\n"
             "compression = none\n%s\n"
             "[camera main]\nposition = 0.5, 0.5, 3\nlook_at = 0.5, 0.5, 0.5\nwidth = %d\nheight = %d\n"
             "[grid]\nopacity = 0:0, 1:8\n[particles]\nsigma = 40\n",
             out_dir, extra ? extra : "", w, h);
    insitu_desc d = {0};
    d.params_text = text;
    d.params_name = "robust.ini";
    *out = NULL;
    return insitu_create(&d, out);
}

static insitu_context *fork_ctx;
static float field[16 * 16 * 16];
static double field64[16 * 16 * 16];
static double px_[64], py_[64], pz_[64];

static insitu_grid small_grid(void)
{
    for (int i = 0; i < 16 * 16 * 16; ++i)
        field[i] = (float)(i % 16) / 16.0f;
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

static insitu_particles some_particles(size_t n)
{
    for (size_t i = 0; i < n && i < 64; ++i) {
        px_[i] = 0.2 + 0.6 * (double)((i * 37) % 64) / 64.0;
        py_[i] = 0.2 + 0.6 * (double)((i * 11) % 64) / 64.0;
        pz_[i] = 0.2 + 0.6 * (double)((i * 23) % 64) / 64.0;
    }
    insitu_particles p;
    memset(&p, 0, sizeof p);
    p.count = n;
    p.position_dtype = INSITU_FLOAT64;
    p.x = px_;
    p.y = py_;
    p.z = pz_;
    p.constant_radius = 0.05;
    return p;
}

/* set_grid + set_particles + step */
static insitu_result full_step(insitu_context *ctx, int64_t step)
{
    insitu_grid g = small_grid();
    insitu_particles p = some_particles(40);
    insitu_result r = insitu_set_grid(ctx, &g);
    if (r != INSITU_OK)
        return r;
    if ((r = insitu_set_particles(ctx, &p)) != INSITU_OK)
        return r;
    return insitu_step(ctx, step, 0.1 * (double)step);
}

static void frame_path(char *out, size_t n, const char *d, int step)
{
    snprintf(out, n, "%s/f_%04d.exr", d, step);
}

/* Runs fn in a child process and checks that it exited with status 0 (its CHECKs passed). */
static void in_child(void (*fn)(void))
{
    fflush(NULL);
    pid_t pid = fork();
    CHECK(pid >= 0);
    if (pid == 0) {
        fn();
        fflush(NULL);
        _exit(check_failures ? 1 : 0);
    }
    int status = 0;
    if (pid > 0) {
        CHECK(waitpid(pid, &status, 0) == pid);
        CHECK_MSG(WIFEXITED(status) && WEXITSTATUS(status) == 0,
                  "child: %s %d", WIFSIGNALED(status) ? "killed by signal" : "exit status",
                  WIFSIGNALED(status) ? WTERMSIG(status) : WEXITSTATUS(status));
    }
}

/* After a failed create every call answers with a result and does nothing. */
static void after_failed_create(void)
{
    insitu_desc d = {0};
    d.params_text = "[output]\nevery = 0\n[camera a]\nposition = 0,0,3\nlook_at = 0,0,0\n[grid]\n";
    d.params_name = "broken.ini";
    insitu_context *ctx = (insitu_context *)(uintptr_t)0x10;
    CHECK_EQ_INT(insitu_create(&d, &ctx), INSITU_ERR_PARAMS);
    CHECK(ctx == NULL);
    char msg[2048];
    snprintf(msg, sizeof msg, "%s", insitu_last_error(NULL));
    CHECK_MSG(strstr(msg, "broken.ini:2: [output] every"), "'%s'", msg);
    insitu_grid g = small_grid();
    insitu_particles p = some_particles(4);
    insitu_step_stats st;
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_EQ_INT(insitu_step(ctx, 0, 0.0), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_EQ_INT(insitu_get_step_stats(ctx, &st), INSITU_ERR_INVALID_ARGUMENT);
    insitu_destroy(&ctx);
    insitu_destroy(&ctx);
    /* the create message survives the calls that did nothing */
    CHECK(!strcmp(insitu_last_error(NULL), msg));
    /* an empty params text and one with no layer */
    d.params_text = "";
    CHECK_EQ_INT(insitu_create(&d, &ctx), INSITU_ERR_PARAMS);
    d.params_text = "[camera a]\nposition = 0,0,3\nlook_at = 0,0,0\n";
    CHECK_EQ_INT(insitu_create(&d, &ctx), INSITU_ERR_PARAMS);
    CHECK(ctx == NULL);
    /* and after destroy the handle is NULL, so later calls are harmless too */
    fresh_dir("destroyed");
    ctx = make_in(dir, 8, 8, NULL);
    insitu_destroy(&ctx);
    CHECK(ctx == NULL);
    CHECK_EQ_INT(insitu_step(ctx, 0, 0.0), INSITU_ERR_INVALID_ARGUMENT);
}

/* Particle arguments beyond test_api's: overflowing strides, attributes, bad values. */
static void particle_arguments(void)
{
    fresh_dir("pargs");
    insitu_context *ctx = make_in(dir, 8, 8, NULL);
    if (!ctx)
        return;
    float r4[4] = {0.1f, 0.1f, 0.1f, 0.1f};
    insitu_particles p = some_particles(4);
    p.radius = r4;
    p.radius_dtype = (insitu_dtype)5;
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_ERR_INVALID_ARGUMENT);
    CHECK(strstr(insitu_last_error(ctx), "radius_dtype"));
    p.radius_dtype = INSITU_FLOAT32;
    p.count = SIZE_MAX / 2;
    p.radius_stride = 16;
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_ERR_OVERFLOW);
    p = some_particles(4);
    p.constant_radius = INFINITY;
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_ERR_INVALID_ARGUMENT);
    p.constant_radius = -1;
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_ERR_INVALID_ARGUMENT);
    p = some_particles(4);
    insitu_attribute a = {"mass", INSITU_FLOAT32, r4, 0};
    p.attribute_count = 1;
    p.attributes = &a;
    a.name = "";
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_ERR_INVALID_ARGUMENT);
    CHECK(strstr(insitu_last_error(ctx), "no name"));
    a.name = "mass";
    a.dtype = (insitu_dtype)0;
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_ERR_INVALID_ARGUMENT);
    CHECK(strstr(insitu_last_error(ctx), "bad dtype"));
    a.dtype = INSITU_FLOAT32;
    a.values = NULL;
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_ERR_INVALID_ARGUMENT);
    CHECK(strstr(insitu_last_error(ctx), "values is NULL"));
    a.values = r4;
    a.stride = SIZE_MAX / 2;
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_ERR_OVERFLOW);
    a.stride = 0;
    /* xyz interleaved with a stride whose product overflows */
    insitu_particles q;
    memset(&q, 0, sizeof q);
    q.count = SIZE_MAX / 8;
    q.position_dtype = INSITU_FLOAT64;
    q.xyz = px_;
    q.stride = 64;
    q.constant_radius = 1;
    CHECK_EQ_INT(insitu_set_particles(ctx, &q), INSITU_ERR_OVERFLOW);
    /* a failed set_particles forgets the previous particles */
    insitu_grid g = small_grid();
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    CHECK_EQ_INT(insitu_step(ctx, 0, 0.0), INSITU_ERR_CALL_ORDER);
    CHECK(strstr(insitu_last_error(ctx), "insitu_set_particles"));
    /* count 0 with no arrays is a valid "no particles this step" */
    memset(&q, 0, sizeof q);
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    CHECK_EQ_INT(insitu_set_particles(ctx, &q), INSITU_OK);
    CHECK_EQ_INT(insitu_step(ctx, 1, 0.0), INSITU_OK);
    /* a NaN position or radius is found at step time: an error for that step only */
    p = some_particles(4);
    px_[2] = NAN;
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_OK);
    CHECK_EQ_INT(insitu_step(ctx, 2, 0.0), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_MSG(strstr(insitu_last_error(ctx), "particle 2"), "'%s'", insitu_last_error(ctx));
    /* a bad radius is refused by insitu_set_particles itself, as the header says */
    r4[1] = -0.5f;
    p = some_particles(4);
    p.radius = r4;
    p.radius_dtype = INSITU_FLOAT32;
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_MSG(strstr(insitu_last_error(ctx), "insitu_set_particles: radius[1] = -0.5"), "'%s'", insitu_last_error(ctx));
    CHECK_EQ_INT(insitu_step(ctx, 3, 0.0), INSITU_ERR_CALL_ORDER);
    /* one changed in the borrowed array after the hand-over is still found at the step */
    r4[1] = 0.1f;
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_OK);
    r4[1] = -0.5f;
    CHECK_EQ_INT(insitu_step(ctx, 3, 0.0), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_MSG(strstr(insitu_last_error(ctx), "particle 1: radius"), "'%s'", insitu_last_error(ctx));
    char path[700];
    frame_path(path, sizeof path, dir, 1);
    CHECK_EQ_INT(access(path, F_OK), 0);
    CHECK_EQ_INT(count_files(dir, NULL), 1);
    CHECK_EQ_INT(full_step(ctx, 4), INSITU_OK);
    CHECK_EQ_INT(count_files(dir, ".exr"), 2);
    insitu_destroy(&ctx);
}

/* The dtype is per step: the same pointer may hold float one step and double the next. */
static void dtype_changes(void)
{
    fresh_dir("dtype");
    insitu_context *ctx = make_in(dir, 24, 24, NULL);
    if (!ctx)
        return;
    /* one buffer, big enough for either type */
    void *buf = field64;
    insitu_grid g = small_grid();
    insitu_particles p = some_particles(16);
    /* positions a float holds exactly, so both steps see the same particles */
    for (int i = 0; i < 16; ++i) {
        px_[i] = (float)px_[i];
        py_[i] = (float)py_[i];
        pz_[i] = (float)pz_[i];
    }
    float *f32 = buf;
    for (int i = 0; i < 4096; ++i)
        f32[i] = (float)(i % 16) / 16.0f;
    g.values = buf;
    g.dtype = INSITU_FLOAT32;
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_OK);
    CHECK_EQ_INT(insitu_step(ctx, 0, 0.0), INSITU_OK);
    double *f64 = buf;
    for (int i = 0; i < 4096; ++i)
        f64[i] = (double)(i % 16) / 16.0;
    g.dtype = INSITU_FLOAT64;
    /* and the particle positions switch to float at the same pointers */
    float fx[16], fy[16], fz[16];
    for (int i = 0; i < 16; ++i) {
        fx[i] = (float)px_[i];
        fy[i] = (float)py_[i];
        fz[i] = (float)pz_[i];
        CHECK((double)fx[i] == px_[i] && (double)fy[i] == py_[i] && (double)fz[i] == pz_[i]);
    }
    memcpy(px_, fx, sizeof fx);
    memcpy(py_, fy, sizeof fy);
    memcpy(pz_, fz, sizeof fz);
    p.position_dtype = INSITU_FLOAT32;
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_OK);
    CHECK_EQ_INT(insitu_step(ctx, 1, 0.0), INSITU_OK);
    insitu_step_stats st;
    CHECK_EQ_INT(insitu_get_step_stats(ctx, &st), INSITU_OK);
    CHECK_NEAR(st.grid_range[1], 15.0 / 16.0, 0);
    char a[700], b[700];
    frame_path(a, sizeof a, dir, 0);
    frame_path(b, sizeof b, dir, 1);
    insitu__exr_readback ra, rb;
    insitu__msg m;
    if (insitu__exr_read(a, &ra, &m) == INSITU_OK) {
        if (insitu__exr_read(b, &rb, &m) == INSITU_OK) {
            double maxd = 0, suma = 0;
            const char *ch[4] = {"R", "G", "B", "A"};
            for (int c = 0; c < 4; ++c) {
                const float *x = insitu__exr_find(&ra, ch[c]), *y = insitu__exr_find(&rb, ch[c]);
                CHECK(x && y);
                for (int i = 0; x && y && i < 24 * 24; ++i) {
                    maxd = fmax(maxd, fabs((double)x[i] - y[i]));
                    suma += x[i];
                }
            }
            /* the same values in either type: the same picture */
            CHECK_NEAR(maxd, 0.0, 1e-6);
            CHECK(suma > 1.0);
            insitu__exr_readback_free(&rb);
        } else {
            CHECK_MSG(0, "%s", m.text);
        }
        insitu__exr_readback_free(&ra);
    } else {
        CHECK_MSG(0, "%s", m.text);
    }
    /* a dtype that is neither type is refused, and forgets the grid set before it */
    const int bad[4] = {0, 3, -1, 0x7fffffff};
    for (int i = 0; i < 4; ++i) {
        insitu_grid ok = small_grid();
        CHECK_EQ_INT(insitu_set_grid(ctx, &ok), INSITU_OK);
        g.dtype = (insitu_dtype)bad[i];
        CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_ERR_INVALID_ARGUMENT);
        CHECK(strstr(insitu_last_error(ctx), "dtype"));
        p.position_dtype = (insitu_dtype)bad[i];
        CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_ERR_INVALID_ARGUMENT);
        CHECK(strstr(insitu_last_error(ctx), "position_dtype"));
        CHECK_EQ_INT(insitu_step(ctx, 2 + i, 0.0), INSITU_ERR_CALL_ORDER);
    }
    CHECK_EQ_INT(count_files(dir, NULL), 2);
    insitu_destroy(&ctx);
}

/* The output folder disappears mid-run: an error for the frame, the next step after it is
 * back writes again, earlier frames untouched. */
static void folder_missing_at_step(void)
{
    fresh_dir("missing");
    char out[700];
    snprintf(out, sizeof out, "%s/out", dir);
    insitu_context *ctx = make_in(out, 16, 16, NULL);
    if (!ctx)
        return;
    CHECK_EQ_INT(full_step(ctx, 1), INSITU_OK);
    char f1[800], f2[800], f3[800];
    frame_path(f1, sizeof f1, out, 1);
    frame_path(f2, sizeof f2, out, 2);
    frame_path(f3, sizeof f3, out, 3);
    size_t n1 = 0;
    unsigned char *b1 = slurp(f1, &n1);
    CHECK(b1 && n1 > 0);
    /* moved away (a user cleaning up), then gone */
    char moved[800];
    snprintf(moved, sizeof moved, "%s/moved", dir);
    CHECK(rename(out, moved) == 0);
    insitu_result r = full_step(ctx, 2);
    CHECK_EQ_INT(r, INSITU_ERR_IO);
    CHECK_MSG(strstr(insitu_last_error(ctx), "step 2") && strstr(insitu_last_error(ctx), strerror(ENOENT)),
              "'%s'", insitu_last_error(ctx));
    CHECK(access(out, F_OK) != 0);
    insitu_step_stats st;
    insitu_get_step_stats(ctx, &st);
    CHECK_EQ_INT(st.step, 2);
    CHECK_EQ_INT(st.frames_written, 0);
    /* back: the next step writes (on_error = skip_frame is the default) */
    CHECK(rename(moved, out) == 0);
    CHECK_EQ_INT(full_step(ctx, 3), INSITU_OK);
    CHECK_EQ_INT(access(f3, F_OK), 0);
    CHECK(access(f2, F_OK) != 0);
    CHECK(same_bytes(b1, n1, f1));
    CHECK_EQ_INT(count_files(out, NULL), 2);
    free(b1);
    insitu_destroy(&ctx);
}

/* The output folder's path runs through a regular file: it cannot be created, create still
 * succeeds (the simulation may fix it later) and each step reports the cause. */
static void folder_not_creatable(void)
{
    fresh_dir("notdir");
    char file[700], out[800];
    snprintf(file, sizeof file, "%s/plainfile", dir);
    FILE *f = fopen(file, "w");
    CHECK(f != NULL);
    if (f) {
        fputs("not a folder\n", f);
        fclose(f);
    }
    snprintf(out, sizeof out, "%s/frames", file);
    insitu_context *ctx = make_in(out, 8, 8, NULL);
    if (!ctx)
        return;
    for (int s = 0; s < 3; ++s) {
        CHECK_EQ_INT(full_step(ctx, s), INSITU_ERR_IO);
        CHECK_MSG(strstr(insitu_last_error(ctx), strerror(ENOTDIR)), "'%s'", insitu_last_error(ctx));
    }
    CHECK_EQ_INT(count_files(dir, NULL), 1);
    insitu_destroy(&ctx);
}

/* A folder the process may not write to (as root, the child drops to nobody first). */
static void unwritable_child(void)
{
    if (geteuid() == 0) {
        if (setgid(65534) != 0 || setuid(65534) != 0) {
            CHECK_MSG(0, "cannot drop to uid 65534: %s", strerror(errno));
            return;
        }
    }
    char out[700];
    snprintf(out, sizeof out, "%s/ro", dir);
    CHECK_MSG(access(out, W_OK) != 0, "%s is writable", out);
    insitu_context *ctx = make_in(out, 8, 8, NULL);
    if (!ctx)
        return;
    CHECK_EQ_INT(full_step(ctx, 1), INSITU_ERR_IO);
    CHECK_MSG(strstr(insitu_last_error(ctx), strerror(EACCES)), "'%s'", insitu_last_error(ctx));
    CHECK_EQ_INT(full_step(ctx, 2), INSITU_ERR_IO);
    insitu_destroy(&ctx);
}

static void folder_not_writable(void)
{
    fresh_dir("readonly");
    char out[700];
    snprintf(out, sizeof out, "%s/ro", dir);
    CHECK(mkdir(out, 0777) == 0);
    CHECK(chmod(out, 0555) == 0);
    chmod(dir, 0777);
    in_child(unwritable_child);
    CHECK_EQ_INT(count_files(out, NULL), 0);
    chmod(out, 0777);
}

/* The file size limit (RLIMIT_FSIZE, EFBIG) through insitu_step, in a child. */
static void fsize_child(void)
{
    signal(SIGXFSZ, SIG_IGN); /* what a simulation that writes big files does */
    insitu_context *ctx = make_in(dir, 64, 64, NULL);
    if (!ctx)
        return;
    CHECK_EQ_INT(full_step(ctx, 1), INSITU_OK);
    char f1[700], f2[700], f3[700];
    frame_path(f1, sizeof f1, dir, 1);
    frame_path(f2, sizeof f2, dir, 2);
    frame_path(f3, sizeof f3, dir, 3);
    size_t n1 = 0;
    unsigned char *b1 = slurp(f1, &n1);
    CHECK_MSG(n1 > 64 * 64 * 16, "frame of %zu bytes", n1);
    struct rlimit old, rl;
    CHECK(getrlimit(RLIMIT_FSIZE, &old) == 0);
    rl = old;
    rl.rlim_cur = 20000;
    CHECK(setrlimit(RLIMIT_FSIZE, &rl) == 0);
    CHECK_EQ_INT(full_step(ctx, 2), INSITU_ERR_IO);
    CHECK_MSG(strstr(insitu_last_error(ctx), strerror(EFBIG)) && strstr(insitu_last_error(ctx), "step 2"), "'%s'",
              insitu_last_error(ctx));
    CHECK(access(f2, F_OK) != 0);
    CHECK_EQ_INT(count_files(dir, ".tmp"), 0);
    CHECK_EQ_INT(count_files(dir, NULL), 1);
    CHECK(same_bytes(b1, n1, f1));
    /* the limit lifted: the next step writes again */
    CHECK(setrlimit(RLIMIT_FSIZE, &old) == 0);
    CHECK_EQ_INT(full_step(ctx, 3), INSITU_OK);
    CHECK_EQ_INT(access(f3, F_OK), 0);
    CHECK_EQ_INT(count_files(dir, NULL), 2);
    CHECK(same_bytes(b1, n1, f1));
    free(b1);
    insitu_destroy(&ctx);
}

static void file_size_limit(void)
{
    fresh_dir("fsize");
    in_child(fsize_child);
}

/* The issue's reproducer: SIGXFSZ at its default action (which ends the process), a 256x256
 * uncompressed frame over a 40960-byte RLIMIT_FSIZE. The step fails with EFBIG named, leaves
 * no temporary file, and the process lives on with its disposition, signal mask and pending
 * set as they were. A SIGXFSZ the simulation had pending before stays pending. */
static void fsize_default_child(void)
{
    struct sigaction dfl, before, after;
    memset(&dfl, 0, sizeof dfl);
    dfl.sa_handler = SIG_DFL;
    sigemptyset(&dfl.sa_mask);
    CHECK(sigaction(SIGXFSZ, &dfl, NULL) == 0);
    CHECK(sigaction(SIGXFSZ, NULL, &before) == 0);
    sigset_t mask_before, mask_after, pend;
    CHECK(pthread_sigmask(SIG_SETMASK, NULL, &mask_before) == 0);
    insitu_context *ctx = make_in(dir, 256, 256, NULL);
    if (!ctx)
        return;
    struct rlimit old, rl;
    CHECK(getrlimit(RLIMIT_FSIZE, &old) == 0);
    rl = old;
    rl.rlim_cur = 40960;
    CHECK(setrlimit(RLIMIT_FSIZE, &rl) == 0);
    char f1[700];
    frame_path(f1, sizeof f1, dir, 1);
    CHECK_EQ_INT(full_step(ctx, 1), INSITU_ERR_IO);
    CHECK_MSG(strstr(insitu_last_error(ctx), strerror(EFBIG)), "'%s'", insitu_last_error(ctx));
    CHECK(access(f1, F_OK) != 0);
    CHECK_EQ_INT(count_files(dir, ".tmp"), 0);
    CHECK_EQ_INT(count_files(dir, NULL), 0);
    CHECK(sigaction(SIGXFSZ, NULL, &after) == 0);
    CHECK(after.sa_handler == SIG_DFL && before.sa_handler == SIG_DFL);
    CHECK(pthread_sigmask(SIG_SETMASK, NULL, &mask_after) == 0);
    CHECK_EQ_INT(sigismember(&mask_after, SIGXFSZ), sigismember(&mask_before, SIGXFSZ));
    CHECK(sigpending(&pend) == 0);
    CHECK_EQ_INT(sigismember(&pend, SIGXFSZ), 0);
    /* again with SIGXFSZ blocked by the simulation and one already pending: still no death,
     * and its own pending signal is not taken from it */
    sigset_t xs;
    sigemptyset(&xs);
    sigaddset(&xs, SIGXFSZ);
    CHECK(pthread_sigmask(SIG_BLOCK, &xs, NULL) == 0);
    CHECK(raise(SIGXFSZ) == 0);
    CHECK_EQ_INT(full_step(ctx, 2), INSITU_ERR_IO);
    CHECK_EQ_INT(count_files(dir, NULL), 0);
    CHECK(sigpending(&pend) == 0);
    CHECK_EQ_INT(sigismember(&pend, SIGXFSZ), 1);
    const struct timespec zero = {0, 0};
    CHECK_EQ_INT(sigtimedwait(&xs, NULL, &zero), SIGXFSZ);
    CHECK(pthread_sigmask(SIG_UNBLOCK, &xs, NULL) == 0);
    /* the limit lifted: the next step writes again */
    CHECK(setrlimit(RLIMIT_FSIZE, &old) == 0);
    CHECK_EQ_INT(full_step(ctx, 3), INSITU_OK);
    CHECK_EQ_INT(count_files(dir, NULL), 1);
    insitu_destroy(&ctx);
}

static void file_size_limit_default_signal(void)
{
    fresh_dir("fsize_dfl");
    in_child(fsize_default_child);
}

/* A full disk (ENOSPC) on a small tmpfs, mounted in a private mount namespace of a child so
 * that nothing outlives the test. */
static void disk_full_child(void)
{
    char mnt[700];
    snprintf(mnt, sizeof mnt, "%s/tmpfs", dir);
    CHECK(mkdir(mnt, 0777) == 0);
    int err = mount_small_tmpfs(mnt);
    if (err != 0) {
        printf("disk_full: cannot mount a tmpfs here (%s)\n", strerror(err));
        fflush(stdout);
        _exit(77);
    }
    insitu_context *ctx = make_in(mnt, 64, 64, NULL);
    if (ctx) {
        CHECK_EQ_INT(full_step(ctx, 1), INSITU_OK);
        char f1[800], f2[800], f3[800], filler[800];
        frame_path(f1, sizeof f1, mnt, 1);
        frame_path(f2, sizeof f2, mnt, 2);
        frame_path(f3, sizeof f3, mnt, 3);
        size_t n1 = 0;
        unsigned char *b1 = slurp(f1, &n1);
        CHECK(b1 && n1 > 64 * 64 * 16);
        /* fill the disk, leaving less than a frame */
        snprintf(filler, sizeof filler, "%s/filler", mnt);
        int fd = open(filler, O_WRONLY | O_CREAT | O_TRUNC, 0666);
        CHECK(fd >= 0);
        static char block[4096];
        size_t filled = 0;
        while (fd >= 0 && write(fd, block, sizeof block) == (ssize_t)sizeof block)
            filled += sizeof block;
        if (fd >= 0)
            close(fd);
        CHECK(filled > 0);
        CHECK_EQ_INT(full_step(ctx, 2), INSITU_ERR_IO);
        CHECK_MSG(strstr(insitu_last_error(ctx), strerror(ENOSPC)), "'%s'", insitu_last_error(ctx));
        CHECK(access(f2, F_OK) != 0);
        CHECK_EQ_INT(count_files(mnt, ".tmp"), 0);
        CHECK_EQ_INT(count_files(mnt, NULL), 2);
        CHECK(same_bytes(b1, n1, f1));
        /* still full: still an error, still nothing left behind */
        CHECK_EQ_INT(full_step(ctx, 2), INSITU_ERR_IO);
        CHECK_EQ_INT(count_files(mnt, NULL), 2);
        /* space again */
        CHECK(unlink(filler) == 0);
        CHECK_EQ_INT(full_step(ctx, 3), INSITU_OK);
        CHECK_EQ_INT(access(f3, F_OK), 0);
        CHECK(same_bytes(b1, n1, f1));
        CHECK_EQ_INT(count_files(mnt, NULL), 2);
        free(b1);
        insitu_destroy(&ctx);
    }
    umount(mnt);
}

static void disk_full(void)
{
    fresh_dir("diskfull");
    fflush(NULL);
    pid_t pid = fork();
    CHECK(pid >= 0);
    if (pid == 0) {
        disk_full_child();
        fflush(NULL);
        _exit(check_failures ? 1 : 0);
    }
    int status = 0;
    CHECK(waitpid(pid, &status, 0) == pid);
    if (WIFEXITED(status) && WEXITSTATUS(status) == 77)
        check_skip("no permission to mount a tmpfs (needs CAP_SYS_ADMIN); file_size_limit covers the "
                   "write error path");
    CHECK_MSG(WIFEXITED(status) && WEXITSTATUS(status) == 0, "child status %d", status);
}

/* on_error = disable: the first failure turns the context off; every later call says so and
 * touches nothing. skip_frame (the default) tries again at the next step. */
static void on_error_disable(void)
{
    fresh_dir("disable");
    char out[700];
    snprintf(out, sizeof out, "%s/out", dir);
    insitu_context *ctx = make_in(out, 8, 8, "on_error = disable");
    if (!ctx)
        return;
    CHECK_EQ_INT(full_step(ctx, 0), INSITU_OK);
    char moved[800];
    snprintf(moved, sizeof moved, "%s/moved", dir);
    CHECK(rename(out, moved) == 0);
    CHECK_EQ_INT(full_step(ctx, 1), INSITU_ERR_IO);
    CHECK(rename(moved, out) == 0);
    insitu_grid g = small_grid();
    insitu_particles p = some_particles(4);
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_ERR_DISABLED);
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_ERR_DISABLED);
    CHECK_EQ_INT(insitu_step(ctx, 2, 0.0), INSITU_ERR_DISABLED);
    CHECK_EQ_INT(insitu_step(ctx, 3, 0.0), INSITU_ERR_DISABLED);
    insitu_step_stats st;
    CHECK_EQ_INT(insitu_get_step_stats(ctx, &st), INSITU_OK);
    CHECK_EQ_INT(st.step, 1);
    CHECK_EQ_INT(count_files(out, NULL), 1);
    insitu_destroy(&ctx);
    /* a call-order error disables too */
    ctx = make_in(out, 8, 8, "on_error = disable");
    if (!ctx)
        return;
    CHECK_EQ_INT(insitu_step(ctx, 10, 0.0), INSITU_ERR_CALL_ORDER);
    CHECK_EQ_INT(full_step(ctx, 11), INSITU_ERR_DISABLED);
    CHECK_EQ_INT(count_files(out, NULL), 1);
    insitu_destroy(&ctx);
    /* skip_frame: the same failure, then frames again */
    ctx = make_in(out, 8, 8, "on_error = skip_frame");
    if (!ctx)
        return;
    CHECK_EQ_INT(insitu_step(ctx, 20, 0.0), INSITU_ERR_CALL_ORDER);
    CHECK_EQ_INT(full_step(ctx, 21), INSITU_OK);
    CHECK_EQ_INT(count_files(out, NULL), 2);
    insitu_destroy(&ctx);
}

/* EGL and GL failures (testing.h, insitu__fault): a context the driver refuses fails create
 * with INSITU_ERR_NO_DISPLAY naming the cause; a shader that does not compile or link and GL
 * out of memory fail that step with INSITU_ERR_GL naming the stage, leave no file, and then
 * (skip_frame) the next step renders again or (disable) every later call is refused. */
static void gl_faults(void)
{
    fresh_dir("glfaults");
    /* a context that works, so the refused one below is refused by the driver, on a display
     * another context uses (which must survive it) */
    char keep_dir[700];
    snprintf(keep_dir, sizeof keep_dir, "%s/keep", dir);
    insitu_context *keep = make_in(keep_dir, 8, 8, NULL);
    if (!keep)
        return;
    CHECK_EQ_INT(full_step(keep, 0), INSITU_OK);

    insitu__set_fault(INSITU__FAULT_CONTEXT_REFUSED);
    char text[1024];
    snprintf(text, sizeof text, "[output]\ndirectory = %s/refused\n[camera a]\nposition = 0,0,3\nlook_at = 0,0,0\n[grid]\n",
             dir);
    insitu_desc d = {0};
    d.params_text = text;
    insitu_context *ctx = NULL;
    CHECK_EQ_INT(insitu_create(&d, &ctx), INSITU_ERR_NO_DISPLAY);
    CHECK(ctx == NULL);
    printf("context refused: %s\n", insitu_last_error(NULL));
    CHECK_MSG(strstr(insitu_last_error(NULL), "no OpenGL 4.5 core context (EGL_BAD"), "'%s'", insitu_last_error(NULL));
    /* GL out of memory while create sets up the renderer */
    insitu__set_fault(INSITU__FAULT_GL_OUT_OF_MEMORY);
    CHECK_EQ_INT(insitu_create(&d, &ctx), INSITU_ERR_GL);
    CHECK(ctx == NULL);
    CHECK_MSG(strstr(insitu_last_error(NULL), "out of memory (GL_OUT_OF_MEMORY)"), "'%s'", insitu_last_error(NULL));
    insitu__set_fault(INSITU__FAULT_NONE);
    CHECK_EQ_INT(full_step(keep, 1), INSITU_OK);
    CHECK_EQ_INT(count_files(keep_dir, ".exr"), 2);
    insitu_destroy(&keep);

    static const struct {
        insitu__fault fault;
        const char *needle;
    } step_faults[] = {
        {INSITU__FAULT_SHADER_COMPILE, "fragment shader does not compile"},
        {INSITU__FAULT_SHADER_LINK, "raycast program does not link"},
        {INSITU__FAULT_GL_OUT_OF_MEMORY, "out of memory (GL_OUT_OF_MEMORY)"},
    };
    for (int k = 0; k < 3; ++k) {
        for (int disable = 0; disable < 2; ++disable) {
            char out[800];
            snprintf(out, sizeof out, "%s/fault%d_%d", dir, k, disable);
            ctx = make_in(out, 16, 16, disable ? "on_error = disable" : NULL);
            if (!ctx)
                return;
            insitu__set_fault(step_faults[k].fault);
            CHECK_EQ_INT(full_step(ctx, 1), INSITU_ERR_GL);
            CHECK_MSG(strstr(insitu_last_error(ctx), step_faults[k].needle) && strstr(insitu_last_error(ctx), "step 1"),
                      "fault %d: '%s'", k, insitu_last_error(ctx));
            if (!disable)
                printf("fault %d: %s\n", k, insitu_last_error(ctx));
            CHECK_EQ_INT(count_files(out, NULL), 0);
            insitu__set_fault(INSITU__FAULT_NONE);
            /* the driver is fine again */
            CHECK_EQ_INT(full_step(ctx, 2), disable ? INSITU_ERR_DISABLED : INSITU_OK);
            CHECK_EQ_INT(full_step(ctx, 3), disable ? INSITU_ERR_DISABLED : INSITU_OK);
            CHECK_EQ_INT(count_files(out, ".exr"), disable ? 0 : 2);
            if (!disable) {
                /* and the frames after the failure are what a context that never failed makes */
                char clean_dir[800], a[900], b[900];
                snprintf(clean_dir, sizeof clean_dir, "%s/clean%d", dir, k);
                insitu_context *clean = make_in(clean_dir, 16, 16, NULL);
                if (clean) {
                    CHECK_EQ_INT(full_step(clean, 3), INSITU_OK);
                    frame_path(a, sizeof a, out, 3);
                    frame_path(b, sizeof b, clean_dir, 3);
                    insitu__exr_readback ra, rb;
                    insitu__msg m;
                    if (insitu__exr_read(a, &ra, &m) == INSITU_OK) {
                        if (insitu__exr_read(b, &rb, &m) == INSITU_OK) {
                            double maxd = 0;
                            const float *x = insitu__exr_find(&ra, "A"), *y = insitu__exr_find(&rb, "A");
                            CHECK(x && y);
                            for (int i = 0; x && y && i < 16 * 16; ++i)
                                maxd = fmax(maxd, fabs((double)x[i] - y[i]));
                            CHECK_NEAR(maxd, 0.0, 0.0);
                            insitu__exr_readback_free(&rb);
                        }
                        insitu__exr_readback_free(&ra);
                    }
                    insitu_destroy(&clean);
                }
            }
            insitu_destroy(&ctx);
        }
    }
}

/* One full grid + particles render with every layer, created and destroyed: the program
 * CTest's valgrind.render runs under memcheck (tests/cmake/robust.cmake). */
static void render_once(void)
{
    fresh_dir("once");
    insitu_context *ctx = make_in(dir, 24, 16, "layers = Z, grid, points");
    if (!ctx)
        return;
    float temp[40];
    for (int i = 0; i < 40; ++i)
        temp[i] = (float)i;
    insitu_grid g = small_grid();
    insitu_particles p = some_particles(40);
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_OK);
    CHECK_EQ_INT(insitu_step(ctx, 1, 0.5), INSITU_OK);
    /* a second step with fewer particles, interleaved float positions and an attribute, so
     * buffers are reused and re-sized */
    float xyz[3 * 20];
    for (int i = 0; i < 20; ++i) {
        xyz[3 * i] = (float)px_[i];
        xyz[3 * i + 1] = (float)py_[i];
        xyz[3 * i + 2] = (float)pz_[i];
    }
    insitu_particles q;
    memset(&q, 0, sizeof q);
    q.count = 20;
    q.position_dtype = INSITU_FLOAT32;
    q.xyz = xyz;
    q.constant_radius = 0.07;
    insitu_attribute at = {"temperature", INSITU_FLOAT32, temp, 0};
    q.attribute_count = 1;
    q.attributes = &at;
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    CHECK_EQ_INT(insitu_set_particles(ctx, &q), INSITU_OK);
    CHECK_EQ_INT(insitu_step(ctx, 2, 1.0), INSITU_OK);
    insitu_step_stats st;
    CHECK_EQ_INT(insitu_get_step_stats(ctx, &st), INSITU_OK);
    CHECK_EQ_INT(st.frames_written, 1);
    insitu_destroy(&ctx);
    char path[700];
    frame_path(path, sizeof path, dir, 2);
    insitu__exr_readback rb;
    insitu__msg m;
    if (insitu__exr_read(path, &rb, &m) == INSITU_OK) {
        CHECK_EQ_INT(rb.channel_count, 13);
        const float *a = insitu__exr_find(&rb, "A");
        double sum = 0;
        for (int i = 0; a && i < 24 * 16; ++i)
            sum += a[i];
        CHECK_MSG(sum > 1.0, "alpha sum %g: an empty frame", sum);
        insitu__exr_readback_free(&rb);
    } else {
        CHECK_MSG(0, "%s", m.text);
    }
    CHECK_EQ_INT(count_files(dir, ".exr"), 2);
}

/* The soak's gl_objects (insitu__renderer_gl_objects) is what GL itself holds: every name
 * 1..4096 asked with glIs* (textures, buffers, framebuffers, vertex arrays, programs,
 * shaders) after draws that create, grow, shrink and drop buffers and programs. */
static long gl_names_alive(void)
{
    long n = 0;
    for (GLuint i = 1; i <= 4096; ++i)
        n += glIsTexture(i) + glIsBuffer(i) + glIsFramebuffer(i) + glIsVertexArray(i) + glIsProgram(i) +
             glIsShader(i);
    return n;
}

static void gl_objects_counted(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__msg m = {{0}};
    const double a[3] = {0.1, 0.2, 0.9}, b[3] = {0.9, 0.8, 0.1}, ct[2] = {0, 1}, cx[2] = {0, 5};
    insitu__transfer tf;
    su_transfer(&tf, a, b, 0.0, 1.0, 2, ct, cx);
    insitu__grid_view gv = {{16, 16, 16}, {0.5 / 16, 0.5 / 16, 0.5 / 16}, {1.0 / 16, 1.0 / 16, 1.0 / 16},
                            INSITU_FLOAT32, small_grid().values};
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_DRAFT);
    insitu__camera cam;
    su_camera(&cam, 0.5, 0.5, 3, 0.5, 0.5, 0.5, 30, 20, 16);
    insitu__view view;
    insitu__camera_view(&cam, 0, &view);
    float *px = calloc(20 * 16 * 13, sizeof(float));
    insitu__frame fr = {20, 16, px, px + 4 * 320, px + 8 * 320, px + 12 * 320};
    static double pos[3 * 300], rad[300], sig[300], rgb[3 * 300];
    const size_t counts[6] = {40, 300, 0, 7, 300, 1};
    CHECK_EQ_INT(insitu__renderer_gl_objects(ren), gl_names_alive());
    for (int k = 0; k < 6; ++k) {
        for (size_t i = 0; i < counts[k]; ++i) {
            for (int c = 0; c < 3; ++c) {
                pos[3 * i + c] = 0.2 + 0.6 * fmod(0.618 * (double)(i * 3 + (size_t)c + 1) + 0.1 * k, 1.0);
                rgb[3 * i + c] = 0.5;
            }
            rad[i] = 0.03;
            sig[i] = 20;
        }
        insitu__particle_set ps = {counts[k], pos, rad, sig, rgb, NULL, 4.0, false};
        CHECK_EQ_INT(insitu__renderer_set_grid(ren, &gv, &tf, NULL, &m), INSITU_OK);
        CHECK_EQ_INT(insitu__renderer_set_particles(ren, &ps, &rs, &m), INSITU_OK);
        /* alternate the layers, so programs and ray state images are made again */
        unsigned layers = k % 2 ? (INSITU__LAYER_Z | INSITU__LAYER_GRID | INSITU__LAYER_POINTS) : 0;
        insitu__frame f = fr;
        if (!layers)
            f.grid_rgba = f.points_rgba = f.depth = NULL;
        CHECK_MSG(insitu__renderer_draw(ren, &view, &rs, layers, &f, &m) == INSITU_OK, "%s", m.text);
        long counted = insitu__renderer_gl_objects(ren), alive = gl_names_alive();
        printf("draw %d (%zu particles, layers %u): counted %ld GL objects, GL has %ld\n", k, counts[k], layers,
               counted, alive);
        CHECK_EQ_INT(counted, alive);
    }
    /* a failing draw (shader fault) leaves nothing behind either */
    insitu__set_fault(INSITU__FAULT_SHADER_LINK);
    rs.sort = !rs.sort; /* a program not made yet */
    CHECK_EQ_INT(insitu__renderer_draw(ren, &view, &rs, 0, &(insitu__frame){20, 16, px, NULL, NULL, NULL}, &m),
                 INSITU_ERR_GL);
    insitu__set_fault(INSITU__FAULT_NONE);
    CHECK_EQ_INT(insitu__renderer_gl_objects(ren), gl_names_alive());
    free(px);
    insitu__colormap_free(&tf.cmap);
    su_done(&ren);
}

/* A 16384 x 16384 float camera with every layer, grid and particles, in a child whose address
 * space is capped (so the machine is never at risk): the step fails with a named result, no
 * file is left, and the process goes on rendering small frames. */
static void huge_child(void)
{
    struct rlimit rl = {(rlim_t)8 << 30, (rlim_t)8 << 30};
    CHECK(setrlimit(RLIMIT_AS, &rl) == 0);
    /* (8192 x 8192 fits since the readback went to bands of rows: 64 MiB, not 2 GiB) */
    const int sizes[2] = {16384, 12288};
    for (int k = 0; k < 2; ++k) {
        char out[700];
        snprintf(out, sizeof out, "%s/huge%d", dir, sizes[k]);
        insitu_context *ctx = NULL;
        insitu_result r = try_make_in(out, sizes[k], sizes[k], "layers = Z, grid, points", &ctx);
        if (r != INSITU_OK) {
            /* refused at create: the frame cannot fit the address space (the memory budget) */
            printf("%dx%d float frame with Z, grid, points under an 8 GiB address space: create: %s: %s\n",
                   sizes[k], sizes[k], insitu_result_string(r), insitu_last_error(NULL));
            CHECK_EQ_INT(r, INSITU_ERR_OUT_OF_MEMORY);
            CHECK_MSG(strstr(insitu_last_error(NULL), "RLIMIT_AS") && strstr(insitu_last_error(NULL), "[camera main]"),
                      "'%s'", insitu_last_error(NULL));
            CHECK(ctx == NULL);
            CHECK(count_files(out, NULL) <= 0);
            continue;
        }
        r = full_step(ctx, 1);
        printf("%dx%d float frame with Z, grid, points under an 8 GiB address space: %s: %s\n", sizes[k],
               sizes[k], insitu_result_string(r), insitu_last_error(ctx));
        CHECK_MSG(r == INSITU_ERR_OUT_OF_MEMORY || r == INSITU_ERR_GL, "%s", insitu_result_string(r));
        CHECK(strstr(insitu_last_error(ctx), "step 1"));
        CHECK_EQ_INT(count_files(out, NULL), 0);
        insitu_destroy(&ctx);
    }
    /* The step's own failure paths, as before the budget existed: the test hook lifts the
     * budget, so the 12288x12288 frame gets past create and fails inside the step (host or GL
     * out of memory under the cap), with no file left. */
    insitu__set_memory_budget((uint64_t)1 << 50);
    {
        char out[700];
        snprintf(out, sizeof out, "%s/huge_unbudgeted", dir);
        insitu_context *ctx = make_in(out, 12288, 12288, "layers = Z, grid, points");
        if (!ctx)
            return;
        insitu_result r = full_step(ctx, 1);
        printf("12288x12288 past the budget (test hook): step: %s: %s\n", insitu_result_string(r),
               insitu_last_error(ctx));
        CHECK_MSG(r == INSITU_ERR_OUT_OF_MEMORY || r == INSITU_ERR_GL, "%s", insitu_result_string(r));
        CHECK(strstr(insitu_last_error(ctx), "step 1"));
        CHECK_EQ_INT(count_files(out, NULL), 0);
        insitu_destroy(&ctx);
    }
    insitu__set_memory_budget(0);
    char out[700];
    snprintf(out, sizeof out, "%s/small", dir);
    insitu_context *ctx = make_in(out, 16, 16, "layers = Z, grid, points");
    if (!ctx)
        return;
    CHECK_EQ_INT(full_step(ctx, 2), INSITU_OK);
    CHECK_EQ_INT(count_files(out, ".exr"), 1);
    insitu_destroy(&ctx);
}

/* The memory budget with a simulated limit (the test hook): a frame that will not fit is
 * refused at create naming the camera, its size, the bytes a pixel and the budget's source; one
 * that fits is made; and a budget that shrinks between steps fails the step (no file), the
 * next step with room again writes. */
static void memory_budget_simulated(void)
{
    fresh_dir("budget_sim");
    insitu__set_memory_budget((uint64_t)20 << 20);
    insitu_context *ctx = NULL;
    insitu_result r = try_make_in(dir, 1024, 1024, NULL, &ctx);
    CHECK_EQ_INT(r, INSITU_ERR_OUT_OF_MEMORY);
    CHECK(ctx == NULL);
    const char *e = insitu_last_error(NULL);
    CHECK_MSG(strstr(e, "robust.ini: [camera main]: a 1024x1024 frame needs about") && strstr(e, "bytes a pixel") &&
                  strstr(e, "more than the 20.0 MiB") && strstr(e, "test hook"),
              "'%s'", e);
    CHECK_EQ_INT(try_make_in(dir, 256, 256, NULL, &ctx), INSITU_OK); /* 256x256: a few MiB */
    CHECK_EQ_INT(full_step(ctx, 1), INSITU_OK);
    insitu_destroy(&ctx);
    insitu__set_memory_budget((uint64_t)1 << 30);
    CHECK_EQ_INT(try_make_in(dir, 1024, 1024, NULL, &ctx), INSITU_OK);
    if (!ctx)
        return;
    CHECK_EQ_INT(full_step(ctx, 2), INSITU_OK);
    insitu__set_memory_budget((uint64_t)8 << 20);
    CHECK_EQ_INT(full_step(ctx, 3), INSITU_ERR_OUT_OF_MEMORY);
    CHECK_MSG(strstr(insitu_last_error(ctx), "step 3: [camera main]: a 1024x1024 frame"), "'%s'", insitu_last_error(ctx));
    char f3[700];
    frame_path(f3, sizeof f3, dir, 3);
    CHECK(access(f3, F_OK) != 0);
    CHECK_EQ_INT(count_files(dir, ".tmp"), 0);
    insitu__set_memory_budget((uint64_t)1 << 30);
    CHECK_EQ_INT(full_step(ctx, 4), INSITU_OK);
    CHECK_EQ_INT(count_files(dir, ".exr"), 3);
    insitu_destroy(&ctx);
    insitu__set_memory_budget(0);
}

static uint64_t mapped_bytes(void)
{
    unsigned long long pages = 0;
    FILE *f = fopen("/proc/self/statm", "r");
    if (f) {
        if (fscanf(f, "%llu", &pages) != 1)
            pages = 0;
        fclose(f);
    }
    return (uint64_t)pages * (uint64_t)sysconf(_SC_PAGESIZE);
}

/* A real limit: RLIMIT_AS 256 MiB above what is mapped once a context exists. A 4096x4096
 * frame (over 1 GiB) is refused at create naming RLIMIT_AS; a 64x64 one is made. */
static void budget_rlimit_child(void)
{
    insitu_context *warm = make_in(dir, 8, 8, NULL); /* EGL and llvmpipe mapped before the cap */
    if (!warm)
        return;
    struct rlimit rl = {(rlim_t)(mapped_bytes() + ((uint64_t)256 << 20)), RLIM_INFINITY};
    struct rlimit old;
    CHECK(getrlimit(RLIMIT_AS, &old) == 0);
    rl.rlim_max = old.rlim_max;
    CHECK(setrlimit(RLIMIT_AS, &rl) == 0);
    insitu_context *ctx = NULL;
    CHECK_EQ_INT(try_make_in(dir, 4096, 4096, NULL, &ctx), INSITU_ERR_OUT_OF_MEMORY);
    CHECK_MSG(strstr(insitu_last_error(NULL), "RLIMIT_AS") && strstr(insitu_last_error(NULL), "4096x4096"), "'%s'",
              insitu_last_error(NULL));
    CHECK(ctx == NULL);
    CHECK_EQ_INT(full_step(warm, 1), INSITU_OK);
    insitu_destroy(&warm);
}

static void memory_budget_rlimit(void)
{
    fresh_dir("budget_as");
    in_child(budget_rlimit_child);
}

/* A real cgroup memory limit, where this machine lets the test make a cgroup (v2 with
 * delegation, or v1's memory controller writable): a child joins a fresh cgroup limited to
 * 256 MiB; its 4096x4096 frame (over 1 GiB) is refused at create naming the cgroup, instead of
 * the kernel killing the process at the step. Skipped, saying why, where no cgroup can be made. */
static char cg_dir[4600];

static bool write_str(const char *path, const char *v)
{
    FILE *f = fopen(path, "w");
    if (!f)
        return false;
    bool ok = fputs(v, f) >= 0;
    ok = (fclose(f) == 0) && ok;
    return ok;
}

static void budget_cgroup_child(void)
{
    char procs[4700], pid[32];
    snprintf(procs, sizeof procs, "%s/cgroup.procs", cg_dir);
    snprintf(pid, sizeof pid, "%d", (int)getpid());
    if (!write_str(procs, pid)) {
        printf("cannot join %s: %s\n", cg_dir, strerror(errno));
        fflush(stdout);
        _exit(77);
    }
    insitu_context *ctx = NULL;
    insitu_result r = try_make_in(dir, 4096, 4096, NULL, &ctx);
    CHECK_EQ_INT(r, INSITU_ERR_OUT_OF_MEMORY);
    CHECK_MSG(strstr(insitu_last_error(NULL), "cgroup") && strstr(insitu_last_error(NULL), "4096x4096"), "'%s'",
              insitu_last_error(NULL));
    insitu_destroy(&ctx);
    CHECK_EQ_INT(try_make_in(dir, 64, 64, NULL, &ctx), INSITU_OK);
    if (ctx)
        CHECK_EQ_INT(full_step(ctx, 1), INSITU_OK);
    insitu_destroy(&ctx);
}

static void memory_budget_cgroup(void)
{
    fresh_dir("budget_cg");
    char why[5200] = "";
    FILE *f = fopen("/proc/self/cgroup", "r");
    char line[4096], v1[4096] = "", v2[4096] = "";
    bool have_v1 = false, have_v2 = false;
    while (f && fgets(line, sizeof line, f)) {
        line[strcspn(line, "\n")] = '\0';
        char *c1 = strchr(line, ':'), *c2 = c1 ? strchr(c1 + 1, ':') : NULL;
        if (!c2)
            continue;
        *c2 = '\0';
        if (c1[1] == '\0' && line[0] == '0') {
            snprintf(v2, sizeof v2, "%s", c2 + 1);
            have_v2 = true;
        } else if (strstr(c1 + 1, "memory")) {
            snprintf(v1, sizeof v1, "%s", c2 + 1);
            have_v1 = true;
        }
    }
    if (f)
        fclose(f);
    const char *limit_file = NULL;
    cg_dir[0] = '\0';
    char base[4300];
    snprintf(base, sizeof base, "/sys/fs/cgroup%s", strcmp(v2, "/") ? v2 : "");
    char probe[4400];
    snprintf(probe, sizeof probe, "%s/cgroup.controllers", base);
    if (have_v2 && access(probe, R_OK) == 0) {
        snprintf(cg_dir, sizeof cg_dir, "%s/insitu_test_%d", base, (int)getpid());
        limit_file = "memory.max";
    } else if (have_v1) {
        snprintf(base, sizeof base, "/sys/fs/cgroup/memory%s", strcmp(v1, "/") ? v1 : "");
        snprintf(cg_dir, sizeof cg_dir, "%s/insitu_test_%d", base, (int)getpid());
        limit_file = "memory.limit_in_bytes";
    } else {
        check_skip("no cgroup memory controller in /proc/self/cgroup; memory_budget_simulated and "
                   "memory_budget_rlimit cover the budget");
    }
    if (mkdir(cg_dir, 0755) != 0) {
        snprintf(why, sizeof why, "cannot create a cgroup (%s: %s); memory_budget_simulated and "
                 "memory_budget_rlimit cover the budget", cg_dir, strerror(errno));
        check_skip(why);
    }
    char lf[4700];
    snprintf(lf, sizeof lf, "%s/%s", cg_dir, limit_file);
    if (!write_str(lf, "268435456")) {
        snprintf(why, sizeof why, "cannot set %s: %s", lf, strerror(errno));
        rmdir(cg_dir);
        check_skip(why);
    }
    fflush(NULL);
    pid_t pid = fork();
    CHECK(pid >= 0);
    if (pid == 0) {
        budget_cgroup_child();
        fflush(NULL);
        _exit(check_failures ? 1 : 0);
    }
    int status = 0;
    CHECK(waitpid(pid, &status, 0) == pid);
    for (int i = 0; i < 100 && rmdir(cg_dir) != 0 && errno == EBUSY; ++i)
        usleep(10000);
    if (WIFEXITED(status) && WEXITSTATUS(status) == 77)
        check_skip("cannot move a process into the test's cgroup");
    CHECK_MSG(WIFEXITED(status) && WEXITSTATUS(status) == 0, "child: %s %d",
              WIFSIGNALED(status) ? "killed by signal" : "exit status",
              WIFSIGNALED(status) ? WTERMSIG(status) : WEXITSTATUS(status));
}

static void huge_frame(void)
{
    fresh_dir("huge");
    in_child(huge_child);
}


/* ------------------------------------------------------------------ issue 23 */

/* Every log line, joined. */
typedef struct log_lines {
    char text[16384];
} log_lines;

static void collect_log(void *user, insitu_log_level level, const char *msg)
{
    (void)level;
    log_lines *ll = user;
    size_t n = strlen(ll->text);
    snprintf(ll->text + n, sizeof ll->text - n, "%s\n", msg);
}

/* Creates from params_text with a log callback that keeps the last message. */
static char last_log[4096];
static void keep_log(void *user, insitu_log_level level, const char *msg)
{
    (void)user;
    (void)level;
    snprintf(last_log, sizeof last_log, "%s", msg);
}

static insitu_result create_text(const char *text, insitu_context **out)
{
    insitu_desc d = {0};
    d.params_text = text;
    d.params_name = "robust.ini";
    d.log = keep_log;
    *out = NULL;
    return insitu_create(&d, out);
}

/* The work a step may do is bounded: [render] step = 1e-9 is refused at create, naming the
 * key and its limit; step_world = 1e-9 (its size only known with the grid) fails the step at
 * once with INSITU_ERR_LIMIT naming the key and the limit a ray, instead of stalling the
 * simulation for hours (the child is killed by an alarm after 60 s otherwise). */
static void work_bounds_child(void)
{
    alarm(60);
    char text[4096];
    insitu_context *ctx = NULL;
    snprintf(text, sizeof text, "[output]\ndirectory = %s\n[camera main]\nposition = 0.5, 0.5, 3\n"
             "look_at = 0.5, 0.5, 0.5\nwidth = 64\nheight = 48\n[grid]\n[render]\nstep = 1e-9\n", dir);
    CHECK_EQ_INT(create_text(text, &ctx), INSITU_ERR_PARAMS);
    CHECK_MSG(strstr(insitu_last_error(NULL), "[render] step") && strstr(insitu_last_error(NULL), ">= 0.01"), "'%s'",
              insitu_last_error(NULL));
    snprintf(text, sizeof text, "[output]\ndirectory = %s\n[camera main]\nposition = 0.5, 0.5, 3\n"
             "look_at = 0.5, 0.5, 0.5\nwidth = 64\nheight = 48\n[particles]\n[render]\nparticle_step = 1e-300\n", dir);
    CHECK_EQ_INT(create_text(text, &ctx), INSITU_ERR_PARAMS);
    CHECK_MSG(strstr(insitu_last_error(NULL), "particle_step") && strstr(insitu_last_error(NULL), "0.001"), "'%s'",
              insitu_last_error(NULL));
    snprintf(text, sizeof text, "[output]\ndirectory = %s\npattern = f_{step}.exr\n[camera main]\n"
             "position = 0.5, 0.5, 3\nlook_at = 0.5, 0.5, 0.5\nwidth = 64\nheight = 48\n[grid]\n[particles]\n"
             "[render]\nstep_world = 1e-9\n", dir);
    CHECK_EQ_INT(create_text(text, &ctx), INSITU_OK);
    if (!ctx)
        return;
    double t0 = insitu__now_ms();
    CHECK_EQ_INT(full_step(ctx, 1), INSITU_ERR_LIMIT);
    CHECK_LE(insitu__now_ms() - t0, 5000.0);
    CHECK_MSG(strstr(insitu_last_error(ctx), "step 1: [render] step_world = 1e-09") &&
                  strstr(insitu_last_error(ctx), "limit of 65536 a ray"),
              "'%s'", insitu_last_error(ctx));
    CHECK_EQ_INT(count_files(dir, NULL), 0);
    insitu_destroy(&ctx);
}

static void work_bounds(void)
{
    fresh_dir("work");
    in_child(work_bounds_child);
}

/* The params file is read only if it is a regular file of at most 1 MiB with no NUL byte:
 * a FIFO (which blocked insitu_create forever), /dev/zero (which grew until memory ran out),
 * a folder, a 2 MiB file and a file with a NUL byte before a [bogus] section are refused at
 * once with a message naming what is wrong; a camera name over 42 characters names the limit. */
static insitu_result create_path(const char *path)
{
    insitu_desc d = {0};
    d.params_path = path;
    insitu_context *ctx = NULL;
    insitu_result r = insitu_create(&d, &ctx);
    insitu_destroy(&ctx);
    return r;
}

static void params_file_child(void)
{
    alarm(60);
    char path[800];
    snprintf(path, sizeof path, "%s/fifo.ini", dir);
    CHECK(mkfifo(path, 0600) == 0);
    CHECK_EQ_INT(create_path(path), INSITU_ERR_IO);
    CHECK_MSG(strstr(insitu_last_error(NULL), "is a FIFO: a params file must be a regular file"), "'%s'",
              insitu_last_error(NULL));
    CHECK_EQ_INT(create_path("/dev/zero"), INSITU_ERR_IO);
    CHECK_MSG(strstr(insitu_last_error(NULL), "'/dev/zero' is a device"), "'%s'", insitu_last_error(NULL));
    CHECK_EQ_INT(create_path(dir), INSITU_ERR_IO);
    CHECK_MSG(strstr(insitu_last_error(NULL), "is a folder"), "'%s'", insitu_last_error(NULL));
    /* 2 MiB: a valid params file padded with comments */
    snprintf(path, sizeof path, "%s/big.ini", dir);
    FILE *f = fopen(path, "w");
    CHECK(f != NULL);
    if (f) {
        fprintf(f, "[output]\ndirectory = %s\n[camera main]\nposition = 0,0,3\nlook_at = 0,0,0\n[grid]\n", dir);
        for (int i = 0; i < 2 * 1024 * 16; ++i)
            fprintf(f, ";%062d\n", i);
        fclose(f);
    }
    CHECK_EQ_INT(create_path(path), INSITU_ERR_PARAMS);
    CHECK_MSG(strstr(insitu_last_error(NULL), "a params file may be at most 1048576 bytes"), "'%s'",
              insitu_last_error(NULL));
    /* a NUL byte: what follows it must not go unseen */
    snprintf(path, sizeof path, "%s/nul.ini", dir);
    f = fopen(path, "wb");
    CHECK(f != NULL);
    if (f) {
        static const char body[] = "[camera main]\nposition = 0,0,3\nlook_at = 0,0,0\n[grid]\n\0\n[bogus]\nx = 1\n";
        fwrite(body, 1, sizeof body - 1, f);
        fclose(f);
    }
    CHECK_EQ_INT(create_path(path), INSITU_ERR_PARAMS);
    CHECK_MSG(strstr(insitu_last_error(NULL), "nul.ini:5: a NUL byte"), "'%s'", insitu_last_error(NULL));
    /* a camera name of 43 characters */
    insitu_context *ctx = NULL;
    CHECK_EQ_INT(create_text("[camera abcdefghijklmnopqrstuvwxyzabcdefghijklmnopq]\nposition = 0,0,3\n"
                             "look_at = 0,0,0\n[grid]\n", &ctx), INSITU_ERR_PARAMS);
    CHECK_MSG(strstr(insitu_last_error(NULL), "is 43 characters long: at most 42"), "'%s'", insitu_last_error(NULL));
    CHECK(!strstr(insitu_last_error(NULL), "missing required key"));
}

static void params_file_checks(void)
{
    fresh_dir("params_file");
    in_child(params_file_child);
}

/* No NaN or Inf frame is ever returned as success: opacity 1e39 and sigma 1e39 are refused at
 * create; a grid spacing of 1e300 at set_grid naming the field and the limit; a range spanning
 * +-1e308 renders (it made the grid silently transparent); and a frame that holds a NaN pixel
 * anyway (fault injection) fails the step, INSITU_ERR_LIMIT, no file, earlier frames intact. */
static void float_range(void)
{
    fresh_dir("float_range");
    char text[4096];
    insitu_context *ctx = NULL;
    const char *head = "[camera main]\nposition = 0.5, 0.5, 3\nlook_at = 0.5, 0.5, 0.5\nwidth = 32\nheight = 24\n";
    snprintf(text, sizeof text, "[output]\ndirectory = %s\n%s[grid]\nopacity = 1e39\n", dir, head);
    CHECK_EQ_INT(create_text(text, &ctx), INSITU_ERR_PARAMS);
    CHECK_MSG(strstr(insitu_last_error(NULL), "[grid] opacity") && strstr(insitu_last_error(NULL), "up to 1e30"), "'%s'",
              insitu_last_error(NULL));
    snprintf(text, sizeof text, "[output]\ndirectory = %s\n%s[grid]\nopacity = 1e20\nopacity_scale = 1e19\n", dir, head);
    CHECK_EQ_INT(create_text(text, &ctx), INSITU_ERR_PARAMS);
    snprintf(text, sizeof text, "[output]\ndirectory = %s\n%s[particles]\nsigma = 1e39\n", dir, head);
    CHECK_EQ_INT(create_text(text, &ctx), INSITU_ERR_PARAMS);
    CHECK_MSG(strstr(insitu_last_error(NULL), "[particles] sigma") && strstr(insitu_last_error(NULL), "1e30"), "'%s'",
              insitu_last_error(NULL));
    /* the grid's box beyond float */
    ctx = make_in(dir, 32, 24, NULL);
    if (!ctx)
        return;
    insitu_grid g = small_grid();
    g.spacing[0] = 1e300;
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_MSG(strstr(insitu_last_error(ctx), "spacing[0] = 1e+300") && strstr(insitu_last_error(ctx), "+-1e30"), "'%s'",
              insitu_last_error(ctx));
    /* a particle beyond float renders: the GPU never sees world coordinates (the octree is
     * relative to the bulk's root box and a particle far out of the rest is drawn apart,
     * points/outliers.c), and the step's frame is checked finite before it is written, so
     * INSITU_OK means a frame without NaN or Inf (issue 21's runaway particles; this case
     * was refused before they were handled) */
    g = small_grid();
    insitu_particles p = some_particles(4);
    px_[2] = 1e31;
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_OK);
    CHECK_MSG(insitu_step(ctx, 0, 0.0) == INSITU_OK, "'%s'", insitu_last_error(ctx));
    /* a frame, then one with a NaN pixel: refused, nothing written, the first intact */
    CHECK_EQ_INT(full_step(ctx, 1), INSITU_OK);
    char f1[800], f2[800], f3[800];
    frame_path(f1, sizeof f1, dir, 1);
    frame_path(f2, sizeof f2, dir, 2);
    frame_path(f3, sizeof f3, dir, 3);
    size_t n1 = 0;
    unsigned char *b1 = slurp(f1, &n1);
    CHECK(b1 != NULL);
    insitu__set_fault(INSITU__FAULT_NAN_PIXEL);
    CHECK_EQ_INT(full_step(ctx, 2), INSITU_ERR_LIMIT);
    insitu__set_fault(INSITU__FAULT_NONE);
    CHECK_MSG(strstr(insitu_last_error(ctx), "step 2, camera main: the rendered RGBA holds NaN or Inf (first at pixel "
                                              "0, 12)"), "'%s'", insitu_last_error(ctx));
    CHECK(access(f2, F_OK) != 0);
    CHECK_EQ_INT(count_files(dir, ".tmp"), 0);
    CHECK(same_bytes(b1, n1, f1));
    free(b1);
    insitu_destroy(&ctx);
    /* range = -1e308, 1e308 over float64 values of +-1e307: rendered, not transparent */
    char out[700];
    snprintf(out, sizeof out, "%s/range", dir);
    snprintf(text, sizeof text, "[output]\ndirectory = %s\npattern = f_{step}.exr\nstep_digits = 4\npixel_type = float\n"
             "%s[grid]\nrange = -1e308, 1e308\nopacity = 0:0, 1:8\n", out, head);
    CHECK_EQ_INT(create_text(text, &ctx), INSITU_OK);
    if (!ctx)
        return;
    g = small_grid();
    for (int i = 0; i < 16 * 16 * 16; ++i)
        field64[i] = (double)(i % 16) / 8.0 * 1e307 - 0.5e307; /* t from 0.475 to 0.56 */
    g.dtype = INSITU_FLOAT64;
    g.values = field64;
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    CHECK_EQ_INT(insitu_step(ctx, 5, 0.0), INSITU_OK);
    insitu_destroy(&ctx);
    frame_path(f3, sizeof f3, out, 5);
    insitu__exr_readback rb;
    insitu__msg m;
    CHECK_EQ_INT(insitu__exr_read(f3, &rb, &m), INSITU_OK);
    const float *a = insitu__exr_find(&rb, "A");
    double amax = 0;
    for (size_t i = 0; a && i < 32 * 24; ++i)
        amax = fmax(amax, a[i]);
    CHECK_MSG(amax > 0.5, "the grid with range +-1e308 renders transparent: max alpha %g", amax);
    insitu__exr_readback_free(&rb);
}

/* The smaller items: the camera's 1e200 and kappa's 1e-308 name their real limits; radii are
 * checked at insitu_set_particles, as the header says; insitu_last_error is "" after a
 * successful call; a context used in a fork() child fails at once (INSITU_ERR_FORKED), and
 * insitu_destroy there returns, while the parent goes on. */
static void fork_child_calls(void)
{
    alarm(30);
    insitu_grid g = small_grid();
    CHECK_EQ_INT(insitu_set_grid(fork_ctx, &g), INSITU_ERR_FORKED);
    CHECK_EQ_INT(insitu_step(fork_ctx, 7, 0.0), INSITU_ERR_FORKED);
    CHECK_MSG(strstr(insitu_last_error(fork_ctx), "fork() child") &&
                  strstr(insitu_last_error(fork_ctx), "create a new context in the child"),
              "'%s'", insitu_last_error(fork_ctx));
    insitu_destroy(&fork_ctx);
    CHECK(fork_ctx == NULL);
}

static void small_items(void)
{
    fresh_dir("small");
    insitu_context *ctx = NULL;
    CHECK_EQ_INT(create_text("[camera c]\nposition = 1e200, 0, 0\nlook_at = 0,0,0\n[grid]\n", &ctx), INSITU_ERR_PARAMS);
    CHECK_MSG(strstr(insitu_last_error(NULL), "position") && strstr(insitu_last_error(NULL), "within +-1e30") &&
                  !strstr(insitu_last_error(NULL), "parallel"), "'%s'", insitu_last_error(NULL));
    CHECK_EQ_INT(create_text("[camera c]\nposition = 0,0,3\nlook_at = 0,0,0\n[particles]\nkappa = 1e-308\n", &ctx),
                 INSITU_ERR_PARAMS);
    CHECK_MSG(strstr(insitu_last_error(NULL), "kappa") && strstr(insitu_last_error(NULL), "from 1e-6 to 1e6"), "'%s'",
              insitu_last_error(NULL));
    ctx = make_in(dir, 16, 16, NULL);
    if (!ctx)
        return;
    /* radii at set_particles */
    insitu_particles p = some_particles(8);
    double radii[8] = {0.05, 0.05, 0.05, -0.01, 0.05, 0.05, 0.05, 0.05};
    p.radius = radii;
    p.radius_dtype = INSITU_FLOAT64;
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_MSG(strstr(insitu_last_error(ctx), "insitu_set_particles: radius[3] = -0.01"), "'%s'", insitu_last_error(ctx));
    radii[3] = NAN;
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_MSG(strstr(insitu_last_error(ctx), "radius[3]"), "'%s'", insitu_last_error(ctx));
    /* last_error cleared after a successful call */
    radii[3] = 0.05;
    CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_OK);
    CHECK_MSG(!strcmp(insitu_last_error(ctx), ""), "an old message after a successful call: '%s'", insitu_last_error(ctx));
    insitu_grid g = small_grid();
    g.dims[1] = 0;
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_ERR_INVALID_ARGUMENT);
    CHECK(insitu_last_error(ctx)[0] != '\0');
    g = small_grid();
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    CHECK_EQ_INT(strlen(insitu_last_error(ctx)), 0);
    CHECK_EQ_INT(insitu_step(ctx, 1, 0.0), INSITU_OK);
    CHECK_EQ_INT(strlen(insitu_last_error(ctx)), 0);
    /* fork: the child's calls fail at once; the parent's context goes on */
    fork_ctx = ctx;
    in_child(fork_child_calls);
    CHECK_EQ_INT(full_step(ctx, 2), INSITU_OK);
    CHECK_EQ_INT(count_files(dir, ".exr"), 2);
    insitu_destroy(&ctx);
}

/* Temporary files of a killed run are removed at create, and the log says so; never a live
 * process's (ours, pid 1), never one that changed within two minutes, never a name that is not
 * exactly FRAME.tmp.PID.N of this params file's pattern, never a link or a folder. */
static void touch_old(const char *path, bool old)
{
    FILE *f = fopen(path, "w");
    CHECK(f != NULL);
    if (f) {
        fputs("partial frame", f);
        fclose(f);
    }
    if (old) {
        struct timespec t[2] = {{time(NULL) - 3600, 0}, {time(NULL) - 3600, 0}};
        CHECK(utimensat(AT_FDCWD, path, t, 0) == 0);
    }
}

static void stale_temp_files(void)
{
    fresh_dir("stale");
    fflush(NULL);
    pid_t dead = fork();
    CHECK(dead >= 0);
    if (dead == 0)
        _exit(0);
    CHECK(waitpid(dead, NULL, 0) == dead);
    CHECK(kill(dead, 0) != 0 && errno == ESRCH);
    struct { const char *fmt; long pid; bool old; bool gone; } files[] = {
        {"%s/f_0001.exr.tmp.%ld.0", (long)dead, true, true},       /* a dead run's: removed */
        {"%s/f_-0012.exr.tmp.%ld.17", (long)dead, true, true},     /* a negative step: removed */
        {"%s/f_0002.exr.tmp.%ld.3", (long)dead, false, false},     /* changed just now: kept */
        {"%s/f_0003.exr.tmp.%ld.0", (long)getpid(), true, false},  /* ours: alive */
        {"%s/f_0004.exr.tmp.%ld.0", 1L, true, false},              /* pid 1: alive */
        {"%s/f_0005.exr.tmp.%ld.x", (long)dead, true, false},      /* not the pattern */
        {"%s/g_0005.exr.tmp.%ld.0", (long)dead, true, false},      /* another pattern's frame */
        {"%s/f_0006.exr.tmp.%ld.0.bak", (long)dead, true, false},
        {"%s/f_00x7.exr.tmp.%ld.0", (long)dead, true, false},
    };
    enum { NF = sizeof files / sizeof files[0] };
    char paths[NF][800];
    for (int i = 0; i < NF; ++i) {
        snprintf(paths[i], sizeof paths[i], files[i].fmt, dir, files[i].pid);
        touch_old(paths[i], files[i].old);
    }
    char frame[800], link_path[800], sub[800];
    snprintf(frame, sizeof frame, "%s/f_0009.exr", dir);
    touch_old(frame, true);
    snprintf(link_path, sizeof link_path, "%s/f_0010.exr.tmp.%ld.0", dir, (long)dead);
    CHECK(symlink(frame, link_path) == 0);
    snprintf(sub, sizeof sub, "%s/f_0011.exr.tmp.%ld.0", dir, (long)dead);
    CHECK(mkdir(sub, 0777) == 0);
    char text[4096];
    snprintf(text, sizeof text,
             "[output]\ndirectory = %s\npattern = f_{step}.exr\nstep_digits = 4\n"
             "[camera main]\nposition = 0.5, 0.5, 3\nlook_at = 0.5, 0.5, 0.5\nwidth = 8\nheight = 8\n[grid]\n", dir);
    insitu_desc d = {0};
    d.params_text = text;
    log_lines ll;
    memset(&ll, 0, sizeof ll);
    d.log = collect_log;
    d.log_user = &ll;
    insitu_context *ctx = NULL;
    CHECK_EQ_INT(insitu_create(&d, &ctx), INSITU_OK);
    for (int i = 0; i < NF; ++i)
        CHECK_MSG((access(paths[i], F_OK) != 0) == files[i].gone, "%s: %s", paths[i],
                  files[i].gone ? "should be removed" : "should be kept");
    CHECK_EQ_INT(access(frame, F_OK), 0);
    struct stat st;
    CHECK(lstat(link_path, &st) == 0 && S_ISLNK(st.st_mode));
    CHECK(stat(sub, &st) == 0 && S_ISDIR(st.st_mode));
    CHECK_MSG(strstr(ll.text, "removed 2 stale temporary frame file(s) of dead processes"), "log: %s", ll.text);
    CHECK_MSG(strstr(ll.text, "kept 1 temporary frame file(s)"), "log: %s", ll.text);
    insitu_destroy(&ctx);
    rmdir(sub);
}

/* NOT REGISTERED YET (tests/cmake/robust.cmake says why): both need a change in files other
 * helpers are restructuring (egl_context.c, render_gl.c), and fail until it lands. */

/* Low memory at create: a context under a 64 MiB address space cannot start the driver. The
 * message must say so, not "install Mesa" (gl/egl_context.c, insitu__gl_open's last message). */
static void low_memory_child(void)
{
    struct rlimit rl = {(rlim_t)64 << 20, RLIM_INFINITY};
    struct rlimit old;
    CHECK(getrlimit(RLIMIT_AS, &old) == 0);
    rl.rlim_max = old.rlim_max;
    CHECK(setrlimit(RLIMIT_AS, &rl) == 0);
    insitu_context *ctx = NULL;
    insitu_result r = try_make_in(dir, 8, 8, NULL, &ctx);
    printf("create under a 64 MiB address space: %s: %s\n", insitu_result_string(r), insitu_last_error(NULL));
    CHECK(r != INSITU_OK);
    CHECK_MSG(!strstr(insitu_last_error(NULL), "install Mesa"), "'%s'", insitu_last_error(NULL));
    CHECK_MSG(r == INSITU_ERR_OUT_OF_MEMORY && strstr(insitu_last_error(NULL), "memory"), "%s: '%s'",
              insitu_result_string(r), insitu_last_error(NULL));
    insitu_destroy(&ctx);
}

static void low_memory_egl_message(void)
{
    fresh_dir("lowmem");
    in_child(low_memory_child);
}

/* A frame of more than 2^31 bytes of RGBA floats (16384 x 16384 = 268 million pixels) read
 * back whole: the readback's (GLsizei)(px * 4 * sizeof(float)) (gl/raycast.c) overflowed above 134 million
 * pixels. Needs a GPU (on llvmpipe the frame alone is 21 GiB of host memory) and the memory
 * budget for it; skipped otherwise, saying why. */
static void readback_over_2gib(void)
{
    fresh_dir("readback");
    {
        /* which driver: a software rasteriser would hold the frame's ray state in host memory */
        char text[2048];
        snprintf(text, sizeof text, "[output]\ndirectory = %s\n[camera main]\nposition = 0.5, 0.5, 3\n"
                 "look_at = 0.5, 0.5, 0.5\nwidth = 8\nheight = 8\n[grid]\n", dir);
        log_lines ll;
        memset(&ll, 0, sizeof ll);
        insitu_desc d = {0};
        d.params_text = text;
        d.log = collect_log;
        d.log_user = &ll;
        insitu_context *probe = NULL;
        if (insitu_create(&d, &probe) != INSITU_OK)
            check_skip("no OpenGL context");
        insitu_destroy(&probe);
        if (strstr(ll.text, "llvmpipe") || strstr(ll.text, "softpipe"))
            check_skip("needs a GPU: on a software rasteriser a 16384x16384 frame is 21 GiB of host memory");
    }
    insitu_context *ctx = NULL;
    insitu_result r = try_make_in(dir, 16384, 16384, "pixel_type = half\ncompression = zip", &ctx);
    if (r == INSITU_ERR_OUT_OF_MEMORY)
        check_skip("a 16384x16384 frame does not fit this machine's memory budget");
    CHECK_EQ_INT(r, INSITU_OK);
    if (!ctx)
        return;
    insitu_context *small = make_in(dir, 64, 64, "pattern = small_{step}.exr");
    CHECK_EQ_INT(full_step(ctx, 1), INSITU_OK);
    CHECK_MSG(insitu_last_error(ctx)[0] == '\0', "'%s'", insitu_last_error(ctx));
    CHECK_EQ_INT(full_step(small, 1), INSITU_OK);
    char big[700], sm[700];
    frame_path(big, sizeof big, dir, 1);
    snprintf(sm, sizeof sm, "%s/small_0001.exr", dir);
    insitu__exr_readback a, b;
    insitu__msg m;
    if (insitu__exr_read(big, &a, &m) == INSITU_OK && insitu__exr_read(sm, &b, &m) == INSITU_OK) {
        /* the centre pixel of the image agrees between the two sizes */
        const float *ab = insitu__exr_find(&a, "A"), *as = insitu__exr_find(&b, "A");
        if (ab && as)
            CHECK_NEAR(ab[(size_t)8192 * 16384 + 8192], as[32 * 64 + 32], 0.05);
        insitu__exr_readback_free(&a);
        insitu__exr_readback_free(&b);
    } else {
        CHECK_MSG(false, "%s", m.text);
    }
    insitu_destroy(&small);
    insitu_destroy(&ctx);
}

CHECK_MAIN({"after_failed_create", after_failed_create}, {"particle_arguments", particle_arguments},
           {"dtype_changes", dtype_changes}, {"folder_missing_at_step", folder_missing_at_step},
           {"folder_not_creatable", folder_not_creatable}, {"folder_not_writable", folder_not_writable},
           {"file_size_limit", file_size_limit},
           {"file_size_limit_default_signal", file_size_limit_default_signal}, {"disk_full", disk_full}, {"on_error_disable", on_error_disable},
           {"gl_faults", gl_faults}, {"render_once", render_once},
           {"gl_objects_counted", gl_objects_counted},
           {"huge_frame", huge_frame}, {"memory_budget_simulated", memory_budget_simulated},
           {"memory_budget_rlimit", memory_budget_rlimit}, {"memory_budget_cgroup", memory_budget_cgroup},
           {"work_bounds", work_bounds}, {"params_file_checks", params_file_checks}, {"float_range", float_range},
           {"small_items", small_items}, {"stale_temp_files", stale_temp_files},
           {"low_memory_egl_message", low_memory_egl_message}, {"readback_over_2gib", readback_over_2gib})
