/* test_octree_update_gl.c -- the incremental octree through the renderer: after every step of
 * a random sequence the renderer's tree has exactly the leaves (cells) holding exactly the
 * particle sets of a fresh build from the same particles, the GPU buffers read back from GL
 * decode to it, and a frame rendered after many incremental steps equals one rendered after a
 * fresh build, bit for bit. The cases on the CPU alone are in octree/test_octree_update.c
 * (the same CTest prefix, octree_update). */
#include "octree_update_util.h"
#include "scene_util.h"
#include "util.h"
#include "camera.h"
#include "params.h"
#include "scene.h"
#include "octree/octree.h"
#include "gl/renderer.h"
#include "testing.h"

#include <stdio.h>

/* ------------------------------------------------------------------ through the renderer */

/* Slots of the renderer mapped back to the indices handed over. */
static void renderer_leaves(insitu__renderer *ren, leafset *ls, bool gpu, int step)
{
    size_t ns = 0;
    const uint32_t *slots = insitu__renderer_slots(ren, &ns);
    CHECK(slots != NULL);
    ls->map = slots;
    if (!gpu) {
        insitu__octree_for_each_leaf(insitu__renderer_octree(ren), collect, ls);
        return;
    }
    uint32_t *nodes = NULL, *entries = NULL;
    size_t nw = 0, ne = 0;
    insitu__msg m = {{0}};
    CHECK_MSG(insitu__renderer_read_octree(ren, &nodes, &nw, &entries, &ne, &m) == INSITU_OK, "%s", m.text);
    CHECK_MSG(insitu__octree_gpu_for_each_leaf(nodes, nw, entries, ne, collect, ls, &m) == INSITU_OK,
              "step %d: GPU buffers: %s", step, m.text);
    free(nodes);
    free(entries);
}

static void set_particles_ok(insitu__renderer *ren, const insitu__particle_set *ps,
                             const insitu__render_settings *rs, int step)
{
    insitu__msg m = {{0}};
    insitu_result r = insitu__renderer_set_particles(ren, ps, rs, &m);
    CHECK_MSG(r == INSITU_OK, "step %d: %s", step, m.text);
}

/* 250 steps with ids and reordering through insitu__renderer_set_particles: the renderer's
 * tree, and the node and entry buffers read back from GL, hold the leaves of a fresh build
 * from the particles in the order handed over. */
static void gpu_matches_rebuild(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__renderer_set_update_policy(ren, INSITU__POLICY_UPDATE);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    rs.leaf_threshold = 6;
    rs.max_depth = 9;
    rng_s = 0x6E0ULL;
    plist p;
    pl_init(&p, 3000);
    insitu__particle_set ps;
    size_t acts[ACT_COUNT] = {0}, kinds[3] = {0}, moved = 0, bytes_inc = 0, bytes_full = 0;
    for (int step = 0; step < 250; ++step) {
        if (step > 0)
            pl_step(&p, true, acts);
        pl_set(&p, &ps, true);
        set_particles_ok(ren, &ps, &rs, step);
        insitu__particle_update u;
        insitu__renderer_last_update(ren, &u);
        kinds[u.kind]++;
        if (u.kind == INSITU__UPDATE_INCREMENTAL) {
            moved += u.moved;
            bytes_inc += u.bytes;
        } else if (u.kind == INSITU__UPDATE_REBUILD) {
            bytes_full += u.bytes;
        }
        insitu__octree *fresh = NULL;
        insitu__msg m = {{0}};
        CHECK(insitu__octree_build(&ps, rs.leaf_threshold, rs.max_depth, &fresh, &m) == INSITU_OK);
        leafset f = {0}, a = {0}, g = {0};
        insitu__octree_for_each_leaf(fresh, collect, &f);
        renderer_leaves(ren, &a, false, step);
        renderer_leaves(ren, &g, true, step);
        CHECK_EQ_INT(leafsets_diff(&a, &f, "renderer tree vs fresh", step), 0);
        CHECK_EQ_INT(leafsets_diff(&g, &f, "GL buffers vs fresh", step), 0);
        leafset_free(&f);
        leafset_free(&a);
        leafset_free(&g);
        insitu__octree_free(&fresh);
        if (check_failures > 20)
            break;
    }
    printf("250 steps with ids: %zu incremental, %zu rebuilt, %zu unchanged; %zu particles moved "
           "across leaves; %.1f KB per incremental step, %.1f KB per rebuild\n  actions:",
           kinds[INSITU__UPDATE_INCREMENTAL], kinds[INSITU__UPDATE_REBUILD], kinds[INSITU__UPDATE_NONE],
           moved, kinds[1] ? bytes_inc / 1024.0 / (double)kinds[1] : 0.0,
           kinds[2] ? bytes_full / 1024.0 / (double)kinds[2] : 0.0);
    for (int a = 0; a < ACT_COUNT; ++a)
        printf(" %s %zu%s", act_names[a], acts[a], a + 1 < ACT_COUNT ? "," : "\n");
    CHECK(kinds[INSITU__UPDATE_INCREMENTAL] >= 100);
    pl_free(&p);
    su_done(&ren);
}

/* The lists edited in place (holes, octree/update_lists.c's HOLES) uploaded as changed words: after every
 * step every leaf read back from GL (its holes checked by the decoder: slots in order, the
 * last word a particle, the count right) holds the CPU tree's list, in order, and the sets
 * equal a fresh build's. Births grow lists past their reservation (a relocated list), deaths
 * and jumps shrink them, counts crossing the threshold split and collapse nodes; a second run
 * has leaves of thousands of particles (long shifts and rewrites). */
static void gpu_lists_exact(void)
{
    const int Ts[2] = {6, 6000}, Ds[2] = {9, 2};
    const size_t Ns[2] = {3000, 16000};
    const int steps[2] = {200, 40};
    for (int run = 0; run < 4; ++run) {
        int c = run % 2, holes = run < 2;   /* lists with holes, then dense */
        insitu__renderer *ren = su_renderer();
        insitu__renderer_set_update_policy(ren, INSITU__POLICY_UPDATE);
        insitu__renderer_set_list_holes(ren, holes);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_BALANCED);
        rs.leaf_threshold = Ts[c];
        rs.max_depth = Ds[c];
        rng_s = 0x11E57ULL + (uint64_t)c;
        plist p;
        pl_init(&p, Ns[c]);
        insitu__particle_set ps;
        size_t acts[ACT_COUNT] = {0}, incremental = 0, words = 0, biggest = 0, bytes = 0;
        for (int step = 0; step < steps[c]; ++step) {
            if (step > 0)
                pl_step(&p, false, acts);
            pl_set(&p, &ps, false);
            set_particles_ok(ren, &ps, &rs, step);
            insitu__particle_update u;
            insitu__renderer_last_update(ren, &u);
            incremental += u.kind == INSITU__UPDATE_INCREMENTAL;
            if (u.kind == INSITU__UPDATE_INCREMENTAL)
                bytes += u.bytes;
            leafset cpu = {0}, gpu = {0}, fresh = {0};
            insitu__octree_for_each_leaf(insitu__renderer_octree(ren), collect_raw, &cpu);
            uint32_t *nodes = NULL, *entries = NULL;
            size_t nw = 0, ne = 0;
            insitu__msg m = {{0}};
            CHECK_MSG(insitu__renderer_read_octree(ren, &nodes, &nw, &entries, &ne, &m) == INSITU_OK,
                      "%s", m.text);
            CHECK_MSG(insitu__octree_gpu_for_each_leaf(nodes, nw, entries, ne, collect_raw, &gpu,
                                                       &m) == INSITU_OK, "step %d: %s", step, m.text);
            CHECK_EQ_INT(leafsets_diff(&gpu, &cpu, "GL lists vs CPU lists", step), 0);
            for (size_t i = 0; i < cpu.n; ++i) {
                words += cpu.v[i].count;
                if (cpu.v[i].count > biggest)
                    biggest = cpu.v[i].count;
            }
            insitu__octree *f = NULL;
            CHECK(insitu__octree_build(&ps, rs.leaf_threshold, rs.max_depth, &f, &m) == INSITU_OK);
            insitu__octree_for_each_leaf(f, collect, &fresh);
            cpu.map = NULL;
            leafset sorted = {0};
            insitu__octree_for_each_leaf(insitu__renderer_octree(ren), collect, &sorted);
            CHECK_EQ_INT(leafsets_diff(&sorted, &fresh, "renderer tree vs fresh", step), 0);
            insitu__octree_free(&f);
            free(nodes);
            free(entries);
            leafset_free(&cpu);
            leafset_free(&gpu);
            leafset_free(&fresh);
            leafset_free(&sorted);
            if (check_failures > 20)
                break;
        }
        printf("T %d, max_depth %d, %zu particles, lists %s: %d steps, %zu incremental (%.0f bytes "
               "each), largest leaf %zu, %.0f entries a step\n", Ts[c], Ds[c], Ns[c],
               holes ? "with holes" : "dense", steps[c],
               incremental, incremental ? (double)bytes / (double)incremental : 0.0, biggest,
               (double)words / steps[c]);
        CHECK(incremental >= (size_t)steps[c] / 2);
        pl_free(&p);
        su_done(&ren);
    }
}

