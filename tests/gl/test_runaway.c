/* test_runaway.c -- particles far outside the rest (insitu/src/points/outliers.c), through the
 * public API: 6000 particles in the unit box plus one or 2000 far out, at 1e3, 1e5, 1e9, 1e30
 * and 1e300 box lengths and at float64's ends (+-1.7e308), in every point mode. The step must
 * succeed, its log line must count the far ones, and the frame must equal the frame of the
 * bulk alone bit for bit on every pixel the far particles do not cover (the reference
 * renderer, double precision, says which those are); far particles in view are checked
 * against the reference renderer. */
#define _POSIX_C_SOURCE 200809L
#include "check.h"
#include "util.h"
#include "exr_read.h"

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <unistd.h>

#define NBULK 6000
#define NMAX (NBULK + 2048)

static char dir[512];
static char last_info[4096];
static const char *mode_name = "exact";
static const char *extra_render = "";   /* more [render] keys */

static void logger(void *user, insitu_log_level level, const char *msg)
{
    (void)user;
    if (level == INSITU_LOG_INFO)
        snprintf(last_info, sizeof last_info, "%s", msg);
}

static double xyz[3 * NMAX], rad[NMAX], tag[NMAX], op[NMAX];
static size_t count;

static uint64_t rng = 88172645463325252ull;
static double uniform(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return (double)(rng >> 11) * 0x1p-53;
}

static void bulk(void)
{
    rng = 88172645463325252ull;
    count = 0;
    for (int i = 0; i < NBULK; ++i) {
        for (int a = 0; a < 3; ++a)
            xyz[3 * count + a] = 0.1 + 0.8 * uniform();
        rad[count] = 0.02 + 0.02 * uniform();
        tag[count] = 0.0;
        op[count] = 1.0;
        count++;
    }
}

static void add(double x, double y, double z, double r)
{
    xyz[3 * count] = x;
    xyz[3 * count + 1] = y;
    xyz[3 * count + 2] = z;
    rad[count] = r;
    tag[count] = 1.0;
    op[count] = 1.0;
    count++;
}

/* n particles of radius r on the sphere of radius D about the bulk's centre, in random
 * directions (the coordinates in units of D first: D may be near DBL_MAX). */
static void add_shell(int n, double D, double r)
{
    for (int i = 0; i < n; ++i) {
        double u[3], s = 0;
        do {
            s = 0;
            for (int a = 0; a < 3; ++a) {
                u[a] = 2.0 * uniform() - 1.0;
                s += u[a] * u[a];
            }
        } while (s > 1.0 || s < 1e-4);
        s = sqrt(s);
        add(0.5 + u[0] / s * D, 0.5 + u[1] / s * D, 0.5 + u[2] / s * D, r);
    }
}

typedef struct frame {
    int w, h;
    float *rgba;   /* 4 per pixel */
} frame;

/* Renders the current particles (camera: eye, look_at, fov) through the public API; quality
 * "reference" or a preset with point_mode = mode_name. Returns the step's result. */
