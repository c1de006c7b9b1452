/* test_exr.c -- EXR writer: pixels, attributes, compressions, layers, atomic replace. */
#define _POSIX_C_SOURCE 200809L
#include "check.h"
#include "util.h"
#include "exr_writer.h"
#include "exr_read.h"

#include <openexr.h>

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <stdint.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#ifndef INSITU_TEST_TMP
#error "INSITU_TEST_TMP must name a scratch folder"
#endif

/* ------------------------------------------------------------------ helpers */

static char case_dir[1024];

static void make_case_dir(const char *name)
{
    mkdir(INSITU_TEST_TMP, 0777);
    snprintf(case_dir, sizeof case_dir, "%s/exr_%s_%ld", INSITU_TEST_TMP, name, (long)getpid());
    if (mkdir(case_dir, 0777) != 0 && errno != EEXIST) {
        fprintf(stderr, "cannot create %s: %s\n", case_dir, strerror(errno));
        exit(1);
    }
}

static void in_case_dir(const char *file, char *out, size_t n)
{
    snprintf(out, n, "%s/%s", case_dir, file);
}

/* Removes the plain files in case_dir and the folder itself. */
static void remove_case_dir(void)
{
    DIR *d = opendir(case_dir);
    if (d) {
        struct dirent *e;
        char p[2048];
        while ((e = readdir(d)) != NULL) {
            if (strcmp(e->d_name, ".") == 0 || strcmp(e->d_name, "..") == 0)
                continue;
            snprintf(p, sizeof p, "%s/%s", case_dir, e->d_name);
            if (unlink(p) != 0)
                rmdir(p);
        }
        closedir(d);
    }
    rmdir(case_dir);
}

/* Number of entries in case_dir; *only* gets the single name when there is one. */
static int count_entries(char *only, size_t n)
{
    DIR *d = opendir(case_dir);
    int count = 0;
    if (!d)
        return -1;
    struct dirent *e;
    while ((e = readdir(d)) != NULL) {
        if (strcmp(e->d_name, ".") == 0 || strcmp(e->d_name, "..") == 0)
            continue;
        if (only && count == 0)
            snprintf(only, n, "%s", e->d_name);
        count++;
    }
    closedir(d);
    return count;
}

static unsigned char *slurp(const char *path, size_t *len)
{
    char *text = NULL;
    insitu__msg m = {{0}};
    if (insitu__read_file(path, &text, len, &m) != INSITU_OK)
        return NULL;
    return (unsigned char *)text;
}

/* An independent float -> half -> float quantizer (nearbyint rounds ties to even in the
 * default rounding mode), so the writer's bit twiddling is checked against plain arithmetic. */
static float ref_half(float x)
{
    if (isnan(x))
        return x;
    double a = fabs((double)x);
    double r;
    if (a >= 65520.0)
        r = INFINITY;
    else if (a < ldexp(1.0, -14))
        r = nearbyint(a * ldexp(1.0, 24)) * ldexp(1.0, -24);
    else {
        int e;
        frexp(a, &e);                       /* a in [2^(e-1), 2^e) */
        double ulp = ldexp(1.0, e - 11);    /* 10 stored mantissa bits */
        r = nearbyint(a / ulp) * ulp;
    }
    return (float)copysign(r, (double)x);
}

static bool same_float(float a, float b)
{
    if (isnan(a) || isnan(b))
        return isnan(a) && isnan(b);
    return memcmp(&a, &b, sizeof a) == 0;
}

static uint32_t hash32(uint32_t x)
{
    x ^= x >> 16;
    x *= 0x7feb352du;
    x ^= x >> 15;
    x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}

/* Values spread over the whole float range half can hold and beyond: random sign,
 * exponent 2^-30 .. 2^17 and mantissa. */
static float wild_value(uint32_t i)
{
    uint32_t h = hash32(i * 2654435761u + 12345u);
    double mant = 1.0 + (double)(h & 0xffffff) / 16777216.0;
    int e = (int)((h >> 24) % 48) - 30;
    double v = ldexp(mant, e);
    return (float)((hash32(h) & 1) ? -v : v);
}

/* Smooth premultiplied-looking content for the lossy codecs. */
static float smooth_value(int ch, int x, int y, int w, int h)
{
    double u = (x + 0.5) / w, v = (y + 0.5) / h;
    double a = 0.5 + 0.4 * sin(3.0 * u + 2.0 * v + ch);
    if (ch == 3)
        return (float)a;
    return (float)(a * (0.3 + 0.6 * u * v + 0.1 * ch * cos(4.0 * v)));
}

