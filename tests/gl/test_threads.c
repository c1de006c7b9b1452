/* test_threads.c -- insitu.h, "Threads":
 * separate_contexts: separate contexts on separate threads at the same time; each thread
 *   creates its own context with its own output folder and camera size, renders grid +
 *   particles for a few steps and destroys it; every frame must be there, of the right size,
 *   and the same as the one a single thread renders from the same input.
 * context_moves: one context used from one thread at a time, but not always the same one.
 * host_context_kept: a simulation with its own OpenGL context current on the thread finds it
 *   current again, with its state, after every insitu call. */
#define _POSIX_C_SOURCE 200809L
#include "check.h"
#include "util.h"
#include "gl/egl_context.h"
#include "testing.h"
#include "exr_read.h"

#include <EGL/egl.h>
#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>
#include <dirent.h>
#include <pthread.h>
#include <sys/stat.h>
#include <unistd.h>

#define THREADS 4
#define STEPS 5

typedef struct job {
    int index;
    char dir[600];
    int width, height;
    insitu_result create_result, first_error;
    char error[2048];
    int steps_ok;
} job;

static void scene(int index, int step, float *field, double *xyz, size_t np)
{
    for (int k = 0; k < 12; ++k)
        for (int j = 0; j < 12; ++j)
            for (int i = 0; i < 12; ++i)
                field[i + 12 * (j + 12 * k)] =
                    (float)(0.5 + 0.5 * sin(0.7 * i + 0.3 * step + index) * cos(0.5 * j - 0.2 * k));
    for (size_t p = 0; p < np; ++p) {
        double t = 0.37 * (double)p + 0.1 * step + index;
        xyz[3 * p] = 0.5 + 0.3 * cos(t);
        xyz[3 * p + 1] = 0.5 + 0.3 * sin(1.3 * t);
        xyz[3 * p + 2] = 0.5 + 0.2 * cos(0.7 * t);
    }
}

static void *run_job(void *arg)
{
    job *jb = arg;
    char text[2048];
    snprintf(text, sizeof text,
             "[output]\ndirectory = %s\npattern = t_{step}.exr\nlayers = Z, grid, points\n"
             "[camera main]\nposition = 0.5, 0.5, 3\nlook_at = 0.5, 0.5, 0.5\nwidth = %d\nheight = %d\norbit = 7\n"
             "[grid]\nopacity = 0:0, 1:6\n[particles]\nsigma = 30\n",
             jb->dir, jb->width, jb->height);
    insitu_desc d = {0};
    d.params_text = text;
    insitu_context *ctx = NULL;
    jb->create_result = insitu_create(&d, &ctx);
    if (jb->create_result != INSITU_OK) {
        snprintf(jb->error, sizeof jb->error, "%s", insitu_last_error(NULL));
        return NULL;
    }
    static const size_t np = 60;
    float field[12 * 12 * 12];
    double xyz[3 * 60];
    for (int s = 0; s < STEPS; ++s) {
        scene(jb->index, s, field, xyz, np);
        insitu_grid g = {{12, 12, 12}, {0.5 / 12, 0.5 / 12, 0.5 / 12}, {1.0 / 12, 1.0 / 12, 1.0 / 12},
                         INSITU_FLOAT32, field, NULL};
        insitu_particles p;
        memset(&p, 0, sizeof p);
        p.count = np;
        p.position_dtype = INSITU_FLOAT64;
        p.xyz = xyz;
        p.constant_radius = 0.06;
        insitu_result r = insitu_set_grid(ctx, &g);
        if (r == INSITU_OK)
            r = insitu_set_particles(ctx, &p);
        if (r == INSITU_OK)
            r = insitu_step(ctx, s, 0.1 * s);
        if (r == INSITU_OK)
            jb->steps_ok++;
        else if (jb->first_error == INSITU_OK) {
            jb->first_error = r;
            snprintf(jb->error, sizeof jb->error, "%s", insitu_last_error(ctx));
        }
    }
    insitu_destroy(&ctx);
    return NULL;
}

