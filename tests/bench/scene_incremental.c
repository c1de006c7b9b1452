/* scene_incremental.c -- insitu_bench --scene incremental: the octree's incremental update
 * against a rebuild, by the fraction of particles moved across leaves per step.
 *
 * The paper scene's clustered particles (make_particles: 5 blobs, radii 0.004 .. 0.02 of the
 * box) at 150,000 and 1,000,000; each step moves a fraction 0.1%, 1%, 10%, 100% of them to
 * where another (random) particle is, plus a jitter of 0.01: across leaves, within the same
 * distribution, so the root box stays. Two renderers get every step's particles: one pinned
 * to the incremental update, one to the rebuild (insitu__renderer_set_update_policy); each is
 * timed over insitu__renderer_set_particles + glFinish (octree work, encoding, uploads; the
 * slot matching both share is inside too), and its bytes uploaded counted.
 *
 * Both renderers use the balanced preset's leaf_threshold and max_depth (auto and 16; draft
 * has the same, balanced is the default quality): the threshold auto picks for the scene,
 * pinned, so the figures are the default tree's; it is printed with the build line.
 *
 * CSV, one row per case (medians over the timed steps, 10 by default or --steps N):
 *   particles,moved_fraction,update_ms,rebuild_ms,update_bytes,rebuild_bytes,lists,
 *   other_update_ms,other_update_bytes,first_update_ms,first_other_update_ms,jitter,
 *   update_max_ms,rebuild_max_ms,compactions
 * update_*: the renderer's own kind of lists (`lists`: dense, the default on every device,
 * unless --lists holes: insitu__renderer_set_list_holes); other_update_*: a third renderer
 * pinned to the other kind, timed in the same steps. first_*: the first timed step alone, the first update
 * after the renderers' build (the slack of octree/build.c's LEAF SLACK is for it).
 * --ids: the particles carry ids (their index; the order never changes), so every step is
 * matched by id. --quick: 20,000 particles, 1% and 100%, 3 steps. Scene options --particles N,
 * --fraction F: that count, that fraction only; --build-threads N: the threads of the
 * threaded build line (default: build_threads = auto's); --lists dense|holes: the first
 * renderer's kind of lists instead of the device's (`lists` says which; the other columns
 * then have the other kind); --jitter J: every particle (the moved ones too) also moves by up to
 * J / 2 along each axis each step, as a simulation's particles do (`jitter` column: J).
 * update_max_ms, rebuild_max_ms: the slowest timed step after the first (a stall: a buffer
 * regrown; use --steps 100 or more to see the update's); compactions: the update steps that
 * closed up the entries (octree/update_reuse.c, COMPACTION); rebuild_fresh_ms: a fourth renderer pinned to
 * rebuilds that builds in memory of its own (insitu__renderer_set_fresh_builds: as before
 * octree/build_threads.c's BUILD REUSE), timed in the same steps, so rebuild_ms against it is what building
 * in the old tree's memory saves. */
#include "bench.h"
#include "util.h"
#include "camera.h"
#include "params.h"
#include "scene.h"
#include "parallel.h"
#include "octree/octree.h"
#include "gl/egl_context.h"
#include "gl/renderer.h"
#include "testing.h"

#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>

static double timed_set(insitu__renderer *r, const insitu__particle_set *ps,
                        const insitu__render_settings *rs, insitu__particle_update *u)
{
    insitu__msg m;
    double t0 = insitu__now_ms();
    insitu_result res = insitu__renderer_set_particles(r, ps, rs, &m);
    glFinish();
    double ms = insitu__now_ms() - t0;
    if (res != INSITU_OK) {
        fprintf(stderr, "insitu_bench incremental: set_particles: %s\n", m.text);
        exit(1);
    }
    insitu__renderer_last_update(r, u);
    return ms;
}

/* What the list kind costs a frame (stderr only): a frame from the updated tree of each kind
 * (ru: the renderer's own kind, ro: the other) and from the rebuilt one (rr, no holes) at the
 * loop budget of each kind (on llvmpipe holes take a fifth off it: gl/raycast.c); 416x260
 * pixels from the paper camera at balanced, wall ms, medians of 5 interleaved rounds. */
