/* test_colormap.c -- built-in colormaps, ParaView presets, sRGB decoding. */
#define _POSIX_C_SOURCE 200809L
#include "util.h"
#include "colormap.h"

#include "check.h"

#include <errno.h>
#include <sys/stat.h>
#include <unistd.h>

#define PRESETS "tests/data/paraview_presets.json"

static const char *tmp_dir(void)
{
    mkdir(INSITU_TEST_TMP, 0777);
    return INSITU_TEST_TMP;
}

static void check_rgb(const insitu__colormap *cm, double t, double r, double g, double b,
                      double tol)
{
    double c[3];
    insitu__colormap_eval(cm, t, c);
    CHECK_NEAR(c[0], r, tol);
    CHECK_NEAR(c[1], g, tol);
    CHECK_NEAR(c[2], b, tol);
}

static void check_zeroed(const insitu__colormap *cm)
{
    CHECK_EQ_INT(cm->count, 0);
    CHECK(cm->x == NULL);
    CHECK(cm->rgb == NULL);
}

static void check_valid(const insitu__colormap *cm, const char *what)
{
    CHECK_MSG(cm->count >= 2, "%s: count %d", what, cm->count);
    if (cm->count < 2 || !cm->x || !cm->rgb)
        return;
    CHECK_MSG(cm->x[0] == 0.0, "%s: x[0] = %.17g", what, cm->x[0]);
    CHECK_MSG(cm->x[cm->count - 1] == 1.0, "%s: x[last] = %.17g", what, cm->x[cm->count - 1]);
    int bad_x = 0, bad_c = 0;
    for (int i = 0; i < cm->count; ++i) {
        if (i > 0 && !(cm->x[i] > cm->x[i - 1]))
            bad_x++;
        for (int k = 0; k < 3; ++k)
            if (!(cm->rgb[3 * i + k] >= 0.0 && cm->rgb[3 * i + k] <= 1.0))
                bad_c++;
    }
    CHECK_MSG(bad_x == 0, "%s: %d x values not strictly increasing", what, bad_x);
    CHECK_MSG(bad_c == 0, "%s: %d colour components outside [0,1]", what, bad_c);
}

/* Parses `json` from an exact-size heap copy (no NUL after it), so valgrind sees overreads. */
static insitu_result parse(const char *json, const char *preset, insitu__colormap *cm,
                           insitu__msg *m)
{
    size_t n = strlen(json);
    char *copy = malloc(n ? n : 1);
    if (!copy)
        return INSITU_ERR_OUT_OF_MEMORY;
    memcpy(copy, json, n);
    m->text[0] = '\0';
    insitu_result r = insitu__colormap_parse_paraview(copy, n, preset, cm, m);
    free(copy);
    return r;
}

static void builtins_exist(void)
{
    int n = 0;
    for (; insitu__builtin_colormaps[n]; ++n) {
        const char *name = insitu__builtin_colormaps[n];
        insitu__colormap cm;
        insitu__msg m;
        insitu_result r = insitu__colormap_load(name, NULL, &cm, &m);
        CHECK_MSG(r == INSITU_OK, "%s: %s", name, m.text);
        if (r != INSITU_OK)
            continue;
        check_valid(&cm, name);
        CHECK_MSG(strcmp(cm.name, name) == 0, "loaded '%s' for '%s'", cm.name, name);
        insitu__colormap_free(&cm);
        check_zeroed(&cm);
    }
    CHECK_EQ_INT(n, 6);
    static const char *const aliases[][2] = {
        {"gray", "grayscale"}, {"GREY", "grayscale"}, {"Greyscale", "grayscale"},
        {"Viridis", "viridis"}, {"PLASMA", "plasma"}, {"Cool to Warm", "cool-to-warm"},
        {"cool_to_warm", "cool-to-warm"}};
    for (size_t i = 0; i < sizeof aliases / sizeof aliases[0]; ++i) {
        insitu__colormap cm;
        insitu__msg m;
        insitu_result r = insitu__colormap_load(aliases[i][0], NULL, &cm, &m);
        CHECK_MSG(r == INSITU_OK, "%s: %s", aliases[i][0], m.text);
        if (r == INSITU_OK)
            CHECK_MSG(strcmp(cm.name, aliases[i][1]) == 0, "'%s' loaded '%s'", aliases[i][0],
                      cm.name);
        insitu__colormap_free(&cm);
    }
    /* The matplotlib maps are the published 256-entry tables. */
    insitu__colormap cm;
    insitu__msg m;
    CHECK(insitu__colormap_load("magma", NULL, &cm, &m) == INSITU_OK);
    CHECK_EQ_INT(cm.count, 256);
    insitu__colormap_free(&cm);
    insitu__colormap_free(NULL);
}