static void setup(job *jobs, const char *tag)
{
    char base[512];
    snprintf(base, sizeof base, "%s/threads_%s_%d", INSITU_TEST_TMP, tag, (int)getpid());
    mkdir(INSITU_TEST_TMP, 0777);
    mkdir(base, 0777);
    for (int i = 0; i < THREADS; ++i) {
        memset(&jobs[i], 0, sizeof jobs[i]);
        jobs[i].index = i;
        snprintf(jobs[i].dir, sizeof jobs[i].dir, "%s/t%d", base, i);
        jobs[i].width = 24 + 8 * i;
        jobs[i].height = 16 + 4 * i;
    }
}

static void separate_contexts(void)
{
    job par[THREADS], seq[THREADS];
    setup(par, "parallel");
    setup(seq, "serial");
    /* all at once: contexts are created and destroyed while others render */
    pthread_t th[THREADS];
    for (int i = 0; i < THREADS; ++i)
        CHECK(pthread_create(&th[i], NULL, run_job, &par[i]) == 0);
    for (int i = 0; i < THREADS; ++i)
        pthread_join(th[i], NULL);
    /* the same jobs one after the other, on one thread: the reference */
    for (int i = 0; i < THREADS; ++i)
        run_job(&seq[i]);
    for (int i = 0; i < THREADS; ++i) {
        CHECK_MSG(par[i].create_result == INSITU_OK, "thread %d: %s", i, par[i].error);
        CHECK_MSG(par[i].first_error == INSITU_OK, "thread %d: %s: %s", i, insitu_result_string(par[i].first_error),
                  par[i].error);
        CHECK_EQ_INT(par[i].steps_ok, STEPS);
        CHECK_EQ_INT(seq[i].steps_ok, STEPS);
        for (int s = 0; s < STEPS; ++s) {
            char pa[700], pb[700];
            snprintf(pa, sizeof pa, "%s/t_%06d.exr", par[i].dir, s);
            snprintf(pb, sizeof pb, "%s/t_%06d.exr", seq[i].dir, s);
            insitu__exr_readback ra, rb;
            insitu__msg m;
            if (insitu__exr_read(pa, &ra, &m) != INSITU_OK) {
                CHECK_MSG(0, "thread %d step %d: %s", i, s, m.text);
                continue;
            }
            CHECK_EQ_INT(ra.width, par[i].width);
            CHECK_EQ_INT(ra.height, par[i].height);
            CHECK_EQ_INT(ra.step, s);
            CHECK_EQ_INT(ra.channel_count, 13);
            if (insitu__exr_read(pb, &rb, &m) == INSITU_OK) {
                const char *ch[5] = {"R", "G", "B", "A", "Z"};
                double maxd = 0, alpha = 0;
                for (int c = 0; c < 5; ++c) {
                    const float *x = insitu__exr_find(&ra, ch[c]), *y = insitu__exr_find(&rb, ch[c]);
                    CHECK(x && y);
                    for (int k = 0; x && y && k < ra.width * ra.height; ++k) {
                        maxd = fmax(maxd, fabs((double)x[k] - y[k]));
                        if (c == 3)
                            alpha += x[k];
                    }
                }
                CHECK_MSG(maxd == 0.0, "thread %d step %d: differs from the single-thread frame by %g", i, s, maxd);
                CHECK_MSG(alpha > 1.0, "thread %d step %d: empty frame", i, s);
                insitu__exr_readback_free(&rb);
            } else {
                CHECK_MSG(0, "serial %d step %d: %s", i, s, m.text);
            }
            insitu__exr_readback_free(&ra);
        }
    }
}

typedef struct mover {
    insitu_context *ctx;
    int step;
    insitu_result r;
} mover;

static float move_field[12 * 12 * 12];
static double move_xyz[3 * 60];