static void render_cost(insitu__renderer *ru, insitu__renderer *ro, insitu__renderer *rr,
                        const insitu__render_settings *rs, size_t n)
{
    const int W = 416, H = 260;
    insitu__camera cam;
    paper_camera(&cam, W, H);
    insitu__view v;
    insitu__camera_view(&cam, 0, &v);
    float *img = malloc((size_t)W * H * 4 * sizeof *img);
    insitu__frame fr = {W, H, img, NULL, NULL, NULL};
    insitu__msg m;
    double t[4][5];
    int passes[4] = {0, 0, 0, 0};
    bool own = insitu__renderer_list_holes(ru);
    for (int k = -1; k < 5; ++k)
        for (int w = 0; w < 4; ++w) {
            insitu__renderer *r = w == 0 ? ru : w == 1 ? ro : rr;
            if (w >= 2)   /* the rebuilt tree at the budget of ru's kind, then of ro's */
                insitu__renderer_set_list_holes(rr, w == 2 ? own : !own);
            double t0 = insitu__now_ms();
            if (insitu__renderer_draw(r, &v, rs, 0, &fr, &m) != INSITU_OK) {
                fprintf(stderr, "insitu_bench incremental: draw: %s\n", m.text);
                exit(1);
            }
            if (k >= 0)
                t[w][k] = insitu__now_ms() - t0;
            passes[w] = insitu__renderer_last_passes(r);
        }
    insitu__renderer_set_list_holes(rr, -1);
    const char *kind[2] = {"dense", "with holes"};
    fprintf(stderr, "    a frame after the updates (%zu particles, %dx%d, balanced): updated, lists "
            "%s %.1f ms (%d passes), lists %s %.1f ms (%d passes); rebuilt %.1f ms (%d passes), "
            "at the other kind's budget %.1f ms (%d passes)\n", n, W, H, kind[own],
            median(t[0], 5), passes[0], kind[!own], median(t[1], 5), passes[1], median(t[2], 5),
            passes[2], median(t[3], 5), passes[3]);
    free(img);
}