static insitu_result render(const char *name, bool reference, const double eye[3], double fov, frame *f)
{
    char d[600], text[4096];
    snprintf(d, sizeof d, "%s/%s", dir, name);
    mkdir(d, 0777);
    char render_sec[128];
    if (reference)
        snprintf(render_sec, sizeof render_sec, "quality = reference\n");
    else
        snprintf(render_sec, sizeof render_sec, "quality = high\npoint_mode = %s\n%s", mode_name, extra_render);
    snprintf(text, sizeof text,
             "[output]\ndirectory = %s\npattern = f_{step}.exr\npixel_type = float\nlog_level = info\n"
             "[camera main]\nposition = %.17g, %.17g, %.17g\nlook_at = 0.5, 0.5, 0.5\nfov = %g\n"
             "width = 64\nheight = 48\n"
             "[particles]\nsigma = 12\nkappa = 4\ncolor_by = tag\ncolormap = viridis\nrange = 0, 1\n"
             "opacity_by = op\nopacity_by_scale = linear\nopacity_by_range = 0, 1\n"
             "[render]\n%s",
             d, eye[0], eye[1], eye[2], fov, render_sec);
    insitu_desc desc = {0};
    desc.params_text = text;
    desc.params_name = "runaway.ini";
    desc.log = logger;
    insitu_context *ctx = NULL;
    insitu_result r = insitu_create(&desc, &ctx);
    CHECK_MSG(r == INSITU_OK, "%s", insitu_last_error(NULL));
    if (r != INSITU_OK)
        return r;
    insitu_attribute at[2] = {{"tag", INSITU_FLOAT64, tag, 0}, {"op", INSITU_FLOAT64, op, 0}};
    insitu_particles p;
    memset(&p, 0, sizeof p);
    p.count = count;
    p.position_dtype = INSITU_FLOAT64;
    p.xyz = xyz;
    p.radius_dtype = INSITU_FLOAT64;
    p.radius = rad;
    p.attribute_count = 2;
    p.attributes = at;
    last_info[0] = 0;
    r = insitu_set_particles(ctx, &p);
    CHECK_MSG(r == INSITU_OK, "%s", insitu_last_error(ctx));
    if (r == INSITU_OK) {
        r = insitu_step(ctx, 0, 0.0);
        CHECK_MSG(r == INSITU_OK, "%s: step failed: %s", name, insitu_last_error(ctx));
    }
    insitu_destroy(&ctx);
    memset(f, 0, sizeof *f);
    if (r != INSITU_OK)
        return r;
    char path[700];
    snprintf(path, sizeof path, "%s/f_000000.exr", d);
    insitu__exr_readback rb;
    insitu__msg m;
    r = insitu__exr_read(path, &rb, &m);
    CHECK_MSG(r == INSITU_OK, "%s", m.text);
    if (r != INSITU_OK)
        return r;
    f->w = rb.width;
    f->h = rb.height;
    f->rgba = malloc(sizeof(float) * 4 * (size_t)f->w * (size_t)f->h);
    static const char *ch[4] = {"R", "G", "B", "A"};
    for (int c = 0; c < 4; ++c) {
        const float *v = insitu__exr_find(&rb, ch[c]);
        CHECK(v != NULL);
        for (int i = 0; i < f->w * f->h; ++i)
            f->rgba[4 * i + c] = v ? v[i] : NAN;
    }
    insitu__exr_readback_free(&rb);
    return INSITU_OK;
}

/* Pixels of `got` that differ from `base` (bit for bit) where `cover` (the far particles
 * alone, by the reference) is transparent; *covered: pixels cover does not leave clear. */
static int differ_outside(const frame *got, const frame *base, const frame *cover, int *covered)
{
    int bad = 0;
    *covered = 0;
    for (int i = 0; i < got->w * got->h; ++i) {
        if (cover && cover->rgba && cover->rgba[4 * i + 3] != 0.0f) {
            (*covered)++;
            continue;
        }
        if (memcmp(&got->rgba[4 * i], &base->rgba[4 * i], 4 * sizeof(float)) != 0)
            bad++;
    }
    return bad;
}

static double rmse(const frame *a, const frame *b)
{
    double se = 0;
    int n = a->w * a->h * 4;
    for (int i = 0; i < n; ++i) {
        double d = (double)a->rgba[i] - b->rgba[i];
        se += isfinite(d) ? d * d : 1e30;
    }
    return sqrt(se / n);
}

static void fresh_dir(const char *name)
{
    snprintf(dir, sizeof dir, "%s/runaway_%s_%s_%d", INSITU_TEST_TMP, name, mode_name, (int)getpid());
    mkdir(INSITU_TEST_TMP, 0777);
    mkdir(dir, 0777);
}

static const double EYE[3] = {0.5, 0.5, 3.0};