/* [render] update_lists: holes and dense pick the kind whatever the device, auto (0) gives
 * the default back (dense on every device), and a change applies from the next
 * step on with the tree kept: the lists edited then are of the new kind, the sets right. */
static void update_lists_setting(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__renderer_set_update_policy(ren, INSITU__POLICY_UPDATE);
    bool own = insitu__renderer_list_holes(ren);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    rs.leaf_threshold = 8;
    rng_s = 0x1157ULL;
    plist p;
    pl_init(&p, 3000);
    insitu__particle_set ps;
    size_t acts[ACT_COUNT] = {0};
    const int want[6] = {2, 2, 1, 1, 0, 2};
    for (int step = 0; step < 6; ++step) {
        if (step > 0)
            pl_step(&p, false, acts);
        pl_set(&p, &ps, false);
        rs.update_lists = want[step];
        set_particles_ok(ren, &ps, &rs, step);
        bool holes = insitu__renderer_list_holes(ren);
        CHECK_MSG(holes == (want[step] == 0 ? own : want[step] == 2), "step %d: update_lists %d, "
                  "holes %d", step, want[step], (int)holes);
        insitu__octree *f = NULL;
        insitu__msg m = {{0}};
        CHECK(insitu__octree_build(&ps, rs.leaf_threshold, rs.max_depth, &f, &m) == INSITU_OK);
        leafset a = {0}, b = {0};
        insitu__octree_for_each_leaf(insitu__renderer_octree(ren), collect, &a);
        insitu__octree_for_each_leaf(f, collect, &b);
        CHECK_EQ_INT(leafsets_diff(&a, &b, "renderer tree vs fresh", step), 0);
        leafset_free(&a);
        leafset_free(&b);
        insitu__octree_free(&f);
    }
    printf("update_lists auto on this device: %s\n", own ? "holes" : "dense");
    pl_free(&p);
    su_done(&ren);
}

/* Matched by index, the coincidence check only looks at the changed particles
 * (points/coincidence.c, STEP TO STEP): a particle moved exactly onto another (centre and radius) must
 * still be merged (a rebuild of the merged set), and the steps after it go back to updating.
 * Deaths and births around it keep the kept table honest. */
static void coincident_by_index(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__renderer_set_update_policy(ren, INSITU__POLICY_UPDATE);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    rs.leaf_threshold = 8;
    rng_s = 0xC011DEULL;
    plist p;
    pl_init(&p, 2000);
    insitu__particle_set ps;
    size_t acts[ACT_COUNT] = {0}, merged_steps = 0, incremental = 0;
    for (int step = 0; step < 60; ++step) {
        if (step > 0)
            pl_step(&p, false, acts);
        bool make = step % 10 == 5;
        if (make) {   /* particle a onto particle b, exactly */
            size_t a = ui(p.n), b = (a + 1 + ui(p.n - 1)) % p.n;
            memcpy(p.pos + 3 * a, p.pos + 3 * b, 3 * sizeof(double));
            p.radius[a] = p.radius[b];
        }
        pl_set(&p, &ps, false);
        set_particles_ok(ren, &ps, &rs, step);
        insitu__particle_update u;
        insitu__renderer_last_update(ren, &u);
        bool was_merged = u.kind == INSITU__UPDATE_REBUILD && u.why && strstr(u.why, "coincident");
        CHECK_MSG(was_merged == make, "step %d: kind %d (%s)", step, u.kind, u.why ? u.why : "");
        merged_steps += was_merged;
        incremental += u.kind == INSITU__UPDATE_INCREMENTAL;
        if (make) {   /* and apart again (the merged set has no slots: a rebuild, then updates) */
            size_t a = 0;
            for (size_t i = 0; i < p.n; ++i)
                for (size_t j = i + 1; j < p.n && !a; ++j)
                    if (!memcmp(p.pos + 3 * i, p.pos + 3 * j, 3 * sizeof(double)) &&
                        p.radius[i] == p.radius[j])
                        a = j;
            CHECK(a > 0);
            p.pos[3 * a] = fmin(p.pos[3 * a] + 1e-3, 1.0);
        } else if (step > 0) {
            /* The tree equals a fresh build's (slots = indices when nothing was merged). */
            insitu__octree *f = NULL;
            insitu__msg m = {{0}};
            CHECK(insitu__octree_build(&ps, rs.leaf_threshold, rs.max_depth, &f, &m) == INSITU_OK);
            leafset a = {0}, b = {0};
            insitu__octree_for_each_leaf(f, collect, &b);
            renderer_leaves(ren, &a, true, step);
            CHECK_EQ_INT(leafsets_diff(&a, &b, "GL buffers vs fresh", step), 0);
            leafset_free(&a);
            leafset_free(&b);
            insitu__octree_free(&f);
        }
    }
    printf("60 steps by index: %zu merged (coincident), %zu incremental\n", merged_steps, incremental);
    CHECK_EQ_INT(merged_steps, 6);
    CHECK(incremental >= 30);
    pl_free(&p);
    su_done(&ren);
}

/* Ids given twice: a clear error naming the id, nothing uploaded half. */
static void duplicate_ids(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    rng_s = 0xD0BULL;
    plist p;
    pl_init(&p, 500);
    insitu__particle_set ps;
    pl_set(&p, &ps, true);
    set_particles_ok(ren, &ps, &rs, 0);
    p.ids[400] = p.ids[17];
    insitu__msg m = {{0}};
    CHECK(insitu__renderer_set_particles(ren, &ps, &rs, &m) == INSITU_ERR_INVALID_ARGUMENT);
    char want[64];
    snprintf(want, sizeof want, "id %lld is given twice", (long long)p.ids[17]);
    CHECK_MSG(strstr(m.text, want) && strstr(m.text, "17") && strstr(m.text, "400"),
              "message: %s", m.text);
    /* The previous upload is intact and the next good set updates from it. */
    CHECK(insitu__renderer_octree(ren) != NULL);
    p.ids[400] = p.next_id++;
    set_particles_ok(ren, &ps, &rs, 2);
    pl_free(&p);
    su_done(&ren);
}

/* The view of the test clouds (centred at 0.5, 0.5, 0.5) that the frame tests draw, W x H. */
static void cloud_view(int W, int H, insitu__view *v)
{
    insitu__camera cam;
    su_camera(&cam, 1.4, 1.1, 1.7, 0.5, 0.5, 0.5, 40.0, W, H);
    insitu__camera_view(&cam, 0, v);
}

/* 50 incremental steps, then frames; a second renderer given the same particles in the same
 * buffer order builds from scratch and draws the same frames: every float equal. Run matched
 * by index and by id (then the fresh renderer gets the particles in the first one's slot
 * order, which is the order its buffers hold), at leaf thresholds 8 and 64 (leaves with more
 * than the shader's 32-particle local lists: its overflow paths), with dense lists and with
 * holes, each frame in every point mode (project, exact with sort, sample) at the default loop
 * budget and at a small one that cuts rays into many passes: the updated lists' holes must not
 * move where a pass ends. */
