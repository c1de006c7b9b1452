/* scene_paper.c -- insitu_bench --scene paper: the paper's scene (Kaehler et al. Sec. 4):
 * 830x520 pixels, a 256^3 grid and 150,000 particles clustered in a few blobs with radii
 * log-uniform in [0.004, 0.02] of the box, a camera outside the box. One CSV row per particle
 * mode and quality preset:
 *   scene,mode,preset,width,height,grid_n,particles,ms_median,ms_min,ms_max,build_ms,gpu_bytes,rmse,max_abs_err,
 *   cpu_ms_median,points_per_particle,particle_gpu_bytes,peak_rss_kb
 * (gpu_bytes: everything on the GPU, the grid's 3D texture included; particle_gpu_bytes: the
 * octree and point data alone, the figure the 64 bytes a particle is about).
 * ms_* over the frames after one warm-up frame; rmse and max_abs_err of RGBA against the
 * double-precision reference renderer (computed once per run; `--ref FILE` keeps it in FILE,
 * keyed by the scene, its parameters and the reference renderer's version, and reads it from
 * there on the next run whose key matches). A draw that fails, timed or not, fails the run. --quick: 208x130, 64^3,
 * 15,000 particles. --mode NAME and --preset NAME keep only the rows of that mode or preset; --step V
 * replaces every preset's ray step (voxels), --leaf N its leaf threshold. */
#include "bench.h"
#include "util.h"
#include "camera.h"
#include "params.h"
#include "reference.h"
#include "octree/octree.h"
#include "gl/egl_context.h"
#include "gl/renderer.h"
#include "testing.h"

