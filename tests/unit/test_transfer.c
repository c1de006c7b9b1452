/* test_transfer.c -- scalar scaling, opacity curves and LUTs, data ranges. */
#include "util.h"
#include "colormap.h"
#include "transfer.h"

#include "check.h"

#include <stdint.h>

static insitu__transfer make_tf(double lo, double hi, bool log_scale)
{
    insitu__transfer tf;
    memset(&tf, 0, sizeof tf);
    tf.log_scale = log_scale;
    tf.range[0] = lo;
    tf.range[1] = hi;
    tf.curve_count = 1;
    tf.curve_xi[0] = 1.0;
    tf.opacity_scale = 1.0;
    return tf;
}

/* t of v, and whether it was valid. */
static void check_scale(const insitu__transfer *tf, double v, bool valid, double want)
{
    double t = -1.0;
    bool ok = insitu__transfer_scale(tf, v, &t);
    CHECK_MSG(ok == valid, "scale(%g) returned %d, want %d", v, (int)ok, (int)valid);
    CHECK_NEAR(t, want, 1e-12);
}

static void scale_linear(void)
{
    insitu__transfer tf = make_tf(2.0, 6.0, false);
    check_scale(&tf, 2.0, true, 0.0);
    check_scale(&tf, 3.0, true, 0.25);
    check_scale(&tf, 4.0, true, 0.5);
    check_scale(&tf, 6.0, true, 1.0);
    check_scale(&tf, 1.0, true, 0.0);    /* clamped below */
    check_scale(&tf, -1e300, true, 0.0);
    check_scale(&tf, 10.0, true, 1.0);   /* clamped above */
    check_scale(&tf, 1e300, true, 1.0);
    check_scale(&tf, NAN, false, 0.0);
    check_scale(&tf, INFINITY, false, 0.0);
    check_scale(&tf, -INFINITY, false, 0.0);
    /* Negative ranges work the same way. */
    tf = make_tf(-10.0, -2.0, false);
    check_scale(&tf, -6.0, true, 0.5);
    check_scale(&tf, 0.0, true, 1.0);
    /* A degenerate range puts everything in the middle. */
    tf = make_tf(3.0, 3.0, false);
    check_scale(&tf, 3.0, true, 0.5);
    check_scale(&tf, -7.0, true, 0.5);
    check_scale(&tf, NAN, false, 0.0);
}

static void scale_log(void)
{
    insitu__transfer tf = make_tf(1e-2, 1e2, true);
    /* Four decades: each is a quarter of [0,1]. */
    check_scale(&tf, 1e-2, true, 0.0);
    check_scale(&tf, 1e-1, true, 0.25);
    check_scale(&tf, 1.0, true, 0.5);
    check_scale(&tf, 10.0, true, 0.75);
    check_scale(&tf, 1e2, true, 1.0);
    check_scale(&tf, sqrt(10.0), true, 0.625);
    check_scale(&tf, 1e-5, true, 0.0);  /* below the range: clamped */
    check_scale(&tf, 1e9, true, 1.0);
    /* Values <= 0 map to the range's lower end, as documented, and are valid. */
    check_scale(&tf, 0.0, true, 0.0);
    check_scale(&tf, -0.0, true, 0.0);
    check_scale(&tf, -5.0, true, 0.0);
    check_scale(&tf, NAN, false, 0.0);
    check_scale(&tf, INFINITY, false, 0.0);
    check_scale(&tf, -INFINITY, false, 0.0);
    tf = make_tf(1.0, 1e6, true);
    check_scale(&tf, 1e3, true, 0.5);
    check_scale(&tf, 1e4, true, 4.0 / 6.0);
}