static void render_after_updates(void)
{
    insitu__msg m = {{0}};
    const int W = 64, H = 48;
    insitu__view v;
    cloud_view(W, H, &v);
    float *a = calloc((size_t)W * H * 4, sizeof(float)), *b = calloc((size_t)W * H * 4, sizeof(float));
    const int thresholds[2] = {8, 64};
    int multi_pass = 0, frames = 0;
    for (int holes = 0; holes < 2; ++holes)
    for (int ti = 0; ti < 2; ++ti)
    for (int by_id = 0; by_id < 2; ++by_id) {
        insitu__renderer *ren = su_renderer();
        insitu__renderer *fresh = NULL;
        CHECK(insitu__renderer_create(&fresh, &m) == INSITU_OK);
        insitu__renderer_set_update_policy(ren, INSITU__POLICY_UPDATE);
        /* both renderers alike: the setting also sets the loop budget */
        insitu__renderer_set_list_holes(ren, holes);
        insitu__renderer_set_list_holes(fresh, holes);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_BALANCED);
        rs.leaf_threshold = thresholds[ti];
        rng_s = 0x50ULL + (uint64_t)by_id + 2 * (uint64_t)ti;
        plist p;
        pl_init(&p, 4000);
        insitu__particle_set ps;
        size_t acts[ACT_COUNT] = {0}, incremental = 0;
        for (int step = 0; step <= 50; ++step) {
            if (step > 0)
                pl_step(&p, by_id, acts);
            pl_set(&p, &ps, by_id);
            set_particles_ok(ren, &ps, &rs, step);
            insitu__particle_update u;
            insitu__renderer_last_update(ren, &u);
            incremental += u.kind == INSITU__UPDATE_INCREMENTAL;
        }
        /* The same particles in slot order, for the fresh renderer. */
        size_t ns = 0;
        const uint32_t *slots = insitu__renderer_slots(ren, &ns);
        CHECK_EQ_INT(ns, p.n);
        plist q;
        memset(&q, 0, sizeof q);
        pl_reserve(&q, p.n);
        q.n = p.n;
        for (size_t s = 0; s < ns && slots; ++s) {
            size_t i = slots[s];
            memcpy(q.pos + 3 * s, p.pos + 3 * i, 3 * sizeof(double));
            memcpy(q.rgb + 3 * s, p.rgb + 3 * i, 3 * sizeof(double));
            q.radius[s] = p.radius[i];
            q.sigma[s] = p.sigma[i];
        }
        insitu__particle_set qs;
        pl_set(&q, &qs, false);
        set_particles_ok(fresh, &qs, &rs, -1);
        insitu__particle_update u;
        insitu__renderer_last_update(fresh, &u);
        CHECK_EQ_INT(u.kind, INSITU__UPDATE_REBUILD);
        static const char *const modes[3] = {"project", "exact+sort", "sample"};
        for (int mode = 0; mode < 3; ++mode)
        for (int small = 0; small < 2; ++small) {
            insitu__render_settings ds;
            su_settings(&ds, mode == 1 ? INSITU__QUALITY_HIGH : INSITU__QUALITY_BALANCED);
            ds.leaf_threshold = rs.leaf_threshold;
            if (mode == 2)
                ds.point_mode = INSITU__POINTS_SAMPLE;
            /* the small budget: above the project walk's reserve (~900) and a leaf's gather */
            int budget = small ? 1100 : 0;
            if (small) {
                insitu__renderer_set_budget(ren, budget);
                insitu__renderer_set_budget(fresh, budget);
            } else {   /* the default budget of the list setting */
                insitu__renderer_set_list_holes(ren, holes);
                insitu__renderer_set_list_holes(fresh, holes);
            }
            insitu__frame fa = {W, H, a, NULL, NULL, NULL}, fb = {W, H, b, NULL, NULL, NULL};
            CHECK_MSG(insitu__renderer_draw(ren, &v, &ds, 0, &fa, &m) == INSITU_OK, "%s", m.text);
            int passes = insitu__renderer_last_passes(ren);
            CHECK_MSG(insitu__renderer_draw(fresh, &v, &ds, 0, &fb, &m) == INSITU_OK, "%s", m.text);
            CHECK_EQ_INT(insitu__renderer_last_passes(fresh), passes);
            size_t differ = 0, lit = 0;
            double maxd = 0;
            for (size_t i = 0; i < (size_t)W * H * 4; ++i) {
                if (memcmp(&a[i], &b[i], sizeof(float)) != 0)
                    differ++;
                maxd = fmax(maxd, fabs((double)a[i] - (double)b[i]));
                lit += i % 4 == 3 && a[i] > 0.01f;
            }
            printf("lists %s, T %d, %s: 50 steps (%zu incremental); %s, budget %s: %d passes, "
                   "%zu of %d pixels lit; %zu of %d floats differ from the fresh build's frame "
                   "(max |diff| %g); want 0\n", holes ? "with holes" : "dense", rs.leaf_threshold,
                   by_id ? "matched by id" : "matched by index", incremental,
                   modes[mode], small ? "1100" : "default", passes, lit, W * H, differ,
                   W * H * 4, maxd);
            CHECK_EQ_INT(differ, 0);
            CHECK(lit > (size_t)(W * H) / 10);
            multi_pass += passes > 1;
            frames++;
        }
        CHECK(incremental >= 25);
        pl_free(&p);
        pl_free(&q);
        insitu__renderer_destroy(&fresh);
        su_done(&ren);
    }
    CHECK(multi_pass >= frames / 2);   /* the small budget did cut the rays */
    (void)su_grid;   /* scene_util.h helpers this program does not need */
    (void)su_transfer;
    (void)su_compare;
    free(a);
    free(b);
}

/* Lists in another order render the same frame, bit for bit, in the same passes (the shader's
 * ORDER-FREE LISTS: an update's dense edits leave a list in any order). Three scenes: a cloud
 * (leaves of tens of particles, a few hits a leaf), one leaf of 198 particles many on a ray
 * (the project walk's overflow heap, the exact and sample gathers' streamed overflow) with 48
 * of them at one centre (more than the local list projected at one point: c_merge_at), and a
 * dense cloud in big leaves, and one leaf of 1100 particles (the project walk's heap pass
 * alone); every point mode, sort on and off, the default budget and a small one (more passes,
 * a pass ending at a leaf whose cost depends on what it holds). */
static void render_shuffled_lists(void)
{
    insitu__msg m = {{0}};
    const int W = 48, H = 40;
    float *a = calloc((size_t)W * H * 4, sizeof(float)), *b = calloc((size_t)W * H * 4, sizeof(float));
    int frames = 0, multi_pass = 0;
    for (int scene = 0; scene < 4; ++scene) {
        insitu__renderer *ren = su_renderer();
        insitu__view v;
        if (scene == 1 || scene == 3) {
            insitu__camera cam;
            su_camera(&cam, 0.5, 0.5, 40.0, 0.5, 0.5, 0.5, 0.75, W, H);
            insitu__camera_view(&cam, 0, &v);
        } else {
            cloud_view(W, H, &v);
        }
        plist p;
        rng_s = 0x5u + (uint64_t)scene;
        pl_init(&p, scene == 0 ? 4000 : scene == 2 ? 3000 : 0);
        if (scene == 1) {   /* test_particles' list_overflow scene */
            for (int i = 0; i < 198; ++i) {
                pl_add(&p);
                double *q = p.pos + 3 * (p.n - 1);
                if (i < 150) {
                    q[0] = 0.5 + 0.01 * sin((double)i);
                    q[1] = 0.5 + 0.01 * cos((double)i);
                    q[2] = 0.2 + 0.6 * i / 150.0;
                    p.radius[p.n - 1] = 0.15;
                } else {
                    q[0] = q[1] = 0.5;
                    q[2] = 0.45;
                    p.radius[p.n - 1] = 0.05 + 0.002 * (i - 150);
                }
                p.sigma[p.n - 1] = 1.0;
            }
        }
        if (scene == 2)
            for (size_t i = 0; i < p.n; ++i)
                p.radius[i] *= 3;
        if (scene == 3)   /* one leaf of 1100 (over the walk's BIG_LEAF: the heap pass alone) */
            for (int i = 0; i < 1100; ++i) {
                pl_add(&p);
                double *q = p.pos + 3 * (p.n - 1);
                q[0] = 0.5 + 0.12 * sin(0.7 * i);
                q[1] = 0.5 + 0.12 * cos(1.3 * i);
                q[2] = 0.1 + 0.8 * i / 1100.0;
                p.radius[p.n - 1] = 0.06;
                p.sigma[p.n - 1] = 0.5;
            }
        insitu__particle_set ps;
        pl_set(&p, &ps, false);
        for (int mode = 0; mode < 3; ++mode)
        for (int sort = 0; sort < 2; ++sort)
        for (int small = 0; small < 2; ++small) {
            if (scene == 3 && mode != 1)
                continue;   /* (exact and sample stream such a leaf each step: 60 passes) */
            insitu__render_settings rs;
            su_settings(&rs, INSITU__QUALITY_HIGH);
            rs.point_mode = mode == 0 ? INSITU__POINTS_EXACT : mode == 1 ? INSITU__POINTS_PROJECT
                                                                         : INSITU__POINTS_SAMPLE;
            rs.sort = sort;
            rs.leaf_threshold = scene == 1 || scene == 3 ? 100000 : scene == 0 ? 16 : 64;
            set_particles_ok(ren, &ps, &rs, -1);
            /* small: a few leaves a pass (scene 2's biggest leaf gathers ~1000 particles, scene
             * 1's walk takes its leaf twice: the scan that overflows, the heap) */
            int budget = scene == 3 ? 3000 : scene == 2 ? 2400 : scene == 1 ? 1500 : 1200;
            if (small)
                insitu__renderer_set_budget(ren, budget);
            else
                insitu__renderer_set_list_holes(ren, 0);   /* its default budget */
            insitu__frame fa = {W, H, a, NULL, NULL, NULL}, fb = {W, H, b, NULL, NULL, NULL};
            CHECK_MSG(insitu__renderer_draw(ren, &v, &rs, 0, &fa, &m) == INSITU_OK, "%s", m.text);
            int passes = insitu__renderer_last_passes(ren);
            size_t lit = 0, worst = 0;
            for (size_t i = 3; i < (size_t)W * H * 4; i += 4)
                lit += a[i] > 0.01f;
            for (int shuffle = 1; shuffle <= 2; ++shuffle) {
                CHECK_MSG(insitu__renderer_shuffle_lists(ren, 0x9E3779B97F4A7C15ULL * (uint64_t)shuffle
                                                         + (uint64_t)mode, &m) == INSITU_OK, "%s", m.text);
                CHECK_MSG(insitu__renderer_draw(ren, &v, &rs, 0, &fb, &m) == INSITU_OK, "%s", m.text);
                CHECK_EQ_INT(insitu__renderer_last_passes(ren), passes);
                size_t differ = 0;
                for (size_t i = 0; i < (size_t)W * H * 4; ++i)
                    differ += memcmp(&a[i], &b[i], sizeof(float)) != 0;
                if (differ > worst)
                    worst = differ;
            }
            printf("scene %d, %s, sort %s, budget %s: %d passes, %zu of %d pixels lit; after two "
                   "shuffles of every list, at most %zu of %d floats differ (want 0)\n", scene,
                   mode == 0 ? "exact" : mode == 1 ? "project" : "sample", sort ? "on" : "off",
                   small ? (scene == 3 ? "3000" : scene == 2 ? "2400" : scene == 1 ? "1500" : "1200")
                         : "default", passes, lit, W * H, worst,
                   W * H * 4);
            CHECK_EQ_INT(worst, 0);
            CHECK(lit > (size_t)(W * H) / 20);
            frames++;
            multi_pass += passes > 1;
        }
        pl_free(&p);
        su_done(&ren);
    }
    CHECK(multi_pass >= frames / 3);
    free(a);
    free(b);
}