static insitu_result move_step(insitu_context *ctx, int s)
{
    scene(7, s, move_field, move_xyz, 60);
    insitu_grid g = {{12, 12, 12}, {0.5 / 12, 0.5 / 12, 0.5 / 12}, {1.0 / 12, 1.0 / 12, 1.0 / 12},
                     INSITU_FLOAT32, move_field, NULL};
    insitu_particles p;
    memset(&p, 0, sizeof p);
    p.count = 60;
    p.position_dtype = INSITU_FLOAT64;
    p.xyz = move_xyz;
    p.constant_radius = 0.06;
    insitu_result r = insitu_set_grid(ctx, &g);
    if (r == INSITU_OK)
        r = insitu_set_particles(ctx, &p);
    if (r == INSITU_OK)
        r = insitu_step(ctx, s, 0.1 * s);
    return r;
}

static void *move_thread(void *arg)
{
    mover *mv = arg;
    mv->r = move_step(mv->ctx, mv->step);
    return NULL;
}

static insitu_context *move_ctx(const char *out)
{
    char text[2048];
    snprintf(text, sizeof text,
             "[output]\ndirectory = %s\npattern = m_{step}.exr\n"
             "[camera main]\nposition = 0.5, 0.5, 3\nlook_at = 0.5, 0.5, 0.5\nwidth = 20\nheight = 16\n"
             "[grid]\nopacity = 0:0, 1:6\n[particles]\nsigma = 30\n", out);
    insitu_desc d = {0};
    d.params_text = text;
    insitu_context *ctx = NULL;
    insitu_result r = insitu_create(&d, &ctx);
    CHECK_MSG(r == INSITU_OK, "%s", insitu_last_error(NULL));
    return ctx;
}

static void context_moves(void)
{
    char base[512], out[600];
    snprintf(base, sizeof base, "%s/threads_moves_%d", INSITU_TEST_TMP, (int)getpid());
    mkdir(INSITU_TEST_TMP, 0777);
    mkdir(base, 0777);
    snprintf(out, sizeof out, "%s/out", base);
    insitu_context *ctx = move_ctx(out);
    if (!ctx)
        return;
    /* step 0 here, 1 and 2 on two other threads one after the other, 3 here again */
    CHECK_EQ_INT(move_step(ctx, 0), INSITU_OK);
    for (int s = 1; s <= 2; ++s) {
        mover mv = {ctx, s, INSITU_ERR_INTERNAL};
        pthread_t th;
        CHECK(pthread_create(&th, NULL, move_thread, &mv) == 0);
        pthread_join(th, NULL);
        CHECK_MSG(mv.r == INSITU_OK, "step %d on another thread: %s: %s", s, insitu_result_string(mv.r),
                  insitu_last_error(ctx));
    }
    CHECK_EQ_INT(move_step(ctx, 3), INSITU_OK);
    insitu_destroy(&ctx);
    /* every frame equals the one a context that stayed on this thread made */
    char ref[600];
    snprintf(ref, sizeof ref, "%s/ref", base);
    ctx = move_ctx(ref);
    if (!ctx)
        return;
    for (int s = 0; s <= 3; ++s) {
        CHECK_EQ_INT(move_step(ctx, s), INSITU_OK);
        char pa[800], pb[800];
        snprintf(pa, sizeof pa, "%s/m_%06d.exr", out, s);
        snprintf(pb, sizeof pb, "%s/m_%06d.exr", ref, s);
        insitu__exr_readback ra, rb;
        insitu__msg m;
        if (insitu__exr_read(pa, &ra, &m) != INSITU_OK) {
            CHECK_MSG(0, "step %d: %s", s, m.text);
            continue;
        }
        if (insitu__exr_read(pb, &rb, &m) == INSITU_OK) {
            double maxd = 0, alpha = 0;
            const char *ch[4] = {"R", "G", "B", "A"};
            for (int c = 0; c < 4; ++c) {
                const float *x = insitu__exr_find(&ra, ch[c]), *y = insitu__exr_find(&rb, ch[c]);
                CHECK(x && y);
                for (int k = 0; x && y && k < ra.width * ra.height; ++k) {
                    maxd = fmax(maxd, fabs((double)x[k] - y[k]));
                    alpha += c == 3 ? x[k] : 0;
                }
            }
            CHECK_MSG(maxd == 0.0 && alpha > 1.0, "step %d: differs by %g, alpha sum %g", s, maxd, alpha);
            insitu__exr_readback_free(&rb);
        }
        insitu__exr_readback_free(&ra);
    }
    insitu_destroy(&ctx);
}