static insitu__exr_image base_image(int w, int h, bool half)
{
    insitu__exr_image img;
    memset(&img, 0, sizeof img);
    img.width = w;
    img.height = h;
    img.half = half;
    img.compression = INSITU__COMPRESS_ZIP;
    img.step = 7;
    img.time = 0.5;
    return img;
}

static void add_channel(insitu__exr_image *img, const char *name, const float *data, bool ff)
{
    insitu__exr_channel *c = &img->channels[img->channel_count++];
    c->name = name;
    c->data = data;
    c->force_float = ff;
}

/* Opens the file with OpenEXRCore directly to look at what readback does not return. */
static exr_context_t open_raw(const char *path)
{
    exr_context_t ctx = NULL;
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    if (exr_start_read(&ctx, path, &init) != EXR_ERR_SUCCESS)
        return NULL;
    return ctx;
}

/* ------------------------------------------------------------------ cases */

static void roundtrip_half(void)
{
    make_case_dir("roundtrip_half");
    const int w = 53, h = 37;
    size_t n = (size_t)w * h;
    float *r = malloc(n * sizeof *r), *g = malloc(n * sizeof *g);
    CHECK(r && g);
    if (!r || !g)
        return;
    /* Edge values first: ties, overflow, denormals, signed zero, NaN, inf. */
    static const float special[] = {
        0.0f, -0.0f, 1.0f, -2.0f, 0.5f, 65504.0f, 65519.0f, 65520.0f, 1e6f, -1e6f,
        5.9604644775390625e-08f /* 2^-24 */, 2.98023223876953125e-08f /* 2^-25: tie to 0 */,
        4.4703483581542969e-08f /* 1.5 * 2^-25 -> 2^-24 */, 6.103515625e-05f /* 2^-14 */,
        6.0975551605224609e-05f /* largest denormal */, 1.0f + 1.0f / 2048.0f /* tie, even */,
        1.0f + 3.0f / 2048.0f /* tie, odd -> up */, 1.0f + 1.0f / 4096.0f, 1e-10f, 3.14159265f,
        (float)NAN, (float)INFINITY, -(float)INFINITY, 1.0009765625f /* 1 + 2^-10 */};
    size_t ns = sizeof special / sizeof special[0];
    for (size_t i = 0; i < n; ++i) {
        r[i] = i < ns ? special[i] : wild_value((uint32_t)i);
        /* exactly representable halves: k * 2^e with 11-bit k */
        g[i] = ldexpf((float)(hash32((uint32_t)i) % 2048), (int)(i % 30) - 24);
    }
    insitu__exr_image img = base_image(w, h, true);
    add_channel(&img, "R", r, false);
    add_channel(&img, "G", g, false);
    char path[2048];
    in_case_dir("half.exr", path, sizeof path);
    insitu__msg m = {{0}};
    insitu_result res = insitu__exr_write(path, &img, &m);
    CHECK_MSG(res == INSITU_OK, "%s", m.text);
    insitu__exr_readback rb;
    res = insitu__exr_read(path, &rb, &m);
    CHECK_MSG(res == INSITU_OK, "%s", m.text);
    if (res == INSITU_OK) {
        CHECK_EQ_INT(rb.width, w);
        CHECK_EQ_INT(rb.height, h);
        CHECK_EQ_INT(rb.channel_count, 2);
        const float *rr = insitu__exr_find(&rb, "R"), *gg = insitu__exr_find(&rb, "G");
        CHECK(rr && gg);
        CHECK(insitu__exr_find(&rb, "B") == NULL);
        for (int c = 0; c < rb.channel_count; ++c)
            CHECK_EQ_INT(rb.channel_is_half[c], 1);
        int bad_ref = 0, bad_rel = 0, bad_exact = 0;
        for (size_t i = 0; rr && gg && i < n; ++i) {
            if (!same_float(rr[i], ref_half(r[i])) && bad_ref++ < 5)
                fprintf(stderr, "R[%zu]: %.9g -> %.9g, want %.9g\n", i, r[i], rr[i],
                        ref_half(r[i]));
            double a = fabs((double)r[i]);
            if (a >= ldexp(1.0, -14) && a <= 65504.0 &&
                !(fabs((double)rr[i] - r[i]) <= ldexp(a, -11)) && bad_rel++ < 5)
                fprintf(stderr, "R[%zu]: %.9g -> %.9g beyond 2^-11 relative\n", i, r[i], rr[i]);
            if (!same_float(gg[i], g[i]) && bad_exact++ < 5)
                fprintf(stderr, "G[%zu]: %.9g -> %.9g, representable so want exact\n", i, g[i],
                        gg[i]);
        }
        CHECK_EQ_INT(bad_ref, 0);
        CHECK_EQ_INT(bad_rel, 0);
        CHECK_EQ_INT(bad_exact, 0);
        /* The edge values by name, so a failure says which rule broke. */
        if (rr) {
            CHECK(signbit(rr[1]) && rr[1] == 0.0f);
            CHECK_EQ_INT(rr[6] == 65504.0f, 1);
            CHECK(isinf(rr[7]) && rr[7] > 0);
            CHECK(isinf(rr[9]) && rr[9] < 0);
            CHECK(rr[11] == 0.0f);
            CHECK(rr[12] == ldexpf(1.0f, -24));
            CHECK(rr[15] == 1.0f);
            CHECK(rr[16] == 1.0f + 4.0f / 2048.0f);
            CHECK(isnan(rr[20]));
        }
        insitu__exr_readback_free(&rb);
        CHECK(rb.channel_data[0] == NULL && rb.channel_count == 0);
    }
    free(r);
    free(g);
    remove_case_dir();
}