/* ------------------------------------------------------------------ leaf_threshold = auto */

/* The bytes a fresh build at threshold T takes on the GPU (tree and 24 bytes of points a
 * particle), from the octree alone. */
/* A renderer's particle buffers for a fresh build at T: with the slack (flags), the node and
 * entry buffers get their room too. */
static size_t bytes_at_flags(const insitu__particle_set *ps, int T, unsigned flags)
{
    insitu__octree *t = NULL;
    insitu__msg m = {{0}};
    CHECK_MSG(insitu__octree_build_flags(ps, T, 16, 1, flags, &t, &m) == INSITU_OK, "%s", m.text);
    size_t nw = 0, ew = 0;
    insitu__octree_gpu_sizes(t, &nw, &ew);
    insitu__octree_free(&t);
    size_t room = flags ? insitu__update_room(4 * nw) + insitu__update_room(4 * ew) : 0;
    return 4 * (nw + ew) + room + 24 * ps->count;
}

static size_t bytes_at(const insitu__particle_set *ps, int T)
{
    return bytes_at_flags(ps, T, 0);
}

/* The presets' leaf_threshold = auto through the renderer: the pick is the smallest of 8,
 * 16, 32, 64 within max(particle_memory * n, 4 MiB) (64 if none), it is kept while the steps
 * update the tree, and picked again when the count has changed 2x. */
static void auto_threshold(void)
{
    insitu__renderer *ren = su_renderer();
    /* the pick kept over updates is the point here, not the update/rebuild choice */
    insitu__renderer_set_update_policy(ren, INSITU__POLICY_UPDATE);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    CHECK_EQ_INT(rs.leaf_threshold, 0);
    static const int cand[4] = {8, 16, 32, 64};
    rng_s = 0xA070ULL;
    for (int sc = 0; sc < 2; ++sc) {
        /* few particles (a small tree: 8 fits the 4 MiB floor), then many in dense blobs
         * (where 8 and 16 take more than 64 bytes a particle and 32 fits) */
        plist p;
        pl_init(&p, sc == 0 ? 3000 : 90000);
        insitu__particle_set ps;
        pl_set(&p, &ps, false);
        set_particles_ok(ren, &ps, &rs, 0);
        insitu__particle_update u;
        insitu__renderer_last_update(ren, &u);
        double budget = fmax(64.0 * (double)p.n, 4194304.0);
        CHECK(u.threshold_picked);
        CHECK_EQ_INT(u.memory_budget, (size_t)budget);
        int k = 0;
        while (k < 3 && cand[k] != u.leaf_threshold)
            k++;
        size_t mine = bytes_at(&ps, u.leaf_threshold), below = k > 0 ? bytes_at(&ps, cand[k - 1]) : 0;
        printf("%zu particles: auto picked %d: %zu bytes (%.1f a particle), %s %zu; budget %.0f\n",
               p.n, u.leaf_threshold, mine, (double)mine / (double)p.n,
               k > 0 ? "the next smaller threshold" : "smallest candidate", below, budget);
        CHECK(u.leaf_threshold == cand[k]);
        /* the pick is made on the packed tree; a renderer that updates gives it the slack
         * (and its buffers their room) on top; the point buffers, made anew for more
         * particles than they held (the second scene), get an eighth more (gl/particle_upload.c,
         * GROWN BUFFERS) */
        size_t with = bytes_at_flags(&ps, u.leaf_threshold, INSITU__BUILD_SLACK);
        size_t grown = sc == 1 ? (16 * p.n) / 8 + (8 * p.n) / 8 : 0;
        CHECK(insitu__octree_slack(insitu__renderer_octree(ren)));
        CHECK_EQ_INT(insitu__renderer_particle_bytes(ren), with + grown);
        CHECK(with > mine && with < mine + mine / 5 + 2 * insitu__update_room(0));
        CHECK(mine <= budget || u.leaf_threshold == 64);
        CHECK(k == 0 || below > budget);
        CHECK_EQ_INT(u.leaf_threshold, sc == 0 ? 8 : 32);   /* the scenes were made for it */
        /* steps of small moves: updated, the pick kept */
        int incremental = 0;
        for (int step = 1; step <= 3; ++step) {
            for (size_t j = 0; j < p.n / 100; ++j) {
                size_t i = ui(p.n);
                p.pos[3 * i] = fmin(fmax(p.pos[3 * i] + 0.002 * nr(), 0.0), 1.0);
            }
            set_particles_ok(ren, &ps, &rs, step);
            insitu__renderer_last_update(ren, &u);
            CHECK(!u.threshold_picked);
            CHECK_EQ_INT(u.leaf_threshold, sc == 0 ? 8 : 32);
            if (u.kind != INSITU__UPDATE_INCREMENTAL)
                printf("  step %d: %s (%s)\n", step,
                       u.kind == INSITU__UPDATE_REBUILD ? "rebuilt" : "not updated", u.why);
            incremental += u.kind == INSITU__UPDATE_INCREMENTAL;
        }
        CHECK_EQ_INT(incremental, 3);
        /* 2.2x the count: picked again (the first scene at 6,600 still picks 8) */
        size_t n0 = p.n;
        while (p.n < n0 * 22 / 10)
            pl_add(&p);
        pl_set(&p, &ps, false);
        set_particles_ok(ren, &ps, &rs, 4);
        insitu__renderer_last_update(ren, &u);
        CHECK(u.threshold_picked);
        CHECK_EQ_INT(u.kind, INSITU__UPDATE_REBUILD);
        pl_free(&p);
    }
    /* an explicit threshold is used as it is */
    plist p;
    pl_init(&p, 2000);
    insitu__particle_set ps;
    pl_set(&p, &ps, false);
    rs.leaf_threshold = 24;
    set_particles_ok(ren, &ps, &rs, 0);
    insitu__particle_update u;
    insitu__renderer_last_update(ren, &u);
    CHECK(!u.threshold_picked);
    CHECK_EQ_INT(u.leaf_threshold, 24);
    pl_free(&p);
    su_done(&ren);
}

/* The update/rebuild choice cannot get stuck on a stale estimate: it is refreshed only by
 * updates, so after 16 steps in a row rebuilt because the estimate said so the next one
 * updates and measures again; a re-measured update that loses doubles the wait, and none is
 * made while the estimate is over 8 rebuilds. Every particle moves each step (an update
 * estimated dearer than a rebuild); whatever the timings, in 61 steps a run of such rebuilds
 * goes past 31 (16, then 32 if the first probe lost) only while the estimate is over 8
 * rebuilds, and some step re-measured unless it always was. */
static void estimate_reprobe(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    rng_s = 0xE57ULL;
    plist p;
    pl_init(&p, 3000);
    insitu__particle_set ps;
    pl_set(&p, &ps, false);
    int run = 0, longest = 0, remeasured = 0, by_estimate = 0, unjustified = 0, over8 = 0;
    for (int step = 0; step <= 60; ++step) {
        for (size_t i = 0; step > 0 && i < p.n; ++i)
            p.pos[3 * i + 1] = fmin(fmax(p.pos[3 * i + 1] + 0.001 * nr(), 0.0), 1.0);
        set_particles_ok(ren, &ps, &rs, step);
        insitu__particle_update u;
        insitu__renderer_last_update(ren, &u);
        bool est = u.kind == INSITU__UPDATE_REBUILD && u.why && strstr(u.why, "estimated cheaper to rebuild");
        remeasured += u.why && strstr(u.why, "re-measured") != NULL;
        by_estimate += est;
        run = est ? run + 1 : 0;
        if (run > longest)
            longest = run;
        bool far = u.est_update_ms > 8.0 * u.est_rebuild_ms;
        over8 += est && far;
        unjustified += est && run > 31 && !far;
    }
    printf("61 steps, every particle moved: %d rebuilt by the estimate (%d of them estimated at "
           "over 8 rebuilds), longest run %d, %d re-measured by an update\n", by_estimate, over8,
           longest, remeasured);
    CHECK_EQ_INT(unjustified, 0);
    CHECK(by_estimate < 15 || remeasured >= 1 || over8 == by_estimate);
    pl_free(&p);
    su_done(&ren);
}