static void builtin_endpoints(void)
{
    static const struct {
        const char *name;
        double t, rgb[3];
    } want[] = {
        /* matplotlib's published tables, first and last entries */
        {"viridis", 0.0, {0.267004, 0.004874, 0.329415}},
        {"viridis", 1.0, {0.993248, 0.906157, 0.143936}},
        {"inferno", 0.0, {0.001462, 0.000466, 0.013866}},
        {"inferno", 1.0, {0.988362, 0.998364, 0.644924}},
        {"magma", 0.0, {0.001462, 0.000466, 0.013866}},
        {"magma", 1.0, {0.987053, 0.991438, 0.749504}},
        {"plasma", 0.0, {0.050383, 0.029803, 0.527975}},
        {"plasma", 1.0, {0.940015, 0.975158, 0.131326}},
        {"grayscale", 0.0, {0, 0, 0}},
        {"grayscale", 0.5, {0.5, 0.5, 0.5}},
        {"grayscale", 0.25, {0.25, 0.25, 0.25}},
        {"grayscale", 1.0, {1, 1, 1}},
        /* ParaView's Cool to Warm endpoints, stored exactly */
        {"cool-to-warm", 0.0, {0.230, 0.299, 0.754}},
        {"cool-to-warm", 1.0, {0.706, 0.016, 0.150}},
    };
    for (size_t i = 0; i < sizeof want / sizeof want[0]; ++i) {
        insitu__colormap cm;
        insitu__msg m;
        if (insitu__colormap_load(want[i].name, NULL, &cm, &m) != INSITU_OK) {
            CHECK_MSG(0, "%s: %s", want[i].name, m.text);
            continue;
        }
        check_rgb(&cm, want[i].t, want[i].rgb[0], want[i].rgb[1], want[i].rgb[2], 1e-12);
        insitu__colormap_free(&cm);
    }
    /* Out-of-range t clamps. */
    insitu__colormap cm;
    insitu__msg m;
    CHECK(insitu__colormap_load("viridis", NULL, &cm, &m) == INSITU_OK);
    check_rgb(&cm, -3.0, 0.267004, 0.004874, 0.329415, 1e-12);
    check_rgb(&cm, 7.0, 0.993248, 0.906157, 0.143936, 1e-12);
    check_rgb(&cm, NAN, 0.267004, 0.004874, 0.329415, 1e-12);
    insitu__colormap_free(&cm);

    /* Cool to warm against Moreland's published 33-entry table (the copy matplotlib ships as
     * "coolwarm", _cm.py). His endpoints carry more digits than ParaView's 3-digit ones,
     * which moves interior values by up to 3.3e-4: tolerance 1e-3. The midpoint is white-ish
     * at (0.865, 0.865, 0.865). */
    static const double moreland[][4] = {
        {0.125, 0.38301334, 0.50941904, 0.917387822},
        {0.25, 0.552953156, 0.688929332, 0.995375608},
        {0.375, 0.722193294, 0.813952739, 0.976574709},
        {0.5, 0.865395197, 0.86541021, 0.865395561},
        {0.625, 0.958852946, 0.769767752, 0.678007945},
        {0.75, 0.958003065, 0.602842431, 0.481775914},
        {0.875, 0.869186849, 0.378313092, 0.300267182},
    };
    CHECK(insitu__colormap_load("cool-to-warm", NULL, &cm, &m) == INSITU_OK);
    CHECK_MSG(cm.count >= 33, "cool-to-warm has %d points", cm.count);
    for (size_t i = 0; i < sizeof moreland / sizeof moreland[0]; ++i)
        check_rgb(&cm, moreland[i][0], moreland[i][1], moreland[i][2], moreland[i][3], 1e-3);
    check_rgb(&cm, 0.5, 0.865, 0.865, 0.865, 1e-3);
    /* Samples are dense enough for linear interpolation: each sample differs from the average
     * of its neighbours (the interpolation error over a double interval, about 4x that over
     * one) by at most 3e-3. The largest, 2.4e-3, sits next to the red end, where the green
     * channel crosses the sRGB knee; 33 samples would give about 16x that. */
    double worst = 0.0;
    for (int i = 1; i + 1 < cm.count; ++i)
        for (int k = 0; k < 3; ++k) {
            double d = fabs(cm.rgb[3 * i + k] -
                            0.5 * (cm.rgb[3 * (i - 1) + k] + cm.rgb[3 * (i + 1) + k]));
            if (d > worst)
                worst = d;
        }
    CHECK_LE(worst, 3e-3);
    insitu__colormap_free(&cm);
}