static void roundtrip_float(void)
{
    make_case_dir("roundtrip_float");
    const int w = 41, h = 70;
    size_t n = (size_t)w * h;
    float *d[3];
    for (int c = 0; c < 3; ++c) {
        d[c] = malloc(n * sizeof(float));
        CHECK(d[c] != NULL);
        if (!d[c])
            return;
        for (size_t i = 0; i < n; ++i) {
            uint32_t bits = hash32((uint32_t)(i * 3 + (size_t)c));
            if ((bits & 0x7f800000u) == 0x7f800000u)
                bits &= ~0x40000000u;       /* keep NaN payloads out; they need not survive */
            memcpy(&d[c][i], &bits, sizeof bits);
        }
    }
    d[0][0] = 1e30f;
    d[0][1] = -1e-40f;                          /* float denormal */
    d[0][2] = 70000.0f;                         /* beyond half */
    insitu__exr_image img = base_image(w, h, false);
    add_channel(&img, "R", d[0], false);
    add_channel(&img, "G", d[1], false);
    add_channel(&img, "B", d[2], false);
    char path[2048];
    in_case_dir("float.exr", path, sizeof path);
    insitu__msg m = {{0}};
    insitu_result res = insitu__exr_write(path, &img, &m);
    CHECK_MSG(res == INSITU_OK, "%s", m.text);
    insitu__exr_readback rb;
    res = insitu__exr_read(path, &rb, &m);
    CHECK_MSG(res == INSITU_OK, "%s", m.text);
    if (res == INSITU_OK) {
        CHECK_EQ_INT(rb.compression, INSITU__COMPRESS_ZIP);
        const char *names[3] = {"R", "G", "B"};
        for (int c = 0; c < 3; ++c) {
            const float *got = insitu__exr_find(&rb, names[c]);
            CHECK(got != NULL);
            if (!got)
                continue;
            CHECK_EQ_INT(rb.channel_is_half[c], 0);
            CHECK_MSG(memcmp(got, d[c], n * sizeof(float)) == 0, "channel %s not bit exact",
                      names[c]);
        }
        insitu__exr_readback_free(&rb);
    }
    for (int c = 0; c < 3; ++c)
        free(d[c]);
    remove_case_dir();
}