/* ------------------------------------------------------------------ the step's log line */

typedef struct logs {
    char lines[8][2048];
    int n;
} logs;

static void log_fn(void *user, insitu_log_level level, const char *msg)
{
    logs *l = user;
    if (level == INSITU_LOG_INFO && strncmp(msg, "step ", 5) == 0 && l->n < 8)
        snprintf(l->lines[l->n++], sizeof l->lines[0], "%s", msg);
}

/* Through the public API: each step logs the update kind, the particles moved, its ms and
 * bytes, and the render and write ms. First step: a rebuild; a step moving a few particles:
 * incremental; the same particles again: none; all of them nudged: a rebuild, chosen from
 * the running cost estimates. */
static void step_log_line_with(int holes);

static void step_log_line(void)
{
    /* dense lists, then holes: the incremental step's line says which */
    for (int holes = 0; holes < 2; ++holes)
        step_log_line_with(holes);
}

/* A context writing 24x16 frames into INSITU_TEST_TMP/sub, its lists `lists`, its log to fn
 * (user); NULL when it cannot be made (a failed check). */
static insitu_context *log_context(const char *sub, const char *lists, insitu_log_fn fn, void *user)
{
    char dir[600], text[2048];
    snprintf(dir, sizeof dir, "%s/%s", INSITU_TEST_TMP, sub);
    snprintf(text, sizeof text,
             "[output]\ndirectory = %s\npattern = {camera}_{step}.exr\n"
             "[camera main]\nposition = 1.5, 1.2, 2.5\nlook_at = 0.5, 0.5, 0.5\nwidth = 24\nheight = 16\n"
             "[particles]\nsigma = 30\n[render]\nupdate_lists = %s\n", dir, lists);
    insitu_desc d = {0};
    d.params_text = text;
    d.log = fn;
    d.log_user = user;
    insitu_context *ctx = NULL;
    CHECK_MSG(insitu_create(&d, &ctx) == INSITU_OK, "%s", insitu_last_error(NULL));
    return ctx;
}

/* The plist's centres and radii (float64) as the public API's particles. */
static insitu_particles api_particles(const plist *p)
{
    insitu_particles ip = {0};
    ip.count = p->n;
    ip.position_dtype = INSITU_FLOAT64;
    ip.xyz = p->pos;
    ip.radius_dtype = INSITU_FLOAT64;
    ip.radius = p->radius;
    return ip;
}

static void step_log_line_with(int holes)
{
    logs l;
    memset(&l, 0, sizeof l);
    /* (the root box cannot change in step 3: the nudge is far below its 1/32 snap) */
    insitu_context *ctx = log_context("octree_update_log", holes ? "holes" : "dense", log_fn, &l);
    if (!ctx)
        return;
    rng_s = 0x106ULL;
    plist p;
    pl_init(&p, 2000);
    insitu_particles ip = api_particles(&p);
    ip.ids = p.ids;
    for (int step = 0; step < 4; ++step) {
        if (step == 1)
            for (int j = 0; j < 10; ++j)
                pl_place(&p, (size_t)j * 97);
        if (step == 3)   /* every centre nudged: an update would walk them all */
            for (size_t i = 0; i < p.n; ++i)
                p.pos[3 * i] += 1e-6;
        CHECK_EQ_INT(insitu_set_particles(ctx, &ip), INSITU_OK);
        CHECK_MSG(insitu_step(ctx, step, step) == INSITU_OK, "%s", insitu_last_error(ctx));
    }
    CHECK_EQ_INT(l.n, 4);
    for (int i = 0; i < l.n; ++i)
        printf("  log: %s\n", l.lines[i]);
    CHECK(strstr(l.lines[0], "octree rebuild (first set)") != NULL);
    CHECK(strstr(l.lines[1], "octree incremental") != NULL);
    CHECK(strstr(l.lines[1], "moved across leaves") != NULL);
    CHECK((strstr(l.lines[1], "; lists with holes)") != NULL) == (holes != 0));
    CHECK(strstr(l.lines[2], "octree none") != NULL && strstr(l.lines[2], " 0 bytes uploaded"));
    /* The measured costs make the choice for the step that changed all of them, and the line
     * says which and why: the kind it names is the cheaper of the two estimates it logs. Which
     * one is cheaper depends on the machine's timings (on a quiet machine the rebuild; under
     * AddressSanitizer and load the two came within 20% and the update won), so the choice
     * is checked against the line's own estimates here; the choice from given estimates is
     * points.policy_picks_by_estimate's, with no timing in it. */
    {
        double eu = -1.0, er = -1.0;
        const char *e = strstr(l.lines[3], "(estimates: update ");
        CHECK_MSG(e && sscanf(e, "(estimates: update %lf ms, rebuild %lf ms)", &eu, &er) == 2, "%s", l.lines[3]);
        const char *want = eu > er ? "octree rebuild (estimated cheaper to rebuild)"
                                   : "octree incremental (estimated cheaper to update)";
        CHECK_MSG(eu >= 0.0 && er >= 0.0 && strstr(l.lines[3], want) != NULL, "want '%s' in: %s", want, l.lines[3]);
        CHECK_MSG(strstr(l.lines[3], "2000 changed") != NULL, "%s", l.lines[3]);
    }
    for (int i = 0; i < l.n; ++i)
        CHECK(strstr(l.lines[i], " ms, ") && strstr(l.lines[i], "bytes uploaded") &&
              strstr(l.lines[i], "render ") && strstr(l.lines[i], "write "));
    insitu_destroy(&ctx);
    pl_free(&p);
}

/* LEAF SLACK: the first update after a build, 1% of the particles moved to where others are
 * (the bench's steps), edits the lists in place. Directly on the octree, with holes and
 * dense: from a build with the slack the entry words grow by under 3% (measured 0.5: the few
 * lists that outgrew their room, moved, and 3 splits), and the lists are a fresh build's; from
 * one without they grow by over a tenth (measured 14 and 34%, most lists moved even with
 * REUSE: what the slack is for, and what shows this scene exercises it). Then through a
 * renderer pinned to updates: its particle buffers keep their size over the first updates (no
 * buffer regrown). */
static void first_update_in_place(void)
{
    for (int run = 0; run < 4; ++run) {
        bool holes = run < 2, slack = run % 2 == 0;
        rng_s = 0x51ACCULL;
        plist p;
        pl_init(&p, 20000);
        plist prev;
        memset(&prev, 0, sizeof prev);
        insitu__particle_set ps, pp;
        pl_set(&p, &ps, false);
        insitu__octree *t = NULL;
        insitu__msg m = {{0}};
        CHECK_MSG(insitu__octree_build_flags(&ps, 16, 16, 1, slack ? INSITU__BUILD_SLACK : 0, &t,
                                             &m) == INSITU_OK, "%s", m.text);
        if (!t)
            return;
        insitu__octree_set_holes(t, holes);
        size_t nw0, ew0;
        insitu__octree_gpu_sizes(t, &nw0, &ew0);
        pl_keep(&prev, &p);
        pl_move_to_others(&p, p.n / 100, p.n);
        pl_set(&prev, &pp, false);
        pl_set(&p, &ps, false);
        insitu__octree_delta d;
        CHECK_MSG(insitu__octree_update(t, &pp, &ps, &d, &m) == INSITU_OK, "%s", m.text);
        CHECK(d.updated);
        size_t nw1, ew1;
        insitu__octree_gpu_sizes(t, &nw1, &ew1);
        double growth = (double)ew1 / (double)ew0 - 1.0;
        printf("%s, %s: entry words %zu -> %zu (%+.2f%%), node words %zu -> %zu after the "
               "first update\n", holes ? "holes" : "dense", slack ? "slack" : "no slack", ew0,
               ew1, 100.0 * growth, nw0, nw1);
        if (slack)
            CHECK_MSG(growth < 0.03, "grew %.4f", growth);
        else
            CHECK_MSG(growth > 0.10, "grew %.4f", growth);
        CHECK_EQ_INT(diff_fresh(t, &ps, 16, "updated vs fresh", 1), 0);
        insitu__octree_free(&t);
        pl_free(&p);
        pl_free(&prev);
    }
    for (int holes = 0; holes < 2; ++holes) {
        insitu__renderer *ren = su_renderer();
        insitu__renderer_set_update_policy(ren, INSITU__POLICY_UPDATE);
        insitu__renderer_set_list_holes(ren, holes);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_BALANCED);
        rs.leaf_threshold = 16;
        rng_s = 0x51ACDULL;
        plist p;
        pl_init(&p, 20000);
        insitu__particle_set ps;
        pl_set(&p, &ps, false);
        set_particles_ok(ren, &ps, &rs, 0);
        CHECK(insitu__octree_slack(insitu__renderer_octree(ren)));
        size_t bytes0 = insitu__renderer_particle_bytes(ren);
        for (int step = 1; step <= 3; ++step) {
            pl_move_to_others(&p, p.n / 100, p.n);
            set_particles_ok(ren, &ps, &rs, step);
            insitu__particle_update u;
            insitu__renderer_last_update(ren, &u);
            CHECK_EQ_INT(u.kind, INSITU__UPDATE_INCREMENTAL);
            CHECK_EQ_INT(insitu__renderer_particle_bytes(ren), bytes0);
        }
        pl_free(&p);
        su_done(&ren);
    }
    /* pinned to rebuilds: no slack, no room */
    insitu__renderer *ren = su_renderer();
    insitu__renderer_set_update_policy(ren, INSITU__POLICY_REBUILD);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    rs.leaf_threshold = 16;
    plist p;
    pl_init(&p, 5000);
    insitu__particle_set ps;
    pl_set(&p, &ps, false);
    set_particles_ok(ren, &ps, &rs, 0);
    CHECK(!insitu__octree_slack(insitu__renderer_octree(ren)));
    CHECK_EQ_INT(insitu__renderer_particle_bytes(ren), bytes_at(&ps, 16));
    pl_free(&p);
    su_done(&ren);
}