int bench_scene_incremental(const bench_args *a)
{
    int lists_opt = -1;   /* --lists: the first renderer's kind (-1: the device's) */
    for (int i = 0; i < a->argc; ++i) {
        if (strcmp(a->argv[i], "--lists"))
            continue;
        const char *v = i + 1 < a->argc ? a->argv[i + 1] : "";
        if (strcmp(v, "dense") && strcmp(v, "holes")) {
            fprintf(stderr, "insitu_bench incremental: --lists '%s': must be dense or holes\n", v);
            return 1;
        }
        lists_opt = !strcmp(v, "holes");
    }
    FILE *csv = fopen(a->csv, "w");
    if (!csv) {
        fprintf(stderr, "insitu_bench: cannot write %s\n", a->csv);
        return 1;
    }
    fprintf(csv, "particles,moved_fraction,update_ms,rebuild_ms,update_bytes,rebuild_bytes,lists,"
            "other_update_ms,other_update_bytes,first_update_ms,first_other_update_ms,jitter,"
            "update_max_ms,rebuild_max_ms,compactions,rebuild_fresh_ms\n");
    insitu__gl *gl = NULL;
    insitu__msg m;
    if (insitu__gl_open(-1, &gl, &m) != INSITU_OK) {
        fprintf(stderr, "insitu_bench: no GL: %s\n", m.text);
        fclose(csv);
        return 1;
    }
    fprintf(stderr, "incremental: %s\n", insitu__gl_renderer(gl));
    const size_t full_n[2] = {150000, 1000000}, quick_n[1] = {20000};
    const double full_f[4] = {0.001, 0.01, 0.1, 1.0}, quick_f[2] = {0.01, 1.0};
    size_t one_n[1] = {0};
    for (int i = 0; i + 1 < a->argc; ++i)
        if (!strcmp(a->argv[i], "--particles"))
            one_n[0] = (size_t)atol(a->argv[i + 1]);
    const size_t *ns = one_n[0] ? one_n : a->quick ? quick_n : full_n;
    double one_f[1] = {0};
    for (int i = 0; i + 1 < a->argc; ++i)
        if (!strcmp(a->argv[i], "--fraction"))
            one_f[0] = atof(a->argv[i + 1]);

    const double *fs = one_f[0] > 0 ? one_f : a->quick ? quick_f : full_f;
    double jitter = 0.0;
    for (int i = 0; i + 1 < a->argc; ++i)
        if (!strcmp(a->argv[i], "--jitter"))
            jitter = atof(a->argv[i + 1]);
    int nn = one_n[0] || a->quick ? 1 : 2, nf = one_f[0] > 0 ? 1 : a->quick ? 2 : 4;
    int steps = a->steps > 0 ? (int)a->steps : a->quick ? 3 : 10;
    insitu__render_settings rs;
    memset(&rs, 0, sizeof rs);
    insitu__render_preset(INSITU__QUALITY_BALANCED, &rs);
    int rc = 0;
    for (int ni = 0; ni < nn; ++ni) {
        bench_seed(0xB10Cull + (uint64_t)ni);
        scene s;
        make_particles(&s, ns[ni]);
        size_t n = s.ps.count;
        int64_t *ids = NULL;
        bool with_ids = false;
        for (int i = 0; i < a->argc; ++i)
            with_ids |= !strcmp(a->argv[i], "--ids");
        if (with_ids) {
            ids = malloc(n * sizeof *ids);
            for (size_t i = 0; i < n; ++i)
                ids[i] = (int64_t)i;
            s.ps.ids = ids;
        }
        if (rs.leaf_threshold == 0) {
            /* leaf_threshold = auto (the presets'): what a renderer picks for this scene
             * (64 at 150,000 and 1,000,000), then pinned, so the build line and both
             * renderers use the same tree */
            insitu__renderer *rp = NULL;
            insitu__particle_update up;
            if (insitu__renderer_create(&rp, &m) != INSITU_OK) {
                fprintf(stderr, "insitu_bench: renderer: %s\n", m.text);
                exit(1);
            }
            timed_set(rp, &s.ps, &rs, &up);
            rs.leaf_threshold = up.leaf_threshold;
            insitu__renderer_destroy(&rp);
        }
        {
            /* The octree build alone (no encoding, no upload), for the build-speed figures. */
            double bt[5];
            int reps = n > 500000 ? 3 : 5;
            insitu__octree_stats ost;
            for (int r = 0; r < reps; ++r) {
                insitu__octree *o = NULL;
                double t0 = insitu__now_ms();
                if (insitu__octree_build(&s.ps, rs.leaf_threshold, rs.max_depth, &o, &m) != INSITU_OK) {
                    fprintf(stderr, "insitu_bench: build: %s\n", m.text);
                    exit(1);
                }
                bt[r] = insitu__now_ms() - t0;
                insitu__octree_get_stats(o, &ost);
                insitu__octree_free(&o);
            }
            fprintf(stderr, "  %zu particles: insitu__octree_build alone %.1f ms (median of %d); %zu "
                    "leaves, %.2f entries per particle, depth %d (leaf_threshold %d, max_depth %d)\n",
                    n, median(bt, (size_t)reps), reps, ost.leaves,
                    (double)ost.point_entries / (double)n, ost.depth, rs.leaf_threshold, rs.max_depth);
            /* The same build on the renderer's threads (build_threads = auto, or
             * --build-threads N), interleaved with a 1-thread one so both see the same load. */
            int bthreads = insitu__octree_auto_threads();
            for (int i = 0; i + 1 < a->argc; ++i)
                if (!strcmp(a->argv[i], "--build-threads"))
                    bthreads = atoi(a->argv[i + 1]);
            double bt1[5], btn[5];
            for (int r = 0; r < reps; ++r) {
                for (int k = 0; k < 2; ++k) {
                    insitu__octree *o = NULL;
                    double t0 = insitu__now_ms();
                    if (insitu__octree_build_threads(&s.ps, rs.leaf_threshold, rs.max_depth,
                                                     k ? bthreads : 1, &o, &m) != INSITU_OK) {
                        fprintf(stderr, "insitu_bench: build: %s\n", m.text);
                        exit(1);
                    }
                    (k ? btn : bt1)[r] = insitu__now_ms() - t0;
                    insitu__octree_free(&o);
                }
            }
            fprintf(stderr, "  %zu particles: insitu__octree_build_threads alone, interleaved: 1 thread "
                    "%.1f ms, %d threads %.1f ms (median of %d)\n", n, median(bt1, (size_t)reps),
                    bthreads, median(btn, (size_t)reps), reps);
        }
        double *ms_u = malloc((size_t)steps * sizeof *ms_u), *ms_r = malloc((size_t)steps * sizeof *ms_r);
        double *b_u = malloc((size_t)steps * sizeof *b_u), *b_r = malloc((size_t)steps * sizeof *b_r);
        double *ms_o = malloc((size_t)steps * sizeof *ms_o), *b_o = malloc((size_t)steps * sizeof *b_o);
        double *ms_f = malloc((size_t)steps * sizeof *ms_f);
        for (int fi = 0; fi < nf; ++fi) {
            insitu__renderer *ru = NULL, *rr = NULL, *ro = NULL, *rf = NULL;
            if (insitu__renderer_create(&ru, &m) != INSITU_OK ||
                insitu__renderer_create(&rr, &m) != INSITU_OK ||
                insitu__renderer_create(&ro, &m) != INSITU_OK ||
                insitu__renderer_create(&rf, &m) != INSITU_OK) {
                fprintf(stderr, "insitu_bench: renderer: %s\n", m.text);
                exit(1);
            }
            insitu__renderer_set_update_policy(ru, INSITU__POLICY_UPDATE);
            insitu__renderer_set_update_policy(rr, INSITU__POLICY_REBUILD);
            insitu__renderer_set_update_policy(rf, INSITU__POLICY_REBUILD);
            insitu__renderer_set_fresh_builds(rf, true);
            if (lists_opt >= 0)
                insitu__renderer_set_list_holes(ru, lists_opt);
            /* ro: the update with the other kind of lists (holes on a software rasteriser,
             * dense on a GPU), for the extra columns */
            bool holes = insitu__renderer_list_holes(ru);
            insitu__renderer_set_update_policy(ro, INSITU__POLICY_UPDATE);
            insitu__renderer_set_list_holes(ro, !holes);
            insitu__particle_update uu, ur, uo, uf;
            timed_set(ru, &s.ps, &rs, &uu);
            timed_set(rr, &s.ps, &rs, &ur);
            timed_set(ro, &s.ps, &rs, &uo);
            timed_set(rf, &s.ps, &rs, &uf);
            size_t k = (size_t)llround(fs[fi] * (double)n), moved = 0, rebuilt = 0, compactions = 0;
            double est_u = 0, est_r = 0;
            for (int st = 0; st < steps; ++st) {
                for (size_t j = 0; j < k; ++j) {
                    size_t i = fs[fi] >= 1.0 ? j : (size_t)(urand() * (double)n) % n;
                    size_t o = (size_t)(urand() * (double)n) % n;
                    for (int c = 0; c < 3; ++c) {
                        double x = s.ps.pos[3 * o + c] + 0.01 * (urand() - 0.5);
                        s.ps.pos[3 * i + c] = fmin(fmax(x, 0.0), 1.0);
                    }
                }
                for (size_t i = 0; jitter > 0 && i < 3 * n; ++i)
                    s.ps.pos[i] = fmin(fmax(s.ps.pos[i] + jitter * (urand() - 0.5), 0.0), 1.0);
                ms_u[st] = timed_set(ru, &s.ps, &rs, &uu);
                ms_o[st] = timed_set(ro, &s.ps, &rs, &uo);
                /* the two rebuilds in turns, first one then the other */
                if (st % 2)
                    ms_f[st] = timed_set(rf, &s.ps, &rs, &uf);
                ms_r[st] = timed_set(rr, &s.ps, &rs, &ur);
                if (st % 2 == 0)
                    ms_f[st] = timed_set(rf, &s.ps, &rs, &uf);
                b_o[st] = (double)uo.bytes;
                b_u[st] = (double)uu.bytes;
                b_r[st] = (double)ur.bytes;
                moved += uu.moved;
                rebuilt += uu.kind != INSITU__UPDATE_INCREMENTAL;
                compactions += uu.compacted;
                est_u = uu.est_update_ms;
                est_r = uu.est_rebuild_ms;
            }
            double fu = ms_u[0], fo = ms_o[0], fr = ms_r[0];   /* median() sorts them */
            /* the slowest step after the first (a stall: a buffer regrown, a compaction) */
            double xu = steps > 1 ? 0.0 : fu, xr = steps > 1 ? 0.0 : fr;
            for (int st = 1; st < steps; ++st) {
                xu = fmax(xu, ms_u[st]);
                xr = fmax(xr, ms_r[st]);
            }
            double mu = median(ms_u, (size_t)steps), mr = median(ms_r, (size_t)steps);
            double bu = median(b_u, (size_t)steps), br = median(b_r, (size_t)steps);
            double mo = median(ms_o, (size_t)steps), bo = median(b_o, (size_t)steps);
            double mf = median(ms_f, (size_t)steps);
            fprintf(csv, "%zu,%g,%.3f,%.3f,%.0f,%.0f,%s,%.3f,%.0f,%.3f,%.3f,%g,%.3f,%.3f,%zu,%.3f\n",
                    n, fs[fi], mu, mr, bu, br, holes ? "holes" : "dense", mo, bo, fu, fo, jitter, xu,
                    xr, compactions, mf);
            fflush(csv);
            fprintf(stderr,
                    "  %zu particles, %g moved: update %.2f ms %.0f B, rebuild %.2f ms %.0f B "
                    "(x%.1f faster, %.2f%% of the bytes); %.0f%% of the moved crossed leaves; "
                    "%zu of %d steps rebuilt anyway (root box); last estimates: update %.1f ms, "
                    "rebuild %.1f ms\n",
                    n, fs[fi], mu, bu, mr, br, mr / mu, 100.0 * bu / br,
                    k ? 100.0 * (double)moved / ((double)k * steps) : 0.0, rebuilt, steps, est_u,
                    est_r);
            fprintf(stderr, "    lists %s (the other kind): update %.2f ms %.0f B (x%.1f faster, "
                    "%.2f%% of the bytes)\n", holes ? "dense" : "with holes", mo, bo, mr / mo,
                    100.0 * bo / br);
            fprintf(stderr, "    the first step after the build: update %.1f ms, the other kind "
                    "%.1f ms, rebuild %.1f ms; the slowest after it: update %.1f ms, rebuild "
                    "%.1f ms; %zu compactions\n", fu, fo, fr, xu, xr, compactions);
            fprintf(stderr, "    a rebuild in memory of its own (before BUILD REUSE), the same steps: "
                    "%.2f ms, against %.2f ms in the old tree's\n", mf, mr);
            if (fs[fi] == 0.01 && !a->quick)
                render_cost(ru, ro, rr, &rs, n);
            insitu__renderer_destroy(&ru);
            insitu__renderer_destroy(&rr);
            insitu__renderer_destroy(&ro);
            insitu__renderer_destroy(&rf);
        }
        free(ms_u); free(ms_r); free(b_u); free(b_r); free(ms_o); free(b_o); free(ms_f);
        free(s.ps.pos); free(s.ps.radius); free(s.ps.sigma); free(s.ps.rgb); free(ids);
    }
    insitu__gl_close(&gl);
    fclose(csv);
    return rc;
}