int bench_scene_paper(const bench_args *a)
{
    const char *csv_path = a->csv;
    const bool quick = a->quick;
    const int frames = a->frames;
    scene s;
    memset(&s, 0, sizeof s);
    int W = quick ? 208 : 830, H = quick ? 130 : 520;
    make_grid(&s, quick ? 64 : 256);
    make_particles(&s, quick ? 15000 : 150000);
    paper_camera(&s.cam, W, H);
    insitu__view view;
    insitu__camera_view(&s.cam, 0, &view);

    insitu__gl *gl = NULL;
    insitu__renderer *ren = NULL;
    insitu__msg m = {{0}};
    if (insitu__gl_open(-1, &gl, &m) != INSITU_OK || insitu__renderer_create(&ren, &m) != INSITU_OK) {
        fprintf(stderr, "insitu_bench: %s\n", m.text);
        return 1;
    }
    /* build_ms is a full build each time (not the incremental path's "nothing changed") */
    insitu__renderer_set_update_policy(ren, INSITU__POLICY_REBUILD);
    fprintf(stderr, "GL: %s (%s platform)\n", insitu__gl_renderer(gl), insitu__gl_platform(gl));
    size_t px = (size_t)W * H;
    float *img = malloc(px * 4 * sizeof(float)), *ref = malloc(px * 4 * sizeof(float));
    insitu__ref_scene rsc = {&s.gv, &s.tf, &s.ps, 1e-5};
    if (bench_reference(a, "paper", &rsc, &view, ref, px) != 0)
        return 1;
    if (insitu__renderer_set_grid(ren, &s.gv, &s.tf, NULL, &m) != INSITU_OK) {
        fprintf(stderr, "grid: %s\n", m.text);
        return 1;
    }
    FILE *csv = fopen(csv_path, "w");
    if (!csv) {
        fprintf(stderr, "insitu_bench: cannot write %s\n", csv_path);
        return 1;
    }
    fprintf(csv, "scene,mode,preset,width,height,grid_n,particles,ms_median,ms_min,ms_max,build_ms,gpu_bytes,rmse,max_abs_err,cpu_ms_median,points_per_particle,particle_gpu_bytes,peak_rss_kb\n");
    const char *modes[3] = {"exact", "project", "sample"};
    const char *presets[3] = {"draft", "balanced", "high"};
    double *ms = malloc(sizeof(double) * (size_t)frames), *cpu = malloc(sizeof(double) * (size_t)frames);
    const char *only_mode = bench_option(a, "--mode"), *only_preset = bench_option(a, "--preset");
    const char *only_step = bench_option(a, "--step"), *only_leaf = bench_option(a, "--leaf");
    for (int p = 0; p < 3; ++p)
        for (int mo = 0; mo < 3; ++mo) {
            if ((only_mode && strcmp(only_mode, modes[mo])) || (only_preset && strcmp(only_preset, presets[p])))
                continue;
            insitu__render_settings rs;
            memset(&rs, 0, sizeof rs);
            insitu__render_preset((insitu__quality)p, &rs);
            rs.point_mode = (insitu__point_mode)mo;
            if (only_step)
                rs.step_voxels = atof(only_step);
            if (only_leaf)
                rs.leaf_threshold = atoi(only_leaf);
            double b0 = insitu__now_ms();
            if (insitu__renderer_set_particles(ren, &s.ps, &rs, &m) != INSITU_OK) {
                fprintf(stderr, "particles: %s\n", m.text);
                return 1;
            }
            double build_ms = insitu__now_ms() - b0;
            insitu__frame fr = {W, H, img, NULL, NULL, NULL};
            if (insitu__renderer_draw(ren, &view, &rs, 0, &fr, &m) != INSITU_OK) { /* warm-up */
                fprintf(stderr, "draw: %s\n", m.text);
                return 1;
            }
            for (int f = 0; f < frames; ++f) {
                double f0 = insitu__now_ms(), c0 = cpu_ms();
                insitu_result dr = insitu__renderer_draw(ren, &view, &rs, 0, &fr, &m);
                ms[f] = insitu__now_ms() - f0;
                cpu[f] = cpu_ms() - c0;
                if (dr != INSITU_OK) { /* a failed draw is no fast frame: the run fails */
                    fprintf(stderr, "insitu_bench: paper: timed draw %d (%s, %s) failed: %s\n", f, modes[mo],
                            presets[p], m.text);
                    return 1;
                }
            }
            double se = 0, mx = 0;
            for (size_t i = 0; i < 4 * px; ++i) {
                double d = (double)img[i] - ref[i];
                se += d * d;
                mx = fmax(mx, fabs(d));
            }
            double mn = ms[0], mxs = ms[0];
            for (int f = 0; f < frames; ++f) {
                mn = fmin(mn, ms[f]);
                mxs = fmax(mxs, ms[f]);
            }
            double med = median(ms, (size_t)frames);
            insitu__octree_stats st;
            insitu__octree_get_stats(insitu__renderer_octree(ren), &st);
            double dup = (double)st.point_entries / (double)s.ps.count;
            fprintf(csv, "paper,%s,%s,%d,%d,%d,%zu,%.2f,%.2f,%.2f,%.2f,%zu,%.6g,%.6g,%.2f,%.3f,%zu,%ld\n", modes[mo], presets[p],
                    W, H, s.grid_n, s.ps.count, med, mn, mxs, build_ms, insitu__renderer_gpu_bytes(ren),
                    sqrt(se / (4.0 * px)), mx, median(cpu, (size_t)frames), dup,
                    insitu__renderer_particle_bytes(ren), peak_rss_kb());
            fflush(csv);
            fprintf(stderr, "%-7s %-8s %8.1f ms (%.2f frames/s), build %.1f ms, duplication %.2f, particle GPU bytes %.1f "
                            "per particle, RMSE %.3g, %d passes, %.1f samples a pixel\n",
                    modes[mo], presets[p], med, 1e3 / med, build_ms, (double)st.point_entries / (double)s.ps.count,
                    (double)insitu__renderer_particle_bytes(ren) / (double)s.ps.count, sqrt(se / (4.0 * px)),
                    insitu__renderer_last_passes(ren), insitu__renderer_last_samples(ren));
        }
    fclose(csv);
    fprintf(stderr, "peak host memory: %.1f MB\n", peak_rss_kb() / 1024.0);
    free(ms);
    free(cpu);
    free(img);
    free(ref);
    insitu__renderer_destroy(&ren);
    insitu__gl_close(&gl);
    free_scene(&s);
    return 0;
}