/* find_changes on the tree's threads (insitu__renderer_set_find_min(1): from one slot on) gives
 * what the scan on one thread gives: the same kind of update, counts and bytes, the same GPU
 * tree and the same frame, step by step through moves, jumps, births, deaths, radius and
 * colour changes matched by index; once more with no thread allowed to start. */
static void find_threads_same(void)
{
    const int W = 48, H = 36;
    insitu__view v;
    cloud_view(W, H, &v);
    float *fa = calloc((size_t)W * H * 4, sizeof(float)), *fb = calloc((size_t)W * H * 4, sizeof(float));
    for (int run = 0; run < 2; ++run) {
        insitu__octree_set_thread_limit(run == 1 ? 0 : 64);
        insitu__renderer *a = su_renderer(), *b = NULL;   /* (one GL context for both) */
        insitu__msg mc = {{0}};
        CHECK_MSG(insitu__renderer_create(&b, &mc) == INSITU_OK, "%s", mc.text);
        insitu__renderer_set_update_policy(a, INSITU__POLICY_UPDATE);
        insitu__renderer_set_update_policy(b, INSITU__POLICY_UPDATE);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_BALANCED);
        rs.leaf_threshold = 16;
        rs.build_threads = 2;
        rng_s = 0xF1D5ULL + (uint64_t)run;
        plist p;
        pl_init(&p, 6000);
        insitu__particle_set ps;
        size_t acts[ACT_COUNT] = {0}, incremental = 0, differ = 0;
        for (int step = 0; step < 30; ++step) {
            if (step > 0)
                pl_step(&p, false, acts);
            pl_set(&p, &ps, false);
            insitu__renderer_set_find_min(1);
            set_particles_ok(a, &ps, &rs, step);
            insitu__renderer_set_find_min(0);
            set_particles_ok(b, &ps, &rs, step);
            insitu__particle_update ua, ub;
            insitu__renderer_last_update(a, &ua);
            insitu__renderer_last_update(b, &ub);
            CHECK_EQ_INT(ua.kind, ub.kind);
            CHECK_EQ_INT(ua.changed, ub.changed);
            CHECK_EQ_INT(ua.moved, ub.moved);
            CHECK_EQ_INT(ua.bytes, ub.bytes);
            incremental += ua.kind == INSITU__UPDATE_INCREMENTAL;
            leafset la = {0}, lb = {0};
            renderer_leaves(a, &la, true, step);
            renderer_leaves(b, &lb, true, step);
            CHECK_EQ_INT(leafsets_diff(&la, &lb, "threaded scan vs one thread", step), 0);
            leafset_free(&la);
            leafset_free(&lb);
            insitu__msg m = {{0}};
            insitu__frame xa = {W, H, fa, NULL, NULL, NULL}, xb = {W, H, fb, NULL, NULL, NULL};
            CHECK_MSG(insitu__renderer_draw(a, &v, &rs, 0, &xa, &m) == INSITU_OK, "%s", m.text);
            CHECK_MSG(insitu__renderer_draw(b, &v, &rs, 0, &xb, &m) == INSITU_OK, "%s", m.text);
            for (size_t i = 0; i < (size_t)W * H * 4; ++i)
                differ += memcmp(&fa[i], &fb[i], sizeof(float)) != 0;
        }
        printf("%s: 30 steps, %zu incremental (%zu colour changes, %zu births, %zu deaths); %zu "
               "floats of the frames differ (want 0)\n", run ? "no thread started" : "threads",
               incremental, acts[ACT_COLOUR], acts[ACT_BIRTH], acts[ACT_DEATH], differ);
        CHECK_EQ_INT(differ, 0);
        CHECK(incremental >= 15);
        pl_free(&p);
        insitu__renderer_destroy(&b);
        su_done(&a);
    }
    insitu__renderer_set_find_min(0);
    insitu__octree_set_thread_limit(64);
    free(fa);
    free(fb);
}

/* A rebuild's point words (gl/particle_upload.c, REBUILT POINTS), written through the buffers'
 * mappings on the tree's threads and, on the other renderer, through memory of its own and a
 * copy: read back from GL, both equal, word for word, the words the point layout defines,
 * computed here (centre and radius relative to the root cube in float, rgb as 10-bit unorms
 * rounded to nearest, sigma scaled by the root size). Counts of 1, a few, across a piece
 * (65,536) and three pieces; growing (the buffers made anew) and shrinking (kept); some rgb out
 * of [0, 1] and a NaN (clamped, 0). */
static void rebuilt_points_exact(void)
{
    insitu__msg m = {{0}};
    insitu__renderer *ren[2] = {su_renderer(), NULL};
    CHECK(insitu__renderer_create(&ren[1], &m) == INSITU_OK);
    insitu__renderer_set_copy_points(ren[1], true);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    rs.leaf_threshold = 64;
    rng_s = 0x9017ULL;
    const size_t counts[6] = {1, 7, 70000, 150001, 40000, 65536};
    long bad_words = 0, checked = 0;
    for (int c = 0; c < 6; ++c) {
        plist p;
        pl_init(&p, counts[c]);
        if (p.n > 5) {
            p.rgb[0] = -0.5;
            p.rgb[4] = 1.7;
            p.rgb[8] = NAN;
        }
        insitu__particle_set ps;
        pl_set(&p, &ps, false);
        float *pts[2] = {NULL, NULL};
        uint32_t *cols[2] = {NULL, NULL};
        size_t n[2] = {0, 0};
        for (int k = 0; k < 2; ++k) {
            insitu__renderer_set_update_policy(ren[k], INSITU__POLICY_REBUILD);
            set_particles_ok(ren[k], &ps, &rs, c);
            CHECK(insitu__renderer_read_points(ren[k], &pts[k], &cols[k], &n[k], &m) == INSITU_OK);
            CHECK_EQ_INT(n[k], p.n);
        }
        double rmin[3], rsize;
        insitu__octree_root(insitu__renderer_octree(ren[0]), rmin, &rsize);
        double inv = 1.0 / rsize;
        for (size_t i = 0; i < p.n && n[0] == p.n && n[1] == p.n; ++i) {
            float want[4];
            for (int a = 0; a < 3; ++a)
                want[a] = (float)((p.pos[3 * i + a] - rmin[a]) * inv);
            want[3] = (float)(p.radius[i] * inv);
            uint32_t wc[2] = {0, 0};
            for (int a = 0; a < 3; ++a) {
                double v = p.rgb[3 * i + a];
                v = v > 0.0 ? (v < 1.0 ? v : 1.0) : 0.0;   /* NaN: 0 */
                wc[0] |= (uint32_t)(v * 1023.0 + 0.5) << (10 * a);
            }
            float sg = (float)(p.sigma[i] * rsize);
            memcpy(&wc[1], &sg, sizeof sg);
            for (int k = 0; k < 2; ++k) {
                bad_words += memcmp(pts[k] + 4 * i, want, sizeof want) != 0;
                bad_words += memcmp(cols[k] + 2 * i, wc, sizeof wc) != 0;
                checked += 2;
            }
        }
        for (int k = 0; k < 2; ++k) {
            free(pts[k]);
            free(cols[k]);
        }
        pl_free(&p);
    }
    printf("rebuilt point words: %ld of %ld groups differ from the layout's (want 0)\n", bad_words,
           checked);
    CHECK_EQ_INT(bad_words, 0);
    CHECK(checked > 0);
    insitu__renderer_destroy(&ren[0]);
    insitu__renderer_destroy(&ren[1]);
}

/* GROWN BUFFERS (gl/particle_upload.c): a renderer pinned to rebuilds makes its buffers the data's size;
 * when the data outgrows them (more particles) they are made anew with an eighth more, and
 * the rebuilds after that which fit (up to an eighth more particles, a few at a time, as a
 * simulation's births) keep them: the bytes stay. Frames are unaffected (the render tests). */