/* The far ones (tag 1) alone, by the reference: the pixels they may cover. */
static void far_alone(const char *name, const double eye[3], double fov, frame *cover)
{
    static double sx[3 * NMAX], sr[NMAX], st[NMAX], so[NMAX];
    size_t n = count;
    memcpy(sx, xyz, sizeof sx);
    memcpy(sr, rad, sizeof sr);
    memcpy(st, tag, sizeof st);
    memcpy(so, op, sizeof so);
    count = 0;
    for (size_t i = 0; i < n; ++i)
        if (st[i] == 1.0) {
            add(sx[3 * i], sx[3 * i + 1], sx[3 * i + 2], sr[i]);
            op[count - 1] = so[i];
        }
    render(name, true, eye, fov, cover);
    memcpy(xyz, sx, sizeof sx);
    memcpy(rad, sr, sizeof sr);
    memcpy(tag, st, sizeof st);
    memcpy(op, so, sizeof so);
    count = n;
}

/* One far particle, then 2000, at each distance: the step succeeds, says how many were far
 * out, and leaves the bulk's frame as it was. */
static void far_out(void)
{
    fresh_dir("far");
    frame base;
    bulk();
    if (render("bulk", false, EYE, 30, &base) != INSITU_OK)
        return;
    static const double dist[] = {1e3, 1e5, 1e9, 1e30, 1e300, 1.7e308};
    for (size_t k = 0; k < sizeof dist / sizeof *dist; ++k) {
        for (int many = 0; many < 2; ++many) {
            bulk();
            int nfar;
            if (dist[k] > 1e308) {   /* both ends of double */
                add(dist[k], 0.5, 0.5, 0.02);
                add(-dist[k], 0.5, -dist[k], 0.02);
                nfar = 2;
                if (many) {
                    add(0.5, -dist[k], 0.5, 1e300);
                    nfar = 3;
                }
            } else if (!many) {
                add(dist[k], 0.5, 0.5, 0.02);
                nfar = 1;
            } else {
                add_shell(2000, dist[k], 0.02 * fmax(1.0, dist[k] * 1e-3));
                nfar = 2000;
            }
            char name[64];
            snprintf(name, sizeof name, "d%zu_%d", k, many);
            frame got, cover = {0};
            if (render(name, false, EYE, 30, &got) != INSITU_OK)
                continue;
            char want[96];
            snprintf(want, sizeof want, "%d particles far out", nfar);
            CHECK_MSG(strstr(last_info, want) != NULL, "distance %g: log line '%s' lacks '%s'", dist[k],
                      last_info, want);
            snprintf(name, sizeof name, "d%zu_%d_alone", k, many);
            far_alone(name, EYE, 30, &cover);
            int covered = 0;
            int bad = differ_outside(&got, &base, &cover, &covered);
            printf("%s: distance %g box lengths, %d far out: %d pixels covered by them, %d others differ "
                   "from the bulk alone\n", mode_name, dist[k], nfar, covered, bad);
            CHECK_MSG(bad == 0, "distance %g, %d far: %d pixels differ from the bulk's frame (want 0)", dist[k],
                      nfar, bad);
            free(got.rgba);
            free(cover.rgba);
        }
    }
    free(base.rgba);
}

/* A far particle in view, behind the bulk and (seen from afar) in front of it: the frame
 * against the reference renderer, and bit for bit the bulk's frame off the far one's pixels. */
