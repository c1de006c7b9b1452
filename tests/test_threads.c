/* test_threads.c -- separate contexts on separate threads at the same time (insitu.h,
 * "Threads"): each thread creates its own context with its own output folder and camera size,
 * renders grid + particles for a few steps and destroys it; every frame must be there, of the
 * right size, and the same as the one a single thread renders from the same input. */
#define _POSIX_C_SOURCE 200809L
#include "check.h"
#include "internal.h"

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

CHECK_MAIN({"separate_contexts", separate_contexts})