static void grown_buffers_kept(void)
{
    insitu__renderer *ren = su_renderer();
    insitu__renderer_set_update_policy(ren, INSITU__POLICY_REBUILD);
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    rs.leaf_threshold = 16;
    rng_s = 0x6B0FULL;
    plist p;
    pl_init(&p, 6000);
    insitu__particle_set ps;
    pl_set(&p, &ps, false);
    set_particles_ok(ren, &ps, &rs, 0);
    CHECK_EQ_INT(insitu__renderer_particle_bytes(ren), bytes_at(&ps, 16));
    for (int i = 0; i < 40; ++i)
        pl_add(&p);
    pl_set(&p, &ps, false);
    set_particles_ok(ren, &ps, &rs, 1);
    size_t b1 = insitu__renderer_particle_bytes(ren), data1 = bytes_at(&ps, 16);
    /* the point buffers grew (24 bytes a particle, an eighth more); node and entry buffers
     * that grew too got theirs */
    CHECK(b1 >= data1 + (16 * p.n) / 8 + (8 * p.n) / 8);
    CHECK(b1 <= data1 + data1 / 8);
    int kept = 0;
    for (int step = 2; step <= 11; ++step) {
        for (int i = 0; i < 40; ++i)   /* 400 more in all: under an eighth of 6,040 */
            pl_add(&p);
        pl_set(&p, &ps, false);
        set_particles_ok(ren, &ps, &rs, step);
        kept += insitu__renderer_particle_bytes(ren) == b1;
    }
    printf("buffers %zu bytes for %zu bytes of data after the first growth; kept over %d of 10 "
           "rebuilds of 40 more particles each (want 10)\n", b1, data1, kept);
    CHECK_EQ_INT(kept, 10);
    pl_free(&p);
    su_done(&ren);
}

/* COMPACTION through a renderer pinned to updates: 10,000 particles at leaf_threshold 16,
 * steps of 1% moved to where others are (the bench's steps) until the entries outgrow the
 * buffer's room, both kinds of lists. That step is incremental, says it compacted, and
 * uploads the nodes and entries whole; the particle buffers keep their size (none regrown);
 * the buffers read back from GL, there and 5 steps later, hold a fresh build's leaves; and a
 * frame equals a fresh renderer's, bit for bit. */
/* The leaves of a fresh build of ps (T, D) against the renderer's: its GL buffers read back
 * (gpu_what) and, with cpu_what, its CPU tree; the differences (leafsets_diff). */
static size_t leaves_vs_fresh(insitu__renderer *ren, const insitu__particle_set *ps, int T, int D,
                              const char *cpu_what, const char *gpu_what, int step)
{
    insitu__octree *fresh = NULL;
    insitu__msg m = {{0}};
    CHECK(insitu__octree_build(ps, T, D, &fresh, &m) == INSITU_OK);
    leafset f = {0}, c = {0}, g = {0};
    insitu__octree_for_each_leaf(fresh, collect, &f);
    size_t diffs = 0;
    if (cpu_what) {
        renderer_leaves(ren, &c, false, step);
        diffs += leafsets_diff(&c, &f, cpu_what, step);
    }
    renderer_leaves(ren, &g, true, step);
    diffs += leafsets_diff(&g, &f, gpu_what, step);
    leafset_free(&f);
    leafset_free(&c);
    leafset_free(&g);
    insitu__octree_free(&fresh);
    return diffs;
}

/* Draws a W x H frame from x and from y into a and b; the floats that differ, and in *lit the
 * pixels of a with alpha over 0.01. */
static size_t frames_differ(insitu__renderer *x, insitu__renderer *y, const insitu__view *v,
                            const insitu__render_settings *rs, int W, int H, float *a, float *b,
                            size_t *lit)
{
    insitu__msg m = {{0}};
    insitu__frame fa = {W, H, a, NULL, NULL, NULL}, fb = {W, H, b, NULL, NULL, NULL};
    CHECK_MSG(insitu__renderer_draw(x, v, rs, 0, &fa, &m) == INSITU_OK, "%s", m.text);
    CHECK_MSG(insitu__renderer_draw(y, v, rs, 0, &fb, &m) == INSITU_OK, "%s", m.text);
    size_t differ = 0;
    *lit = 0;
    for (size_t i = 0; i < (size_t)W * H * 4; ++i) {
        differ += memcmp(&a[i], &b[i], sizeof(float)) != 0;
        *lit += i % 4 == 3 && a[i] > 0.01f;
    }
    return differ;
}

static void compacted_in_renderer(void)
{
    insitu__msg m = {{0}};
    const int W = 48, H = 36;
    insitu__view v;
    cloud_view(W, H, &v);
    float *a = calloc((size_t)W * H * 4, sizeof(float)), *b = calloc((size_t)W * H * 4, sizeof(float));
    for (int holes = 0; holes < 2; ++holes) {
        insitu__renderer *ren = su_renderer();
        insitu__renderer_set_update_policy(ren, INSITU__POLICY_UPDATE);
        insitu__renderer_set_list_holes(ren, holes);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_BALANCED);
        rs.leaf_threshold = 16;
        rng_s = 0xC0AC8ULL + (uint64_t)holes;
        plist p;
        pl_init(&p, 10000);
        pl_corners(&p);
        insitu__particle_set ps;
        pl_set(&p, &ps, false);
        set_particles_ok(ren, &ps, &rs, 0);
        size_t bytes0 = insitu__renderer_particle_bytes(ren);
        int at = -1, incremental = 0;
        for (int step = 1; step <= 300 && (at < 0 || step <= at + 5); ++step) {
            pl_move_to_others(&p, p.n / 100, p.n - 8);
            pl_set(&p, &ps, false);
            set_particles_ok(ren, &ps, &rs, step);
            insitu__particle_update u;
            insitu__renderer_last_update(ren, &u);
            incremental += u.kind == INSITU__UPDATE_INCREMENTAL;
            CHECK_EQ_INT(insitu__renderer_particle_bytes(ren), bytes0);
            if (u.compacted && at < 0) {
                at = step;
                CHECK_EQ_INT(u.kind, INSITU__UPDATE_INCREMENTAL);
                size_t nw, ew;
                insitu__octree_gpu_sizes(insitu__renderer_octree(ren), &nw, &ew);
                CHECK(u.bytes >= 4 * (nw + ew));
            }
            if (step == at || step == at + 5)
                CHECK_EQ_INT(leaves_vs_fresh(ren, &ps, 16, rs.max_depth, NULL,
                                             "GL buffers after compaction vs fresh", step), 0);
        }
        printf("lists %s: compacted at step %d (%d incremental steps), buffers %zu bytes "
               "throughout\n", holes ? "with holes" : "dense", at, incremental, bytes0);
        CHECK(at > 0);
        CHECK_EQ_INT(incremental, at > 0 ? at + 5 : 300);
        /* a frame against a fresh renderer given the same particles */
        insitu__renderer *fresh = NULL;
        CHECK(insitu__renderer_create(&fresh, &m) == INSITU_OK);
        insitu__renderer_set_list_holes(fresh, holes);
        set_particles_ok(fresh, &ps, &rs, -1);
        insitu__render_settings ds;
        su_settings(&ds, INSITU__QUALITY_BALANCED);
        ds.leaf_threshold = 16;
        size_t lit, differ = frames_differ(ren, fresh, &v, &ds, W, H, a, b, &lit);
        printf("  a frame after it: %zu of %d floats differ from a fresh renderer's (want 0), %zu "
               "pixels lit\n", differ, W * H * 4, lit);
        CHECK_EQ_INT(differ, 0);
        CHECK(lit > (size_t)(W * H) / 10);
        insitu__renderer_destroy(&fresh);
        pl_free(&p);
        su_done(&ren);
    }
    free(a);
    free(b);
}

/* COMPACTION through the public API (insitu_step, the default settings but dense lists): 10,000
 * particles, 1% of them moved to where others are each step, until the entries outgrow their
 * buffer's room; that step's log line is an incremental one that says `entries compacted,
 * uploaded whole`, and only such steps say it. */
typedef struct compact_logs {
    int steps, compacted, first, not_incremental;
} compact_logs;

static void compact_log_fn(void *user, insitu_log_level level, const char *msg)
{
    compact_logs *l = user;
    if (level != INSITU_LOG_INFO || strncmp(msg, "step ", 5) != 0)
        return;
    l->steps++;
    if (strstr(msg, "; entries compacted, uploaded whole)")) {
        if (l->compacted++ == 0)
            l->first = l->steps - 1;
        l->not_incremental += strstr(msg, "octree incremental") == NULL;
    }
}

static void compaction_log_line(void)
{
    compact_logs l;
    memset(&l, 0, sizeof l);
    insitu_context *ctx = log_context("octree_update_compaction_log", "dense", compact_log_fn, &l);
    if (!ctx)
        return;
    rng_s = 0xC0AC9ULL;
    plist p;
    pl_init(&p, 10000);
    pl_corners(&p);
    insitu_particles ip = api_particles(&p);
    for (int step = 0; step < 250 && l.compacted == 0; ++step) {
        if (step > 0)
            pl_move_to_others(&p, p.n / 100, p.n - 8);
        CHECK_EQ_INT(insitu_set_particles(ctx, &ip), INSITU_OK);
        CHECK_MSG(insitu_step(ctx, step, step) == INSITU_OK, "%s", insitu_last_error(ctx));
    }
    printf("%d steps logged, the first compaction at step %d (%d lines say it; %d of them not "
           "incremental, want 0)\n", l.steps, l.first, l.compacted, l.not_incremental);
    CHECK_EQ_INT(l.compacted, 1);
    CHECK(l.first > 0);
    CHECK_EQ_INT(l.not_incremental, 0);
    insitu_destroy(&ctx);
    pl_free(&p);
}