static void far_in_view(void)
{
    fresh_dir("view");
    static const struct {
        double eye[3], fov;
        double at[3], r, op;
    } cases[3] = {
        {{0.5, 0.5, 3.0}, 30, {0.5, 0.5, -1000.0}, 150.0, 1.0},  /* behind: a backdrop */
        {{0.5, 0.5, 200.0}, 1.0, {0.5, 0.6, 100.0}, 0.25, 1.0},   /* in front, translucent */
        /* beyond float (moved in and scaled), its sigma 1e-299 of the others': a column of
         * optical depth about 10 */
        {{0.5, 0.5, 3.0}, 30, {0.5, 0.3, -1e300}, 1e299, 1e-299},
    };
    for (int c = 0; c < 3; ++c) {
        frame base, got, ref, cover;
        char name[32];
        bulk();
        snprintf(name, sizeof name, "bulk%d", c);
        if (render(name, false, cases[c].eye, cases[c].fov, &base) != INSITU_OK)
            return;
        add(cases[c].at[0], cases[c].at[1], cases[c].at[2], cases[c].r);
        op[count - 1] = cases[c].op;
        snprintf(name, sizeof name, "got%d", c);
        if (render(name, false, cases[c].eye, cases[c].fov, &got) != INSITU_OK)
            return;
        CHECK_MSG(strstr(last_info, "1 particles far out") != NULL, "log line '%s'", last_info);
        snprintf(name, sizeof name, "ref%d", c);
        if (render(name, true, cases[c].eye, cases[c].fov, &ref) != INSITU_OK)
            return;
        snprintf(name, sizeof name, "alone%d", c);
        far_alone(name, cases[c].eye, cases[c].fov, &cover);
        int covered = 0;
        int bad = differ_outside(&got, &base, &cover, &covered);
        double e = rmse(&got, &ref), e0 = rmse(&base, &ref);
        double tol = strcmp(mode_name, "exact") == 0 ? 2e-3 : 2e-2;
        printf("%s, case %d: %d pixels covered by the far one, %d others differ from the bulk's frame; "
               "RMSE against the reference %.3g (the bulk alone: %.3g), tolerance %g\n",
               mode_name, c, covered, bad, e, e0, tol);
        CHECK_MSG(covered > 100, "case %d: the far particle covers %d pixels (want > 100)", c, covered);
        CHECK_MSG(bad == 0, "case %d: %d pixels differ from the bulk's frame (want 0)", c, bad);
        CHECK_LE(e, tol);
        free(base.rgba);
        free(got.rgba);
        free(ref.rgba);
        free(cover.rgba);
    }
}

/* One context over several steps: the far particle comes, goes and comes back (matched by
 * index, then by id), with the hybrid mode off and on; every frame equals the bulk's own. */