static void curve(void)
{
    insitu__transfer tf = make_tf(0.0, 1.0, false);
    insitu__msg m;
    insitu_result r = insitu__colormap_load("grayscale", NULL, &tf.cmap, &m);
    CHECK_MSG(r == INSITU_OK, "%s", m.text);
    if (r != INSITU_OK)
        return;
    tf.curve_count = 3;
    tf.curve_t[0] = 0.2, tf.curve_xi[0] = 1.0;
    tf.curve_t[1] = 0.5, tf.curve_xi[1] = 4.0;
    tf.curve_t[2] = 0.9, tf.curve_xi[2] = 2.0;
    tf.opacity_scale = 2.0;
    static const double want[][2] = {
        {0.2, 2.0}, {0.5, 8.0}, {0.9, 4.0},     /* at the points */
        {0.35, 5.0}, {0.7, 6.0}, {0.3, 4.0},    /* between them */
        {0.0, 2.0}, {0.1, 2.0}, {0.95, 4.0}, {1.0, 4.0}, /* constant beyond the ends */
    };
    for (size_t i = 0; i < sizeof want / sizeof want[0]; ++i) {
        double rgb[3], xi = -1.0;
        insitu__transfer_eval(&tf, want[i][0], rgb, &xi);
        CHECK_NEAR(xi, want[i][1], 1e-12);
        /* Colour: grayscale(t), sRGB-decoded to linear. */
        CHECK_NEAR(rgb[0], insitu__srgb_to_linear(want[i][0]), 1e-12);
        CHECK_NEAR(rgb[1], rgb[0], 0.0);
        CHECK_NEAR(rgb[2], rgb[0], 0.0);
    }
    double rgb[3];
    insitu__transfer_eval(&tf, 0.5, rgb, NULL); /* xi may be NULL */
    CHECK_NEAR(rgb[0], 0.21404114048223255, 1e-12);

    /* The LUT samples t_i = i / (n - 1) exactly: at the nodes (i = 2, 5, 9 of 11) and
     * everywhere else its entries equal the exact evaluation. */
    enum { N = 11 };
    float lut[4 * N];
    insitu__transfer_lut(&tf, N, lut);
    int mismatched = 0;
    for (int i = 0; i < N; ++i) {
        double xi;
        insitu__transfer_eval(&tf, (double)i / (N - 1), rgb, &xi);
        for (int k = 0; k < 3; ++k)
            if (lut[4 * i + k] != (float)rgb[k])
                mismatched++;
        if (lut[4 * i + 3] != (float)xi)
            mismatched++;
    }
    CHECK_EQ_INT(mismatched, 0);
    CHECK_NEAR(lut[4 * 2 + 3], 2.0, 0.0);
    CHECK_NEAR(lut[4 * 5 + 3], 8.0, 0.0);
    CHECK_NEAR(lut[4 * 9 + 3], 4.0, 0.0);
    CHECK_NEAR(lut[4 * 0 + 3], 2.0, 0.0);
    CHECK_NEAR(lut[4 * 10 + 3], 4.0, 0.0);
    CHECK_NEAR(lut[4 * 10 + 0], 1.0, 0.0);
    CHECK_NEAR(lut[4 * 0 + 0], 0.0, 0.0);

    /* One point: a constant curve. */
    tf.curve_count = 1;
    tf.curve_xi[0] = 0.75;
    tf.opacity_scale = 4.0;
    double xi;
    insitu__transfer_eval(&tf, 0.0, rgb, &xi);
    CHECK_NEAR(xi, 3.0, 0.0);
    insitu__transfer_eval(&tf, 0.6, rgb, &xi);
    CHECK_NEAR(xi, 3.0, 0.0);
    /* Out-of-range t clamps for the colour too. */
    insitu__transfer_eval(&tf, 2.0, rgb, &xi);
    CHECK_NEAR(rgb[0], 1.0, 1e-15);
    insitu__colormap_free(&tf.cmap);
}