static void host_context_kept(void)
{
    /* the simulation's own OpenGL context, current on this thread, with some state */
    insitu__gl *host = NULL;
    insitu__msg m;
    if (insitu__gl_open(-1, &host, &m) != INSITU_OK)
        check_skip(m.text);
    EGLContext host_ctx = eglGetCurrentContext();
    EGLDisplay host_dpy = eglGetCurrentDisplay();
    CHECK(host_ctx != EGL_NO_CONTEXT);
    glClearColor(0.25f, 0.5f, 0.125f, 1.0f);
    GLuint host_tex = 0;
    glGenTextures(1, &host_tex);
    glBindTexture(GL_TEXTURE_3D, host_tex);
    char base[512], out[600];
    snprintf(base, sizeof base, "%s/threads_host_%d", INSITU_TEST_TMP, (int)getpid());
    mkdir(INSITU_TEST_TMP, 0777);
    mkdir(base, 0777);
    snprintf(out, sizeof out, "%s/out", base);
#define HOST_INTACT(when)                                                                          \
    do {                                                                                           \
        CHECK_MSG(eglGetCurrentContext() == host_ctx && eglGetCurrentDisplay() == host_dpy,         \
                  "after %s the simulation's context is not current", when);                       \
        CHECK_MSG(eglQueryAPI() == EGL_OPENGL_API, "after %s the bound API changed", when);         \
        GLfloat cc[4] = {0};                                                                       \
        GLint bound = -1;                                                                          \
        glGetFloatv(GL_COLOR_CLEAR_VALUE, cc);                                                     \
        glGetIntegerv(GL_TEXTURE_BINDING_3D, &bound);                                              \
        CHECK_MSG(cc[0] == 0.25f && cc[1] == 0.5f && cc[2] == 0.125f && (GLuint)bound == host_tex, \
                  "after %s the simulation's GL state changed", when);                             \
    } while (0)
    /* a create the driver refuses (testing.h, insitu__fault) */
    insitu__set_fault(INSITU__FAULT_CONTEXT_REFUSED);
    insitu_desc bad = {0};
    bad.params_text = "[camera a]\nposition = 0,0,3\nlook_at = 0,0,0\n[grid]\n";
    insitu_context *none = NULL;
    CHECK_EQ_INT(insitu_create(&bad, &none), INSITU_ERR_NO_DISPLAY);
    insitu__set_fault(INSITU__FAULT_NONE);
    HOST_INTACT("a failed insitu_create");
    insitu_context *ctx = move_ctx(out);
    HOST_INTACT("insitu_create");
    if (ctx) {
        for (int s = 0; s < 2; ++s) {
            CHECK_EQ_INT(move_step(ctx, s), INSITU_OK);
            HOST_INTACT("insitu_step");
        }
        /* a failed step too */
        CHECK_EQ_INT(insitu_step(ctx, 4, 0.0), INSITU_ERR_CALL_ORDER);
        HOST_INTACT("a failed insitu_step");
        insitu_destroy(&ctx);
        HOST_INTACT("insitu_destroy");
    }
    /* with nothing current before, nothing is current after */
    eglMakeCurrent(host_dpy, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
    ctx = move_ctx(out);
    CHECK(eglGetCurrentContext() == EGL_NO_CONTEXT);
    if (ctx) {
        CHECK_EQ_INT(move_step(ctx, 5), INSITU_OK);
        CHECK(eglGetCurrentContext() == EGL_NO_CONTEXT);
        insitu_destroy(&ctx);
    }
    CHECK(eglGetCurrentContext() == EGL_NO_CONTEXT);
    insitu__gl_close(&host);
}

CHECK_MAIN({"separate_contexts", separate_contexts}, {"context_moves", context_moves},
           {"host_context_kept", host_context_kept})