static void steps(void)
{
    static const char *hybrid[2] = {"", "far_field_distance = 2.8\n"};
    for (int h = 0; h < 2; ++h)
        for (int by_id = 0; by_id < 2; ++by_id) {
            extra_render = hybrid[h];
            fresh_dir(by_id ? "steps_id" : "steps");
            frame base;
            bulk();
            char bname[32];
            snprintf(bname, sizeof bname, "bulk_h%d", h);
            if (render(bname, false, EYE, 30, &base) != INSITU_OK)
                return;
            char d[600], text[4096];
            snprintf(d, sizeof d, "%s/run", dir);
            mkdir(d, 0777);
            snprintf(text, sizeof text,
                     "[output]\ndirectory = %s\npattern = f_{step}.exr\npixel_type = float\nlog_level = info\n"
                     "[camera main]\nposition = 0.5, 0.5, 3\nlook_at = 0.5, 0.5, 0.5\nfov = 30\n"
                     "width = 64\nheight = 48\n"
                     "[particles]\nsigma = 12\nkappa = 4\ncolor_by = tag\ncolormap = viridis\nrange = 0, 1\n"
                     "opacity_by = op\nopacity_by_scale = linear\nopacity_by_range = 0, 1\n"
                     "[render]\nquality = high\npoint_mode = %s\n%s",
                     d, mode_name, extra_render);
            insitu_desc desc = {0};
            desc.params_text = text;
            desc.log = logger;
            insitu_context *ctx = NULL;
            CHECK_MSG(insitu_create(&desc, &ctx) == INSITU_OK, "%s", insitu_last_error(NULL));
            if (!ctx)
                return;
            static int64_t ids[NMAX];
            /* steps: 0 the bulk; 1 the bulk and one at 1e5; 2 the bulk again (the far one
             * gone); 3 the far one back at 1e9, first in the list; 4 the bulk */
            for (int st = 0; st < 5; ++st) {
                bulk();
                int nfar = 0;
                if (st == 1) {
                    add(1e5, 0.5, 0.5, 0.02);
                    nfar = 1;
                }
                for (size_t i = 0; i < count; ++i)
                    ids[i] = (int64_t)i;
                if (st == 3) {   /* first in the list: every slot moves */
                    memmove(xyz + 3, xyz, 3 * count * sizeof *xyz);
                    memmove(rad + 1, rad, count * sizeof *rad);
                    memmove(tag + 1, tag, count * sizeof *tag);
                    memmove(op + 1, op, count * sizeof *op);
                    memmove(ids + 1, ids, count * sizeof *ids);
                    count++;
                    xyz[0] = 0.5, xyz[1] = -1e9, xyz[2] = 0.5;
                    rad[0] = 0.02, tag[0] = 1.0, op[0] = 1.0, ids[0] = 999999;
                    nfar = 1;
                }
                insitu_attribute at[2] = {{"tag", INSITU_FLOAT64, tag, 0}, {"op", INSITU_FLOAT64, op, 0}};
                insitu_particles p;
                memset(&p, 0, sizeof p);
                p.count = count;
                p.position_dtype = INSITU_FLOAT64;
                p.xyz = xyz;
                p.radius_dtype = INSITU_FLOAT64;
                p.radius = rad;
                p.ids = by_id ? ids : NULL;
                p.attribute_count = 2;
                p.attributes = at;
                last_info[0] = 0;
                CHECK_EQ_INT(insitu_set_particles(ctx, &p), INSITU_OK);
                insitu_result r = insitu_step(ctx, st, st);
                CHECK_MSG(r == INSITU_OK, "step %d: %s", st, insitu_last_error(ctx));
                bool said = strstr(last_info, "1 particles far out") != NULL;
                CHECK_MSG(said == (nfar == 1), "step %d: log line '%s'", st, last_info);
                char path[700];
                snprintf(path, sizeof path, "%s/f_%06d.exr", d, st);
                insitu__exr_readback rb;
                insitu__msg m;
                if (r != INSITU_OK || insitu__exr_read(path, &rb, &m) != INSITU_OK) {
                    CHECK_MSG(false, "step %d: no frame", st);
                    continue;
                }
                static const char *ch[4] = {"R", "G", "B", "A"};
                int bad = 0;
                for (int c = 0; c < 4; ++c) {
                    const float *v = insitu__exr_find(&rb, ch[c]);
                    for (int i = 0; v && i < base.w * base.h; ++i)
                        bad += memcmp(&v[i], &base.rgba[4 * i + c], sizeof(float)) != 0;
                }
                printf("%s%s%s, step %d: %d values differ from the bulk's frame\n", mode_name,
                       by_id ? ", by id" : "", h ? ", hybrid" : "", st, bad);
                CHECK_MSG(bad == 0, "step %d%s%s: %d values differ from the bulk's frame (want 0)", st,
                          by_id ? " (by id)" : "", h ? " (hybrid)" : "", bad);
                insitu__exr_readback_free(&rb);
            }
            insitu_destroy(&ctx);
            free(base.rgba);
        }
    extra_render = "";
}

static void far_exact(void) { mode_name = "exact"; far_out(); }
static void far_project(void) { mode_name = "project"; far_out(); }
static void far_sample(void) { mode_name = "sample"; far_out(); }
static void view_exact(void) { mode_name = "exact"; far_in_view(); }
static void view_project(void) { mode_name = "project"; far_in_view(); }
static void view_sample(void) { mode_name = "sample"; far_in_view(); }
static void steps_exact(void) { mode_name = "exact"; steps(); }
static void steps_project(void) { mode_name = "project"; steps(); }
static void steps_sample(void) { mode_name = "sample"; steps(); }

CHECK_MAIN({"far_out_exact", far_exact}, {"far_out_project", far_project}, {"far_out_sample", far_sample},
           {"in_view_exact", view_exact}, {"in_view_project", view_project}, {"in_view_sample", view_sample},
           {"steps_exact", steps_exact}, {"steps_project", steps_project}, {"steps_sample", steps_sample})