static void paraview_preset(void)
{
    insitu__colormap cm;
    insitu__msg m;
    /* The first preset with RGBPoints: the categorical one before it has none. */
    insitu_result r = insitu__colormap_load(PRESETS, INSITU_SOURCE_DIR, &cm, &m);
    CHECK_MSG(r == INSITU_OK, "%s", m.text);
    if (r == INSITU_OK) {
        CHECK(strcmp(cm.name, "insitu Blue White Red") == 0);
        CHECK_EQ_INT(cm.count, 3);
        check_valid(&cm, cm.name);
        if (cm.count == 3)
            CHECK(cm.x[1] == 0.5);
        check_rgb(&cm, 0.0, 0.125, 0.25, 0.75, 0.0);
        check_rgb(&cm, 0.5, 1, 1, 1, 0.0);
        check_rgb(&cm, 1.0, 0.75, 0.125, 0.0625, 0.0);
        check_rgb(&cm, 0.25, 0.5625, 0.625, 0.875, 1e-15);
        insitu__colormap_free(&cm);
    }
    /* An absolute path ignores base_dir. */
    r = insitu__colormap_load(INSITU_SOURCE_DIR "/" PRESETS, "/nonexistent", &cm, &m);
    CHECK_MSG(r == INSITU_OK, "%s", m.text);
    insitu__colormap_free(&cm);

    /* The whole file from an exact-size buffer (not NUL-terminated). */
    char *text;
    size_t len;
    r = insitu__read_file(INSITU_SOURCE_DIR "/" PRESETS, &text, &len, &m);
    CHECK_MSG(r == INSITU_OK, "%s", m.text);
    if (r == INSITU_OK) {
        char *exact = malloc(len);
        CHECK(exact != NULL);
        if (exact) {
            memcpy(exact, text, len);
            r = insitu__colormap_parse_paraview(exact, len, "insitu Diverging", &cm, &m);
            CHECK_MSG(r == INSITU_OK, "%s", m.text);
            /* Diverging presets are resampled along Moreland's Msh path. */
            check_valid(&cm, "insitu Diverging");
            CHECK_MSG(cm.count >= 33, "count %d", cm.count);
            check_rgb(&cm, 0.0, 0.23, 0.299, 0.754, 0.0);
            check_rgb(&cm, 1.0, 0.706, 0.016, 0.15, 0.0);
            check_rgb(&cm, 0.5, 0.865, 0.865, 0.865, 1e-3);
            insitu__colormap_free(&cm);
            free(exact);
        }
        free(text);
    }

    /* A single preset object instead of an array; x rescaled from [-5, 15]. */
    r = parse("{\"Name\": \"one\", \"ColorSpace\": \"RGB\", \"RGBPoints\": "
              "[-5, 0, 0, 0,  0, 0.5, 0.25, 1,  15, 1, 1, 1]}",
              NULL, &cm, &m);
    CHECK_MSG(r == INSITU_OK, "%s", m.text);
    if (r == INSITU_OK) {
        CHECK_EQ_INT(cm.count, 3);
        CHECK_NEAR(cm.x[1], 0.25, 0.0);
        check_rgb(&cm, 0.25, 0.5, 0.25, 1.0, 0.0);
        CHECK(strcmp(cm.name, "one") == 0);
        insitu__colormap_free(&cm);
    }

    /* Equal x values (a sharp step) are kept: the repeat moves up by one ulp; at the top end
     * the earlier point moves down. */
    r = parse("[{\"RGBPoints\": [0, 0, 0, 0,  0, 0, 1, 0,  2, 0, 0, 1,  2, 1, 0, 0,"
              "  4, 1, 1, 1,  4, 0.5, 0.5, 0.5]}]",
              NULL, &cm, &m);
    CHECK_MSG(r == INSITU_OK, "%s", m.text);
    if (r == INSITU_OK) {
        CHECK_EQ_INT(cm.count, 6);
        check_valid(&cm, "sharp steps");
        CHECK(strcmp(cm.name, "ParaView preset") == 0);
        if (cm.count == 6) {
            CHECK(cm.x[1] == nextafter(0.0, 1.0));
            CHECK(cm.x[2] == 0.5);
            CHECK(cm.x[3] == nextafter(0.5, 1.0));
            CHECK(cm.x[4] == nextafter(1.0, 0.0));
        }
        check_rgb(&cm, 0.25, 0, 0.5, 0.5, 1e-12);     /* green -> blue */
        check_rgb(&cm, 0.5 - 1e-12, 0, 0, 1, 1e-9);   /* just below the step */
        check_rgb(&cm, 0.5 + 1e-12, 1, 0, 0, 1e-9);   /* just above */
        check_rgb(&cm, 0.75, 1, 0.5, 0.5, 1e-12);
        check_rgb(&cm, 1.0, 0.5, 0.5, 0.5, 0.0);     /* the last point wins at the top */
        insitu__colormap_free(&cm);
    }
}