/* REBUILD RE-PROBE (points/policy.c): the rebuild's estimate, refreshed only by rebuilds and first
 * made by the cold first build, cannot keep the choice on updates for good. 20,000 particles,
 * 5% of them moved to where others are each step, 40 steps, the automatic choice. A step
 * updated by the estimate with a rebuild estimated under 4 times the update is "eligible";
 * the 4th such in a row rebuilds instead. So before the first re-measured rebuild no run of
 * eligible steps is longer than 3, and after one the next step's rebuild estimate is that
 * rebuild's own time (no more than its step's). The scene was chosen for the cold estimate to
 * put the rebuild within 4x of the update (here 35 eligible steps, 3 re-measured, in each
 * half when the machine is quiet), so a rebuild must be re-measured in one half at least.
 * Matched by index and by id (the two ways to the choice). */
static int rebuild_reprobe_with(bool by_id)
{
    insitu__renderer *ren = su_renderer();
    insitu__render_settings rs;
    su_settings(&rs, INSITU__QUALITY_BALANCED);
    rng_s = 0x5EB0ULL;
    plist p;
    pl_init(&p, 20000);
    pl_corners(&p);
    insitu__particle_set ps;
    int run = 0, longest_before = 0, eligible = 0, remeasured = 0, replaced = 0, checked = 0;
    double probe_ms = -1;
    for (int step = 0; step < 40; ++step) {
        if (step > 0)
            pl_move_to_others(&p, p.n / 20, p.n - 8);
        pl_set(&p, &ps, by_id);
        set_particles_ok(ren, &ps, &rs, step);
        insitu__particle_update u;
        insitu__renderer_last_update(ren, &u);
        if (probe_ms >= 0) {   /* the step after a re-measured rebuild */
            checked++;
            replaced += u.est_rebuild_ms <= probe_ms;
            probe_ms = -1;
        }
        bool el = u.kind == INSITU__UPDATE_INCREMENTAL && u.why &&
                  strstr(u.why, "estimated cheaper to update") && u.est_rebuild_ms > 0 &&
                  4.0 * u.est_update_ms > u.est_rebuild_ms;
        bool probe = u.kind == INSITU__UPDATE_REBUILD && u.why &&
                     strstr(u.why, "rebuild re-measured") != NULL;
        eligible += el;
        run = el ? run + 1 : 0;
        if (remeasured == 0 && run > longest_before)
            longest_before = run;
        if (probe) {
            remeasured++;
            probe_ms = u.ms;
        }
    }
    printf("%s, 40 steps of 5%% moved: %d updated by the estimate within 4x of a rebuild, %d rebuilds "
           "re-measured, longest such run before the first %d (want at most 3); the estimate "
           "after it was the rebuild's own time %d of %d times\n",
           by_id ? "matched by id" : "matched by index", eligible, remeasured,
           longest_before, replaced, checked);
    CHECK(longest_before <= 3);
    CHECK_EQ_INT(replaced, checked);
    pl_free(&p);
    su_done(&ren);
    return remeasured;
}

static void rebuild_reprobe(void)
{
    /* by index the update is decided in update_by_index, by id the usual way. Which steps the
     * estimates make eligible depends on the timings (under a loaded machine one half can see
     * none): the scene must re-measure in one of them at least. */
    int remeasured = rebuild_reprobe_with(false);
    remeasured += rebuild_reprobe_with(true);
    CHECK(remeasured >= 1);
}

/* BUILD REUSE through the renderer: pinned to rebuilds, 60,000 particles (a threaded build)
 * with 30% of them moved to where others are each step, at leaf_threshold 16 and at auto
 * (picked at the first build, kept after). Every rebuild after the first is made in the old
 * tree's memory (u.reused), and the renderer's tree and the buffers read back from GL hold a
 * fresh build's leaves; the last frame equals a fresh renderer's, float for float. */
static void rebuild_in_old_memory(void)
{
    insitu__msg m = {{0}};
    const int W = 48, H = 36;
    insitu__view v;
    cloud_view(W, H, &v);
    float *a = calloc((size_t)W * H * 4, sizeof(float)), *b = calloc((size_t)W * H * 4, sizeof(float));
    for (int run = 0; run < 2; ++run) {
        insitu__renderer *ren = su_renderer();
        insitu__renderer_set_update_policy(ren, INSITU__POLICY_REBUILD);
        insitu__render_settings rs;
        su_settings(&rs, INSITU__QUALITY_BALANCED);
        rs.leaf_threshold = run == 0 ? 16 : 0;
        rng_s = 0xB0E5EULL + (uint64_t)run;
        plist p;
        pl_init(&p, 60000);
        pl_corners(&p);
        insitu__particle_set ps;
        int reused = 0, steps = 6;
        size_t diffs = 0;
        insitu__particle_update u;
        for (int step = 0; step <= steps; ++step) {
            if (step > 0)
                pl_move_to_others(&p, 3 * p.n / 10, p.n - 8);
            pl_set(&p, &ps, false);
            set_particles_ok(ren, &ps, &rs, step);
            insitu__renderer_last_update(ren, &u);
            CHECK_EQ_INT(u.kind, INSITU__UPDATE_REBUILD);
            CHECK_MSG(u.reused == (step > 0), "step %d: reused %d", step, (int)u.reused);
            reused += u.reused;
            diffs += leaves_vs_fresh(ren, &ps, u.leaf_threshold, rs.max_depth,
                                     "renderer tree vs fresh", "GL buffers vs fresh", step);
        }
        CHECK_EQ_INT(diffs, 0);
        insitu__renderer *other = NULL;
        CHECK(insitu__renderer_create(&other, &m) == INSITU_OK);
        set_particles_ok(other, &ps, &rs, -1);
        size_t lit, differ = frames_differ(ren, other, &v, &rs, W, H, a, b, &lit);
        printf("leaf_threshold %s (%d): %d of %d rebuilds in the old tree's memory, %zu leaf "
               "differences from fresh builds; the last frame: %zu of %d floats differ from a "
               "fresh renderer's, %zu pixels lit\n", run == 0 ? "16" : "auto", u.leaf_threshold,
               reused, steps, diffs, differ, W * H * 4, lit);
        CHECK_EQ_INT(reused, steps);
        CHECK_EQ_INT(differ, 0);
        CHECK(lit > (size_t)(W * H) / 10);
        insitu__renderer_destroy(&other);
        pl_free(&p);
        su_done(&ren);
    }
    free(a);
    free(b);
}

/* The explicitly flushed uploads (GL_MAP_FLUSH_EXPLICIT_BIT, a glFlushMappedBufferRange a
 * range: a GPU's way) run on llvmpipe too: the same three checks with every renderer made to
 * flush. On llvmpipe a missing flush would go unseen (the mapping is the buffer's memory), but
 * a flush outside its mapping, a wrong offset or a skipped range would not. */
static void gpu_matches_rebuild_flushed(void)
{
    insitu__renderer_set_explicit_flush(1);
    gpu_matches_rebuild();
}

static void gpu_lists_exact_flushed(void)
{
    insitu__renderer_set_explicit_flush(1);
    gpu_lists_exact();
}

static void rebuilt_points_exact_flushed(void)
{
    insitu__renderer_set_explicit_flush(1);
    rebuilt_points_exact();
}

CHECK_MAIN({"auto_threshold", auto_threshold}, {"first_update_in_place", first_update_in_place},
           {"find_threads_same", find_threads_same}, {"estimate_reprobe", estimate_reprobe},
           {"gpu_matches_rebuild", gpu_matches_rebuild}, {"gpu_lists_exact", gpu_lists_exact},
           {"update_lists_setting", update_lists_setting},
           {"coincident_by_index", coincident_by_index}, {"duplicate_ids", duplicate_ids},
           {"render_after_updates", render_after_updates},
           {"render_shuffled_lists", render_shuffled_lists}, {"step_log_line", step_log_line},
           {"rebuilt_points_exact", rebuilt_points_exact},
           {"grown_buffers_kept", grown_buffers_kept},
           {"compacted_in_renderer", compacted_in_renderer},
           {"compaction_log_line", compaction_log_line}, {"rebuild_reprobe", rebuild_reprobe},
           {"rebuild_in_old_memory", rebuild_in_old_memory},
           {"gpu_matches_rebuild_flushed", gpu_matches_rebuild_flushed},
           {"gpu_lists_exact_flushed", gpu_lists_exact_flushed},
           {"rebuilt_points_exact_flushed", rebuilt_points_exact_flushed})