static void attributes(void)
{
    make_case_dir("attributes");
    const int w = 8, h = 4;
    float px[32];
    for (int i = 0; i < 32; ++i)
        px[i] = (float)i / 32.0f;
    /* ~20 KB of params text, with the characters an ini file has. */
    size_t plen = 20000;
    char *params = malloc(plen + 1);
    CHECK(params != NULL);
    if (!params)
        return;
    for (size_t i = 0; i < plen; ++i) {
        static const char alphabet[] = "abcdefghijklmnopqrstuvwxyz [] = # ; . / {step} 0123456789";
        params[i] = (i % 61 == 60) ? '\n' : alphabet[hash32((uint32_t)i) % (sizeof alphabet - 1)];
    }
    params[plen] = '\0';

    static const int64_t steps[] = {42, 0, -5, INT32_MAX, (int64_t)INT32_MAX + 1, INT32_MIN,
                                    (int64_t)INT32_MIN - 1, 123456789012LL, INT64_MAX, INT64_MIN};
    for (size_t s = 0; s < sizeof steps / sizeof steps[0]; ++s) {
        insitu__exr_image img = base_image(w, h, true);
        add_channel(&img, "A", px, false);
        img.step = steps[s];
        img.time = 1.0 / 3.0 + (double)s;
        img.has_matrices = true;
        for (int i = 0; i < 16; ++i) {
            img.world_to_camera[i] = (float)(i * 0.25 - 1.0 + s);
            img.world_to_ndc[i] = (float)(1.0 / (i + 1.5)) - (float)s;
        }
        img.params_text = params;
        img.camera_name = "front";
        char path[2048];
        in_case_dir("attrs.exr", path, sizeof path);
        insitu__msg m = {{0}};
        insitu_result res = insitu__exr_write(path, &img, &m);
        CHECK_MSG(res == INSITU_OK, "%s", m.text);
        insitu__exr_readback rb;
        res = insitu__exr_read(path, &rb, &m);
        CHECK_MSG(res == INSITU_OK, "%s", m.text);
        if (res != INSITU_OK)
            continue;
        CHECK_MSG(rb.step == steps[s], "step %lld read back as %lld", (long long)steps[s],
                  (long long)rb.step);
        CHECK(rb.time == img.time);
        CHECK(memcmp(rb.world_to_camera, img.world_to_camera, sizeof rb.world_to_camera) == 0);
        CHECK(memcmp(rb.world_to_ndc, img.world_to_ndc, sizeof rb.world_to_ndc) == 0);
        CHECK(rb.params_text && strcmp(rb.params_text, params) == 0);
        CHECK(rb.camera_name && strcmp(rb.camera_name, "front") == 0);
        insitu__exr_readback_free(&rb);

        /* What a compositing tool sees: the plain int (saturated), stepString only when
         * the int cannot hold the step, the software tag, m44f types. */
        exr_context_t ctx = open_raw(path);
        CHECK(ctx != NULL);
        if (!ctx)
            continue;
        int32_t v = 0;
        CHECK(exr_attr_get_int(ctx, 0, "insitu.step", &v) == EXR_ERR_SUCCESS);
        int64_t sat = steps[s] > INT32_MAX ? INT32_MAX : steps[s] < INT32_MIN ? INT32_MIN : steps[s];
        CHECK_EQ_INT(v, sat);
        int32_t len = 0;
        const char *str = NULL;
        exr_result_t rv = exr_attr_get_string(ctx, 0, "insitu.stepString", &len, &str);
        if (sat == steps[s])
            CHECK_EQ_INT(rv, EXR_ERR_NO_ATTR_BY_NAME);
        else
            CHECK(rv == EXR_ERR_SUCCESS && str && strtoll(str, NULL, 10) == steps[s]);
        rv = exr_attr_get_string(ctx, 0, "software", &len, &str);
        CHECK(rv == EXR_ERR_SUCCESS && str && len == 6 && memcmp(str, "insitu", 6) == 0);
        const exr_attribute_t *a = NULL;
        CHECK(exr_get_attribute_by_name(ctx, 0, "worldToNDC", &a) == EXR_ERR_SUCCESS && a &&
              a->type == EXR_ATTR_M44F);
        exr_finish(&ctx);
    }

    /* Optional attributes absent: none written, none read back. */
    insitu__exr_image img = base_image(w, h, false);
    add_channel(&img, "A", px, false);
    char path[2048];
    in_case_dir("bare.exr", path, sizeof path);
    insitu__msg m = {{0}};
    insitu_result res = insitu__exr_write(path, &img, &m);
    CHECK_MSG(res == INSITU_OK, "%s", m.text);
    insitu__exr_readback rb;
    res = insitu__exr_read(path, &rb, &m);
    CHECK_MSG(res == INSITU_OK, "%s", m.text);
    if (res == INSITU_OK) {
        CHECK_EQ_INT(rb.step, 7);
        CHECK(rb.time == 0.5);
        CHECK(rb.params_text == NULL);
        CHECK(rb.camera_name == NULL);
        CHECK(rb.world_to_camera[0] == 0.0f && rb.world_to_ndc[15] == 0.0f);
        insitu__exr_readback_free(&rb);
    }
    exr_context_t ctx = open_raw(path);
    CHECK(ctx != NULL);
    if (ctx) {
        const exr_attribute_t *a = NULL;
        CHECK_EQ_INT(exr_get_attribute_by_name(ctx, 0, "worldToCamera", &a),
                     EXR_ERR_NO_ATTR_BY_NAME);
        CHECK_EQ_INT(exr_get_attribute_by_name(ctx, 0, "insitu.params", &a),
                     EXR_ERR_NO_ATTR_BY_NAME);
        exr_finish(&ctx);
    }
    free(params);
    remove_case_dir();
}