static void paraview_named(void)
{
    insitu__colormap cm;
    insitu__msg m;
    insitu_result r = insitu__colormap_load(PRESETS ":insitu Five Point", INSITU_SOURCE_DIR, &cm, &m);
    CHECK_MSG(r == INSITU_OK, "%s", m.text);
    if (r == INSITU_OK) {
        CHECK(strcmp(cm.name, "insitu Five Point") == 0);
        CHECK_EQ_INT(cm.count, 5);
        check_valid(&cm, cm.name);
        /* x = 10, 20, 40, 70, 110 -> 0, 0.1, 0.3, 0.6, 1; colours exact there */
        static const double want[5][4] = {{0.0, 0, 0, 0},     {0.1, 0.5, 0, 0.25},
                                          {0.3, 1, 0.5, 0},   {0.6, 1, 1, 0.5},
                                          {1.0, 1, 1, 1}};
        for (int i = 0; i < 5 && i < cm.count; ++i) {
            CHECK_NEAR(cm.x[i], want[i][0], 1e-15);
            check_rgb(&cm, cm.x[i], want[i][1], want[i][2], want[i][3], 0.0);
        }
        check_rgb(&cm, 0.2, 0.75, 0.25, 0.125, 1e-12);
        insitu__colormap_free(&cm);
    }
    /* Names match exactly first, then ignoring case. */
    r = insitu__colormap_load(PRESETS ":INSITU five point", INSITU_SOURCE_DIR, &cm, &m);
    CHECK_MSG(r == INSITU_OK, "%s", m.text);
    CHECK_EQ_INT(cm.count, 5);
    insitu__colormap_free(&cm);

    /* A missing name errors, listing the available ones. */
    r = insitu__colormap_load(PRESETS ":Nope", INSITU_SOURCE_DIR, &cm, &m);
    CHECK_EQ_INT(r, INSITU_ERR_COLORMAP);
    CHECK_MSG(strstr(m.text, "'Nope'") != NULL, "%s", m.text);
    CHECK_MSG(strstr(m.text, "insitu Blue White Red") != NULL, "%s", m.text);
    CHECK_MSG(strstr(m.text, "insitu Five Point") != NULL, "%s", m.text);
    CHECK_MSG(strstr(m.text, "paraview_presets.json") != NULL, "%s", m.text);
    check_zeroed(&cm);

    /* A named preset without RGBPoints. */
    r = insitu__colormap_load(PRESETS ":insitu Phases (categorical)", INSITU_SOURCE_DIR, &cm, &m);
    CHECK_EQ_INT(r, INSITU_ERR_COLORMAP);
    CHECK_MSG(strstr(m.text, "no RGBPoints") != NULL, "%s", m.text);
    check_zeroed(&cm);

    /* More presets than are listed: the list is cut short with "...". */
    r = parse("[{\"Name\":\"a\"},{\"Name\":\"b\"},{\"Name\":\"c\"},{\"Name\":\"d\"},"
              "{\"Name\":\"e\"},{\"Name\":\"f\"},{\"Name\":\"g\"},{\"Name\":\"h\"}]",
              "zz", &cm, &m);
    CHECK_EQ_INT(r, INSITU_ERR_COLORMAP);
    CHECK_MSG(strstr(m.text, "'a'") && strstr(m.text, "...") && !strstr(m.text, "'h'"), "%s",
              m.text);

    /* The split is at the last ".json:"; colons before it and in the name are fine. */
    char dir[4096], path[4200];
    snprintf(dir, sizeof dir, "%s/cm:odd.json:dir", tmp_dir());
    mkdir(dir, 0777);
    snprintf(path, sizeof path, "%s/maps.json", dir);
    FILE *f = fopen(path, "w");
    CHECK(f != NULL);
    if (f) {
        fputs("[{\"Name\": \"t: 2:30\", \"RGBPoints\": [0, 0, 0, 0, 1, 0.5, 0.5, 0.5]},"
              " {\"Name\": \"other\", \"RGBPoints\": [0, 1, 1, 1, 1, 0, 0, 0]}]",
              f);
        fclose(f);
        char spec[4300];
        snprintf(spec, sizeof spec, "%s:t: 2:30", path);
        r = insitu__colormap_load(spec, NULL, &cm, &m);
        CHECK_MSG(r == INSITU_OK, "%s", m.text);
        check_rgb(&cm, 1.0, 0.5, 0.5, 0.5, 0.0);
        insitu__colormap_free(&cm);
        /* A spec ending in .json is a path, whatever it contains. */
        r = insitu__colormap_load("cm:odd.json:dir/maps.json", tmp_dir(), &cm, &m);
        CHECK_MSG(r == INSITU_OK, "%s", m.text);
        check_rgb(&cm, 0.0, 0, 0, 0, 0.0);
        insitu__colormap_free(&cm);
        r = insitu__colormap_load("cm:odd.json:dir/maps.json:other", tmp_dir(), &cm, &m);
        CHECK_MSG(r == INSITU_OK, "%s", m.text);
        check_rgb(&cm, 0.0, 1, 1, 1, 0.0);
        insitu__colormap_free(&cm);
        remove(path);
    }
    rmdir(dir);
}