static void data_range(void)
{
    float f32[] = {3.0f, NAN, -1.0f, INFINITY, 5.0f, -INFINITY, 0.0f, 0.5f};
    double f64[] = {3.0, NAN, -1.0, INFINITY, 5.0, -INFINITY, 0.0, 0.5};
    const size_t n = 8;
    double range[2] = {-99, -99};
    uint64_t invalid = 99;

    CHECK(insitu__data_range(INSITU_FLOAT32, f32, n, 0, false, range, &invalid));
    CHECK_NEAR(range[0], -1.0, 0.0);
    CHECK_NEAR(range[1], 5.0, 0.0);
    CHECK_EQ_INT(invalid, 3);
    CHECK(insitu__data_range(INSITU_FLOAT64, f64, n, 0, false, range, &invalid));
    CHECK_NEAR(range[0], -1.0, 0.0);
    CHECK_NEAR(range[1], 5.0, 0.0);
    CHECK_EQ_INT(invalid, 3);
    /* positive_only ignores <= 0 (which are not counted as invalid). */
    CHECK(insitu__data_range(INSITU_FLOAT32, f32, n, sizeof(float), true, range, &invalid));
    CHECK_NEAR(range[0], 0.5, 0.0);
    CHECK_NEAR(range[1], 5.0, 0.0);
    CHECK_EQ_INT(invalid, 3);
    CHECK(insitu__data_range(INSITU_FLOAT64, f64, n, sizeof(double), true, range, NULL));
    CHECK_NEAR(range[0], 0.5, 0.0);
    CHECK_NEAR(range[1], 5.0, 0.0);

    /* Stride: every other value of interleaved records; the others would widen the range. */
    struct rec64 { double v, junk; } r64[4] = {{2, -1e9}, {NAN, 1e9}, {7, 1e9}, {4, -1e9}};
    CHECK(insitu__data_range(INSITU_FLOAT64, r64, 4, sizeof r64[0], false, range, &invalid));
    CHECK_NEAR(range[0], 2.0, 0.0);
    CHECK_NEAR(range[1], 7.0, 0.0);
    CHECK_EQ_INT(invalid, 1);
    struct rec32 { float a, v, b; } r32[3] = {{-1e9f, 1.5f, 1e9f}, {1e9f, -2.5f, -1e9f},
                                               {0, INFINITY, 0}};
    CHECK(insitu__data_range(INSITU_FLOAT32, &r32[0].v, 3, sizeof r32[0], false, range,
                             &invalid));
    CHECK_NEAR(range[0], -2.5, 0.0);
    CHECK_NEAR(range[1], 1.5, 0.0);
    CHECK_EQ_INT(invalid, 1);
    /* Float32 values widen exactly. */
    float tiny[2] = {0.1f, 0.3f};
    CHECK(insitu__data_range(INSITU_FLOAT32, tiny, 2, 0, false, range, NULL));
    CHECK(range[0] == (double)0.1f && range[1] == (double)0.3f);

    /* Nothing valid: false. */
    float bad32[3] = {NAN, INFINITY, -INFINITY};
    CHECK(!insitu__data_range(INSITU_FLOAT32, bad32, 3, 0, false, range, &invalid));
    CHECK_EQ_INT(invalid, 3);
    double nonpos[3] = {0.0, -1.0, NAN};
    CHECK(!insitu__data_range(INSITU_FLOAT64, nonpos, 3, 0, true, range, &invalid));
    CHECK_EQ_INT(invalid, 1);
    CHECK(insitu__data_range(INSITU_FLOAT64, nonpos, 3, 0, false, range, NULL));
    CHECK_NEAR(range[0], -1.0, 0.0);
    CHECK_NEAR(range[1], 0.0, 0.0);
    CHECK(!insitu__data_range(INSITU_FLOAT64, f64, 0, 0, false, range, &invalid));
    CHECK_EQ_INT(invalid, 0);
    /* A single value is a valid (degenerate) range. */
    CHECK(insitu__data_range(INSITU_FLOAT64, f64, 1, 0, false, range, NULL));
    CHECK(range[0] == 3.0 && range[1] == 3.0);
}

CHECK_MAIN({"scale_linear", scale_linear}, {"scale_log", scale_log}, {"curve", curve},
           {"data_range", data_range})