/* Tolerances for the lossy codecs on smooth content in [0, 1] (see smooth_value), against
 * the half-quantized input:
 *  - PXR24 rounds FLOAT to 24 bits (15 stored mantissa bits), relative error <= 2^-16;
 *    allowed 2^-15 (measured 1.52e-5). Lossless on HALF.
 *  - B44/B44A code each 4x4 HALF block as 6-bit differences whose step grows with the
 *    block's spread; these gradients spread < 0.05 per block, which costs a couple of half
 *    ulps: allowed 2e-3, 4 ulps at 1.0 (measured 9.8e-4). FLOAT channels pass unchanged.
 *  - DWAA/DWAB (default level 45) quantize 8x8 DCT coefficients of R, G, B; allowed 1e-2,
 *    1 % of full scale, which smooth content stays well inside. A and Z are lossless.
 *    OpenEXRCore 3.1 cannot write DWA at all; there the write must fail cleanly. */
static int unsupported_count(void)
{
    int n = 0;
    for (int k = INSITU__COMPRESS_NONE; k <= INSITU__COMPRESS_DWAB; ++k)
        n += !insitu__exr_compression_supported((insitu__compression)k);
    return n;
}

static void compressions(void)
{
    make_case_dir("compressions");
    const int w = 67, h = 301;                  /* partial 4x4 / 8x8 blocks and chunks */
    size_t n = (size_t)w * h;
    float *rgba[4], *z = malloc(n * sizeof(float));
    CHECK(z != NULL);
    if (!z)
        return;
    for (int c = 0; c < 4; ++c) {
        rgba[c] = malloc(n * sizeof(float));
        CHECK(rgba[c] != NULL);
        if (!rgba[c])
            return;
        for (int y = 0; y < h; ++y)
            for (int x = 0; x < w; ++x)
                rgba[c][(size_t)y * w + x] = smooth_value(c, x, y, w, h);
    }
    for (size_t i = 0; i < n; ++i)
        z[i] = 10.0f + wild_value((uint32_t)i) * 1e-3f;   /* depth: float, any bits */

    static const char *const names[4] = {"R", "G", "B", "A"};
    for (int half = 1; half >= 0; --half) {
        for (int k = INSITU__COMPRESS_NONE; k <= INSITU__COMPRESS_DWAB; ++k) {
            insitu__compression comp = (insitu__compression)k;
            insitu__exr_image img = base_image(w, h, half != 0);
            img.compression = comp;
            for (int c = 0; c < 4; ++c)
                add_channel(&img, names[c], rgba[c], false);
            add_channel(&img, "Z", z, true);
            char path[2048];
            snprintf(path, sizeof path, "%s/c%d_%d.exr", case_dir, k, half);
            insitu__msg m = {{0}};
            bool dwa_kind = comp == INSITU__COMPRESS_DWAA || comp == INSITU__COMPRESS_DWAB;
            /* Every codec but DWA is in OpenEXRCore since 3.1; DWA came later. Where the
             * library lacks it, the write must fail cleanly and leave nothing behind. */
            bool supported = insitu__exr_compression_supported(comp);
            CHECK_MSG(supported || dwa_kind, "compression %d reported unsupported", k);
            if (!supported) {
                CHECK_EQ_INT(insitu__exr_write(path, &img, &m), INSITU_ERR_EXR);
                CHECK_MSG(strstr(m.text, path) != NULL, "message: %s", m.text);
                struct stat st;
                CHECK(stat(path, &st) != 0 && errno == ENOENT);
                continue;
            }
            insitu_result res = insitu__exr_write(path, &img, &m);
            CHECK_MSG(res == INSITU_OK, "compression %d half %d: %s", k, half, m.text);
            insitu__exr_readback rb;
            res = insitu__exr_read(path, &rb, &m);
            CHECK_MSG(res == INSITU_OK, "compression %d half %d: %s", k, half, m.text);
            if (res != INSITU_OK)
                continue;
            CHECK_EQ_INT(rb.compression, comp);
            bool lossy_colour = comp == INSITU__COMPRESS_B44 || comp == INSITU__COMPRESS_B44A ||
                                comp == INSITU__COMPRESS_DWAA || comp == INSITU__COMPRESS_DWAB ||
                                (comp == INSITU__COMPRESS_PXR24 && !half);
            for (int c = 0; c < 4; ++c) {
                const float *got = insitu__exr_find(&rb, names[c]);
                CHECK(got != NULL);
                if (!got)
                    continue;
                bool dwa = comp == INSITU__COMPRESS_DWAA || comp == INSITU__COMPRESS_DWAB;
                bool b44 = comp == INSITU__COMPRESS_B44 || comp == INSITU__COMPRESS_B44A;
                bool exact = !lossy_colour || (dwa && c == 3) || (b44 && !half);
                double worst = 0.0, worst_rel = 0.0;
                size_t mismatches = 0;
                for (size_t i = 0; i < n; ++i) {
                    float want = half ? ref_half(rgba[c][i]) : rgba[c][i];
                    if (!same_float(got[i], want))
                        mismatches++;
                    double e = fabs((double)got[i] - want);
                    if (!(e <= worst))
                        worst = e;
                    if (want != 0.0f && !(e / fabs(want) <= worst_rel))
                        worst_rel = e / fabs(want);
                }
                if (exact) {
                    CHECK_MSG(mismatches == 0, "compression %d half %d channel %s: %zu values "
                              "differ (max %.3g)", k, half, names[c], mismatches, worst);
                } else if (comp == INSITU__COMPRESS_PXR24) {
                    CHECK_LE(worst_rel, ldexp(1.0, -15));
                } else if (b44) {
                    CHECK_LE(worst, 2e-3);
                } else {
                    CHECK_LE(worst, 1e-2);
                }
            }
            const float *gz = insitu__exr_find(&rb, "Z");
            CHECK(gz != NULL);
            if (gz) {
                CHECK_EQ_INT(rb.channel_is_half[4], 0);
                double worst_rel = 0.0;
                for (size_t i = 0; i < n; ++i) {
                    double e = fabs((double)gz[i] - z[i]) / fabs((double)z[i]);
                    if (!(e <= worst_rel))
                        worst_rel = e;
                }
                if (comp == INSITU__COMPRESS_PXR24)
                    CHECK_LE(worst_rel, ldexp(1.0, -15));
                else
                    CHECK_MSG(memcmp(gz, z, n * sizeof(float)) == 0,
                              "compression %d: Z not bit exact (max rel %.3g)", k, worst_rel);
            }
            insitu__exr_readback_free(&rb);
        }
    }
    for (int c = 0; c < 4; ++c)
        free(rgba[c]);
    free(z);
    CHECK_EQ_INT(count_entries(NULL, 0), 2 * 10 - 2 * unsupported_count());
    remove_case_dir();
}