static void expect_error(const char *json, const char *preset, insitu_result want,
                         const char *detail1, const char *detail2)
{
    insitu__colormap cm;
    insitu__msg m;
    insitu_result r = parse(json, preset, &cm, &m);
    CHECK_MSG(r == want, "got %d, want %d for %s: %s", (int)r, (int)want, json, m.text);
    CHECK_MSG(strstr(m.text, detail1) != NULL, "'%s' not in: %s", detail1, m.text);
    if (detail2)
        CHECK_MSG(strstr(m.text, detail2) != NULL, "'%s' not in: %s", detail2, m.text);
    check_zeroed(&cm);
    insitu__colormap_free(&cm);
}

static void paraview_errors(void)
{
    insitu__colormap cm;
    insitu__msg m;
    /* Missing file: IO, with the path and strerror. */
    char want[4200];
    snprintf(want, sizeof want, "%s/no_such_file.json", tmp_dir());
    insitu_result r = insitu__colormap_load("no_such_file.json", tmp_dir(), &cm, &m);
    CHECK_EQ_INT(r, INSITU_ERR_IO);
    CHECK_MSG(strstr(m.text, want) != NULL, "%s", m.text);
    CHECK_MSG(strstr(m.text, strerror(ENOENT)) != NULL, "%s", m.text);
    check_zeroed(&cm);

    /* Invalid JSON: the byte offset cJSON stopped at (the second comma, byte 40). */
    const char *bad = "[{\"Name\": \"x\", \"RGBPoints\": [0, 1, 1, 1,, ]}]";
    CHECK_EQ_INT(strstr(bad, ",,") + 1 - bad, 40);
    expect_error(bad, NULL, INSITU_ERR_COLORMAP, "invalid JSON at byte 40", "line 1, column 41");
    expect_error("[\n  {\"Name\": tru}\n]", NULL, INSITU_ERR_COLORMAP, "invalid JSON at byte",
                 "line 2");
    expect_error("", NULL, INSITU_ERR_COLORMAP, "empty", NULL);
    expect_error("[{\"RGBPoints\": [0,0,0,0, 1,1,1,1]}] trailing", NULL, INSITU_ERR_COLORMAP,
                 "after the value at byte 36", NULL);
    /* The same through a file names the file. */
    char path[4200];
    snprintf(path, sizeof path, "%s/bad_preset.json", tmp_dir());
    FILE *f = fopen(path, "w");
    CHECK(f != NULL);
    if (f) {
        fputs(bad, f);
        fclose(f);
        r = insitu__colormap_load(path, NULL, &cm, &m);
        CHECK_EQ_INT(r, INSITU_ERR_COLORMAP);
        CHECK_MSG(strstr(m.text, path) && strstr(m.text, "byte 40"), "%s", m.text);
        check_zeroed(&cm);
        remove(path);
    }

    expect_error("42", NULL, INSITU_ERR_COLORMAP, "expected a JSON array", NULL);
    expect_error("[{\"Name\": \"cat\", \"IndexedColors\": [1, 0, 0]}, 7]", NULL,
                 INSITU_ERR_COLORMAP, "no preset with RGBPoints", NULL);
    expect_error("[]", NULL, INSITU_ERR_COLORMAP, "no preset with RGBPoints", NULL);
    expect_error("[{\"Name\": \"a\", \"RGBPoints\": [0,0,0,0, 1,1,1,1]}]", "b",
                 INSITU_ERR_COLORMAP, "no preset named 'b'", "'a'");
    expect_error("{\"Name\": \"a\", \"RGBPoints\": [0,0,0,0, 1,1,1,1]}", "b",
                 INSITU_ERR_COLORMAP, "no preset named 'b'", "'a'");
    expect_error("[{\"Name\": \"m\", \"RGBPoints\": [0,0,0,0, 1,1,1]}]", NULL,
                 INSITU_ERR_COLORMAP, "7 numbers, not a multiple of 4", "'m'");
    expect_error("[{\"RGBPoints\": [0,0,0,0]}]", NULL, INSITU_ERR_COLORMAP, "1 point;",
                 "at least 2");
    expect_error("[{\"RGBPoints\": {\"x\": 0}}]", NULL, INSITU_ERR_COLORMAP,
                 "RGBPoints is not an array", NULL);
    expect_error("[{\"RGBPoints\": [0,0,0,0, 1,\"1\",1,1]}]", NULL, INSITU_ERR_COLORMAP,
                 "RGBPoints[5] is not a number", NULL);
    expect_error("[{\"RGBPoints\": [0,0,0,0, 1,null,1,1]}]", NULL, INSITU_ERR_COLORMAP,
                 "RGBPoints[5] is not a number", NULL);
    expect_error("[{\"RGBPoints\": [0,0,0,0, 1e999,1,1,1]}]", NULL, INSITU_ERR_COLORMAP,
                 "RGBPoints[4] is not a finite number", NULL);
    expect_error("[{\"RGBPoints\": [0,0,0,0, 1,1.5,1,1]}]", NULL, INSITU_ERR_COLORMAP,
                 "RGBPoints[5] = 1.5", "[0,1]");
    expect_error("[{\"RGBPoints\": [0,0,0,0, 1,1,1,-0.25]}]", NULL, INSITU_ERR_COLORMAP,
                 "RGBPoints[7] = -0.25", "[0,1]");
    expect_error("[{\"RGBPoints\": [0,0,0,0, 2,1,1,1, 1,1,1,1]}]", NULL, INSITU_ERR_COLORMAP,
                 "RGBPoints[8]", "non-decreasing");
    expect_error("[{\"RGBPoints\": [3,0,0,0, 3,1,1,1]}]", NULL, INSITU_ERR_COLORMAP,
                 "range is empty", NULL);

    /* Unknown built-in names list the built-ins and say how to name a preset. */
    r = insitu__colormap_load("viridiz", NULL, &cm, &m);
    CHECK_EQ_INT(r, INSITU_ERR_COLORMAP);
    CHECK_MSG(strstr(m.text, "'viridiz'") && strstr(m.text, "viridis") &&
                  strstr(m.text, "cool-to-warm") && strstr(m.text, ".json"),
              "%s", m.text);
    check_zeroed(&cm);
    r = insitu__colormap_load("presets.json.bak", NULL, &cm, &m);
    CHECK_EQ_INT(r, INSITU_ERR_COLORMAP);
    r = insitu__colormap_load(NULL, NULL, &cm, &m);
    CHECK_EQ_INT(r, INSITU_ERR_INVALID_ARGUMENT);
    CHECK_EQ_INT(insitu__colormap_parse_paraview("[]", 2, NULL, NULL, &m),
                 INSITU_ERR_INVALID_ARGUMENT);

    /* Every prefix of the sample file (a fuzzer's favourite input) fails cleanly until the
     * closing bracket is in, from exact-size buffers. */
    char *text;
    size_t len;
    r = insitu__read_file(INSITU_SOURCE_DIR "/" PRESETS, &text, &len, &m);
    CHECK_MSG(r == INSITU_OK, "%s", m.text);
    if (r != INSITU_OK)
        return;
    size_t close = len;
    while (close > 0 && text[close - 1] != ']')
        close--;
    int wrong = 0;
    for (size_t n = 0; n <= len; ++n) {
        char *exact = malloc(n ? n : 1);
        if (!exact)
            break;
        memcpy(exact, text, n);
        r = insitu__colormap_parse_paraview(exact, n, NULL, &cm, &m);
        if ((n < close) != (r == INSITU_ERR_COLORMAP) || (n >= close && r != INSITU_OK))
            wrong++;
        if (r != INSITU_OK && (cm.count != 0 || cm.x || cm.rgb))
            wrong++;
        insitu__colormap_free(&cm);
        free(exact);
    }
    CHECK_EQ_INT(wrong, 0);
    /* Arbitrary bytes, including NULs and high bytes: a colormap error (or, by chance, a valid
     * map), never another result, an overread or a leak (valgrind). */
    static const char alphabet[] = "[]{}\":,0123456789.eE-+ \ntrufalsnRGBPoints\\\x00\xff";
    unsigned s = 12345u;
    int other = 0;
    for (int k = 0; k < 2000; ++k) {
        size_t n = (size_t)(k % 97);
        char *junk = malloc(n ? n : 1);
        if (!junk)
            break;
        for (size_t i = 0; i < n; ++i) {
            s = s * 1103515245u + 12345u;
            junk[i] = alphabet[(s >> 16) % (sizeof alphabet - 1)];
        }
        r = insitu__colormap_parse_paraview(junk, n, (k & 1) ? "RGBPoints" : NULL, &cm, &m);
        if (r == INSITU_OK)
            check_valid(&cm, "junk");
        else if (r != INSITU_ERR_COLORMAP)
            other++;
        insitu__colormap_free(&cm);
        free(junk);
    }
    CHECK_EQ_INT(other, 0);
    free(text);
}

static void srgb(void)
{
    CHECK_NEAR(insitu__srgb_to_linear(0.0), 0.0, 0.0);
    CHECK_NEAR(insitu__srgb_to_linear(1.0), 1.0, 1e-15);
    /* ((0.5 + 0.055) / 1.055)^2.4 */
    CHECK_NEAR(insitu__srgb_to_linear(0.5), 0.21404114048223255, 1e-12);
    CHECK_NEAR(insitu__srgb_to_linear(0.04045), 0.04045 / 12.92, 1e-15);
    /* The two branches meet at the 0.04045 knee (to the standard's 4-digit constants). */
    double below = insitu__srgb_to_linear(0.04045);
    double above = insitu__srgb_to_linear(nextafter(0.04045, 1.0));
    CHECK_NEAR(above, below, 1e-7);
    CHECK(above >= below);
    double prev = -1.0;
    int nonmono = 0;
    for (int i = 0; i <= 1000; ++i) {
        double v = insitu__srgb_to_linear(i / 1000.0);
        if (!(v > prev))
            nonmono++;
        prev = v;
    }
    CHECK_EQ_INT(nonmono, 0);
}

CHECK_MAIN({"builtins_exist", builtins_exist}, {"builtin_endpoints", builtin_endpoints},
           {"paraview_preset", paraview_preset}, {"paraview_named", paraview_named},
           {"paraview_errors", paraview_errors}, {"srgb", srgb})