static void layers(void)
{
    make_case_dir("layers");
    static const char *const names[13] = {"R", "G", "B", "A", "Z", "grid.R", "grid.G", "grid.B",
                                          "grid.A", "points.R", "points.G", "points.B",
                                          "points.A"};
    const int w = 19, h = 23;
    size_t n = (size_t)w * h;
    float *data[13];
    for (int c = 0; c < 13; ++c) {
        data[c] = malloc(n * sizeof(float));
        CHECK(data[c] != NULL);
        if (!data[c])
            return;
        /* distinct per channel and exactly representable in half: a mix-up shows */
        for (size_t i = 0; i < n; ++i)
            data[c][i] = (float)(c * 128 + (int)(i % 127)) / 16.0f;
    }
    insitu__exr_image img = base_image(w, h, true);
    for (int c = 0; c < 13; ++c)
        add_channel(&img, names[c], data[c], c == 4);
    char path[2048];
    in_case_dir("layers.exr", path, sizeof path);
    insitu__msg m = {{0}};
    insitu_result res = insitu__exr_write(path, &img, &m);
    CHECK_MSG(res == INSITU_OK, "%s", m.text);
    insitu__exr_readback rb;
    res = insitu__exr_read(path, &rb, &m);
    CHECK_MSG(res == INSITU_OK, "%s", m.text);
    if (res == INSITU_OK) {
        CHECK_EQ_INT(rb.channel_count, 13);
        for (int i = 1; i < rb.channel_count; ++i)
            CHECK_MSG(strcmp(rb.channel_names[i - 1], rb.channel_names[i]) < 0,
                      "header channels not sorted: '%s' before '%s'", rb.channel_names[i - 1],
                      rb.channel_names[i]);
        for (int c = 0; c < 13; ++c) {
            const float *got = insitu__exr_find(&rb, names[c]);
            CHECK_MSG(got != NULL, "channel %s missing", names[c]);
            if (!got)
                continue;
            int idx = -1;
            for (int i = 0; i < rb.channel_count; ++i)
                if (strcmp(rb.channel_names[i], names[c]) == 0)
                    idx = i;
            CHECK_EQ_INT(rb.channel_is_half[idx], c == 4 ? 0 : 1);
            CHECK_MSG(memcmp(got, data[c], n * sizeof(float)) == 0, "channel %s differs",
                      names[c]);
        }
        insitu__exr_readback_free(&rb);
    }

    /* Bad channel sets are refused before any file is made. */
    insitu__exr_image bad = img;
    bad.channels[5].name = "R";
    CHECK_EQ_INT(insitu__exr_write(path, &bad, &m), INSITU_ERR_INVALID_ARGUMENT);
    CHECK(strstr(m.text, "'R'") != NULL);
    bad = img;
    bad.channels[2].data = NULL;
    CHECK_EQ_INT(insitu__exr_write(path, &bad, &m), INSITU_ERR_INVALID_ARGUMENT);
    bad = img;
    bad.channel_count = INSITU__EXR_MAX_CHANNELS + 1;
    CHECK_EQ_INT(insitu__exr_write(path, &bad, &m), INSITU_ERR_INVALID_ARGUMENT);
    bad = img;
    bad.channel_count = 0;
    CHECK_EQ_INT(insitu__exr_write(path, &bad, &m), INSITU_ERR_INVALID_ARGUMENT);
    bad = img;
    bad.width = 0;
    CHECK_EQ_INT(insitu__exr_write(path, &bad, &m), INSITU_ERR_INVALID_ARGUMENT);
    bad = img;
    bad.compression = (insitu__compression)42;
    CHECK_EQ_INT(insitu__exr_write(path, &bad, &m), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_EQ_INT(insitu__exr_write(NULL, &img, &m), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_EQ_INT(insitu__exr_write(path, NULL, &m), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_EQ_INT(count_entries(NULL, 0), 1);
    for (int c = 0; c < 13; ++c)
        free(data[c]);
    remove_case_dir();
}

static insitu_result write_frame(const char *path, int64_t step, int w, int h,
                                 insitu__compression comp, float *buf, insitu__msg *m)
{
    for (size_t i = 0; i < (size_t)w * h; ++i)
        buf[i] = (float)step + (float)(i % 101) * 0.25f;
    insitu__exr_image img = base_image(w, h, false);
    img.compression = comp;
    img.step = step;
    add_channel(&img, "R", buf, false);
    return insitu__exr_write(path, &img, m);
}

static void temp_file_and_rename(void)
{
    make_case_dir("temp_file_and_rename");
    char path[4096], name[256];
    in_case_dir("frame.exr", path, sizeof path);
    const int w = 256, h = 256;                 /* 256 KiB of uncompressed float */
    float *buf = malloc((size_t)w * h * sizeof(float));
    CHECK(buf != NULL);
    if (!buf)
        return;
    insitu__msg m = {{0}};

    CHECK_EQ_INT(write_frame(path, 1, 16, 16, INSITU__COMPRESS_ZIP, buf, &m), INSITU_OK);
    CHECK_EQ_INT(count_entries(name, sizeof name), 1);
    CHECK(strcmp(name, "frame.exr") == 0);

    /* Over an existing file: replaced. */
    CHECK_EQ_INT(write_frame(path, 2, 32, 8, INSITU__COMPRESS_PIZ, buf, &m), INSITU_OK);
    CHECK_EQ_INT(count_entries(name, sizeof name), 1);
    insitu__exr_readback rb;
    insitu_result res = insitu__exr_read(path, &rb, &m);
    CHECK_MSG(res == INSITU_OK, "%s", m.text);
    if (res == INSITU_OK) {
        CHECK_EQ_INT(rb.step, 2);
        CHECK_EQ_INT(rb.width, 32);
        CHECK_EQ_INT(rb.compression, INSITU__COMPRESS_PIZ);
        insitu__exr_readback_free(&rb);
    }
    size_t old_len = 0;
    unsigned char *old = slurp(path, &old_len);
    CHECK(old != NULL && old_len > 0);

    /* A write that runs into the file size limit (EFBIG) in a child process. */
    fflush(NULL);
    pid_t pid = fork();
    CHECK(pid >= 0);
    if (pid == 0) {
        signal(SIGXFSZ, SIG_IGN);
        struct rlimit rl = {8192, 8192};
        if (setrlimit(RLIMIT_FSIZE, &rl) != 0)
            _exit(3);
        insitu__msg cm = {{0}};
        insitu_result r = write_frame(path, 3, w, h, INSITU__COMPRESS_NONE, buf, &cm);
        int bad = 0;
        if (r != INSITU_ERR_IO) {
            fprintf(stderr, "child: got result %d, want INSITU_ERR_IO: %s\n", (int)r, cm.text);
            bad = 1;
        }
        if (!strstr(cm.text, path) || !strstr(cm.text, strerror(EFBIG))) {
            fprintf(stderr, "child: message does not name the path and EFBIG: %s\n", cm.text);
            bad = 1;
        }
        fflush(stderr);
        free(old);
        free(buf);
        _exit(bad);
    }
    int status = 0;
    if (pid > 0) {
        CHECK(waitpid(pid, &status, 0) == pid);
        CHECK_MSG(WIFEXITED(status) && WEXITSTATUS(status) == 0, "child status %d", status);
    }
    size_t now_len = 0;
    unsigned char *now = slurp(path, &now_len);
    CHECK(now != NULL && now_len == old_len && memcmp(now, old, old_len) == 0);
    free(now);
    CHECK_EQ_INT(count_entries(name, sizeof name), 1);
    CHECK(strcmp(name, "frame.exr") == 0);

    /* rename(2) itself failing: the target is a directory. The temp file must go. */
    char dirpath[4096];
    in_case_dir("adir.exr", dirpath, sizeof dirpath);
    CHECK(mkdir(dirpath, 0777) == 0);
    res = write_frame(dirpath, 4, 16, 16, INSITU__COMPRESS_ZIP, buf, &m);
    CHECK_EQ_INT(res, INSITU_ERR_IO);
    CHECK_MSG(strstr(m.text, dirpath) != NULL, "message: %s", m.text);
    CHECK_EQ_INT(count_entries(NULL, 0), 2);
    struct stat st;
    CHECK(stat(dirpath, &st) == 0 && S_ISDIR(st.st_mode));
    rmdir(dirpath);

    /* The old frame still reads after all that. */
    res = insitu__exr_read(path, &rb, &m);
    CHECK_MSG(res == INSITU_OK, "%s", m.text);
    if (res == INSITU_OK) {
        CHECK_EQ_INT(rb.step, 2);
        insitu__exr_readback_free(&rb);
    }
    free(old);
    free(buf);
    remove_case_dir();
}

static void unwritable_dir(void)
{
    make_case_dir("unwritable_dir");
    float px[4] = {0.0f, 0.25f, 0.5f, 1.0f};
    insitu__exr_image img = base_image(2, 2, true);
    add_channel(&img, "R", px, false);
    insitu__msg m = {{0}};
    char path[4096];

    /* A folder that does not exist. */
    snprintf(path, sizeof path, "%s/missing/deeper/f.exr", case_dir);
    CHECK_EQ_INT(insitu__exr_write(path, &img, &m), INSITU_ERR_IO);
    CHECK_MSG(strstr(m.text, path) != NULL, "message does not name the path: %s", m.text);
    CHECK_MSG(strstr(m.text, strerror(ENOENT)) != NULL, "message lacks the cause: %s", m.text);

    /* A "folder" that is a regular file. */
    char file[2048];
    in_case_dir("plain_file", file, sizeof file);
    FILE *f = fopen(file, "w");
    CHECK(f != NULL);
    if (f)
        fclose(f);
    snprintf(path, sizeof path, "%s/f.exr", file);
    CHECK_EQ_INT(insitu__exr_write(path, &img, &m), INSITU_ERR_IO);
    CHECK_MSG(strstr(m.text, path) != NULL, "message does not name the path: %s", m.text);
    CHECK_MSG(strstr(m.text, strerror(ENOTDIR)) != NULL, "message lacks the cause: %s", m.text);

    /* A folder without write permission (only meaningful when not root). */
    if (geteuid() != 0) {
        char ro[2048];
        in_case_dir("readonly", ro, sizeof ro);
        CHECK(mkdir(ro, 0555) == 0);
        snprintf(path, sizeof path, "%s/f.exr", ro);
        CHECK_EQ_INT(insitu__exr_write(path, &img, &m), INSITU_ERR_IO);
        CHECK_MSG(strstr(m.text, path) != NULL, "message does not name the path: %s", m.text);
        rmdir(ro);
    }

    /* Nothing was left behind but the plain file. */
    CHECK_EQ_INT(count_entries(NULL, 0), 1);

    /* Reading a file that is not there is an IO error naming it. */
    insitu__exr_readback rb;
    snprintf(path, sizeof path, "%s/missing.exr", case_dir);
    CHECK_EQ_INT(insitu__exr_read(path, &rb, &m), INSITU_ERR_IO);
    CHECK_MSG(strstr(m.text, path) != NULL, "message does not name the path: %s", m.text);
    /* Nor is a file that is not an EXR accepted. */
    CHECK(insitu__exr_read(file, &rb, &m) != INSITU_OK);
    CHECK(rb.channel_count == 0 && rb.params_text == NULL);
    remove_case_dir();
}

CHECK_MAIN({"roundtrip_half", roundtrip_half}, {"roundtrip_float", roundtrip_float},
           {"attributes", attributes}, {"compressions", compressions}, {"layers", layers},
           {"temp_file_and_rename", temp_file_and_rename}, {"unwritable_dir", unwritable_dir})
