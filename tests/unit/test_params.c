/* test_params.c -- the params file: every key lands, every kind of error names file:line. */
#include "check.h"
#include "util.h"
#include "colormap.h"
#include "camera.h"
#include "params.h"
#include "exr_writer.h"

static const char *COMPLETE =
    "; a complete params file: every key\n"
    "[output]\n"
    "directory = out/frames\n"
    "pattern = run_{camera}_{step}.exr\n"
    "every = 7\n"
    "step_digits = 8\n"
    "pixel_type = float\n"
    "compression = piz\n"
    "layers = Z grid points\n"
    "on_error = disable\n"
    "log_level = debug\n"
    "egl_device = 1\n"
    "\n"
    "[camera main]\n"
    "position = 2, 1.5, 3\n"
    "look_at = 0.5, 0.25, 0.5\n"
    "up = 0, 0, 1\n"
    "fov = 42.5\n"
    "width = 320\n"
    "height = 200\n"
    "orbit = 0.75\n"
    "[camera side-2]\n"
    "position = -1, 0, 0\n"
    "look_at = 0, 0, 0\n"
    "\n"
    "[grid]\n"
    "field = density\n"
    "colormap = inferno\n"
    "scale = log\n"
    "range = 1e-3, 1e2\n"
    "opacity = 0:0, 0.5:2, 1:20\n"
    "opacity_scale = 0.5\n"
    "[particles]\n"
    "radius_scale = 2.5\n"
    "kappa = 3\n"
    "sigma = 120\n"
    "color_by = speed\n"
    "colormap = viridis\n"
    "scale = linear\n"
    "range = 0, 5\n"
    "opacity_by = mass\n"
    "opacity_by_scale = log\n"
    "opacity_by_range = 1, 100\n"
    "color = 1, 0.5, 0\n"
    "[render]\n"
    "quality = draft\n"
    "step = 0.75\n"
    "step_world = 0.01\n"
    "point_mode = sample\n"
    "sort = true\n"
    "termination = 0.995\n"
    "leaf_threshold = 12\n"
    "max_depth = 10\n"
    "far_field_distance = 4.5\n"
    "particle_step = 0.2\n"
    "reference_tolerance = 1e-6\n"
    "filter = exact\n"
    "update_lists = holes\n";

static void roundtrip(void)
{
    insitu__config c;
    insitu__msg m = {{0}};
    insitu_result r = insitu__config_parse(COMPLETE, "complete.ini", "/base", &c, &m);
    CHECK_MSG(r == INSITU_OK, "%s", m.text);
    if (r != INSITU_OK)
        return;
    CHECK(!strcmp(c.directory, "/base/out/frames"));
    CHECK(!strcmp(c.pattern, "run_{camera}_{step}.exr"));
    CHECK_EQ_INT(c.every, 7);
    CHECK_EQ_INT(c.step_digits, 8);
    CHECK(!c.half);
    CHECK_EQ_INT(c.compression, INSITU__COMPRESS_PIZ);
    CHECK_EQ_INT(c.layers, INSITU__LAYER_Z | INSITU__LAYER_GRID | INSITU__LAYER_POINTS);
    CHECK_EQ_INT(c.on_error, INSITU__ON_ERROR_DISABLE);
    CHECK_EQ_INT(c.log_level, INSITU_LOG_DEBUG);
    CHECK_EQ_INT(c.egl_device, 1);
    CHECK_EQ_INT(c.camera_count, 2);
    const insitu__camera *cm = &c.cameras[0];
    CHECK(!strcmp(cm->name, "main"));
    CHECK_NEAR(cm->position[0], 2, 0); CHECK_NEAR(cm->position[1], 1.5, 0); CHECK_NEAR(cm->position[2], 3, 0);
    CHECK_NEAR(cm->look_at[1], 0.25, 0);
    CHECK_NEAR(cm->up[2], 1, 0);
    CHECK_NEAR(cm->fov_deg, 42.5, 0);
    CHECK_EQ_INT(cm->width, 320);
    CHECK_EQ_INT(cm->height, 200);
    CHECK_NEAR(cm->orbit_deg, 0.75, 0);
    CHECK(!strcmp(c.cameras[1].name, "side-2"));
    CHECK_EQ_INT(c.cameras[1].width, 640); /* default */
    CHECK(c.grid_enabled);
    CHECK(!strcmp(c.grid_field, "density"));
    CHECK(!strcmp(c.grid_tf.cmap.name, "inferno") || c.grid_tf.cmap.count >= 2);
    CHECK(c.grid_tf.log_scale);
    CHECK(!c.grid_tf.range_auto);
    CHECK_NEAR(c.grid_tf.range[0], 1e-3, 0);
    CHECK_NEAR(c.grid_tf.range[1], 1e2, 0);
    CHECK_EQ_INT(c.grid_tf.curve_count, 3);
    CHECK_NEAR(c.grid_tf.curve_t[1], 0.5, 0);
    CHECK_NEAR(c.grid_tf.curve_xi[2], 20, 0);
    CHECK_NEAR(c.grid_tf.opacity_scale, 0.5, 0);
    CHECK(c.particles_enabled);
    CHECK_NEAR(c.radius_scale, 2.5, 0);
    CHECK_NEAR(c.kappa, 3, 0);
    CHECK_NEAR(c.sigma, 120, 0);
    CHECK(!strcmp(c.color_by, "speed"));
    CHECK(!c.particle_tf.log_scale);
    CHECK_NEAR(c.particle_tf.range[1], 5, 0);
    CHECK(!strcmp(c.opacity_by, "mass"));
    CHECK(c.opacity_log);
    CHECK(!c.opacity_range_auto);
    CHECK_NEAR(c.opacity_range[1], 100, 0);
    CHECK_NEAR(c.color[0], 1.0, 1e-12);
    CHECK_NEAR(c.color[1], insitu__srgb_to_linear(0.5), 1e-12);
    CHECK_EQ_INT(c.render.quality, INSITU__QUALITY_DRAFT);
    CHECK_NEAR(c.render.step_voxels, 0.75, 0);
    CHECK_NEAR(c.render.step_world, 0.01, 0);
    CHECK_EQ_INT(c.render.point_mode, INSITU__POINTS_SAMPLE);
    CHECK(c.render.sort);
    CHECK_NEAR(c.render.termination, 0.995, 0);
    CHECK_EQ_INT(c.render.leaf_threshold, 12);
    CHECK_EQ_INT(c.render.max_depth, 10);
    CHECK_NEAR(c.render.far_field_distance, 4.5, 0);
    CHECK_NEAR(c.render.particle_step, 0.2, 0);
    CHECK_NEAR(c.render.reference_tolerance, 1e-6, 0);
    CHECK(c.render.exact_filter);
    CHECK_EQ_INT(c.render.update_lists, 2);
    /* the text is kept byte for byte: it goes into every frame's header */
    CHECK(c.params_text && !strcmp(c.params_text, COMPLETE));
    insitu__config_free(&c);
}

/* Parses text expected to fail; checks the code and that the message holds each needle. */
static void expect_error(const char *text, insitu_result want, const char *n1, const char *n2, const char *n3)
{
    insitu__config c;
    insitu__msg m = {{0}};
    insitu_result r = insitu__config_parse(text, "sim.ini", "", &c, &m);
    CHECK_EQ_INT(r, want);
    const char *needles[3] = {n1, n2, n3};
    for (int i = 0; i < 3; ++i)
        if (needles[i])
            CHECK_MSG(strstr(m.text, needles[i]) != NULL, "message '%s' lacks '%s'", m.text, needles[i]);
    printf("  -> %s\n", m.text);
    if (r == INSITU_OK)
        insitu__config_free(&c);
}

#define CAM "[camera c]\nposition = 0,0,3\nlook_at = 0,0,0\n"

static void unknown_section(void)
{
    expect_error("[output]\nevery = 2\n[gird]\nfield = x\n", INSITU_ERR_PARAMS, "sim.ini:3:", "[gird]", "unknown section");
    expect_error("[camera]\nposition = 1,2,3\n", INSITU_ERR_PARAMS, "sim.ini:1:", "[camera NAME]", NULL);
    expect_error("every = 2\n[grid]\n" CAM, INSITU_ERR_PARAMS, "sim.ini:1:", "outside any section", NULL);
}

static void unknown_key(void)
{
    expect_error(CAM "[grid]\n\ncolourmap = viridis\n", INSITU_ERR_PARAMS, "sim.ini:6:", "[grid] colourmap", "known key");
    expect_error("[render]\nqualty = high\n[grid]\n" CAM, INSITU_ERR_PARAMS, "sim.ini:2:", "[render] qualty", NULL);
    expect_error(CAM "fob = 30\n[grid]\n", INSITU_ERR_PARAMS, "sim.ini:4:", "[camera c] fob", NULL);
}

static void bad_value(void)
{
    expect_error(CAM "[grid]\nscale = loggy\n", INSITU_ERR_PARAMS, "sim.ini:5:", "[grid] scale", "linear or log");
    expect_error(CAM "[grid]\n[render]\nupdate_lists = sparse\n", INSITU_ERR_PARAMS, "sim.ini:6:",
                 "[render] update_lists", "auto, dense or holes");
    expect_error(CAM "[grid]\n[output]\nevery = 0\n", INSITU_ERR_PARAMS, "sim.ini:6:", "every", "'0'");
    expect_error(CAM "[grid]\n[output]\nevery = 3x\n", INSITU_ERR_PARAMS, "sim.ini:6:", "every", "'3x'");
    expect_error(CAM "width = -5\n[grid]\n", INSITU_ERR_PARAMS, "sim.ini:4:", "width", "1 to 16384");
    expect_error("[camera c]\nposition = 1, 2\n", INSITU_ERR_PARAMS, "sim.ini:2:", "three numbers", NULL);
    expect_error(CAM "[grid]\nrange = 5, 1\n", INSITU_ERR_PARAMS, "sim.ini:5:", "lo < hi", NULL);
    expect_error(CAM "[grid]\nopacity = 0:1, 0.5:-2\n", INSITU_ERR_PARAMS, "sim.ini:5:", "[grid] opacity", NULL);
    expect_error(CAM "[grid]\nopacity = 0.6:1, 0.5:2\n", INSITU_ERR_PARAMS, "sim.ini:5:", "non-decreasing", NULL);
    expect_error(CAM "[grid]\n[render]\npoint_mode = splat\n", INSITU_ERR_PARAMS, "sim.ini:6:", "exact, project or sample", NULL);
    expect_error(CAM "[grid]\n[render]\nsort = maybe\n", INSITU_ERR_PARAMS, "sim.ini:6:", "true or false", NULL);
    expect_error(CAM "[grid]\n[render]\nmax_depth = 22\n", INSITU_ERR_PARAMS, "sim.ini:6:", "1 to 21", NULL);
    expect_error(CAM "[grid]\nrange = nan, 1\n", INSITU_ERR_PARAMS, "sim.ini:5:", "range", NULL);
    expect_error(CAM "[grid]\ncolormap = rainbowish\n", INSITU_ERR_COLORMAP, "sim.ini:5:", "colormap", "viridis");
    expect_error(CAM "[grid]\nscale = log\nrange = 0, 10\n", INSITU_ERR_PARAMS, "lo > 0", NULL, NULL);
    expect_error(CAM "[grid]\ncolormap = missing_preset.json\n", INSITU_ERR_IO, "sim.ini:5:", "missing_preset.json", NULL);
    expect_error("[camera c]\nposition = 0,0,0\nlook_at = 0,0,0\n[grid]\n", INSITU_ERR_PARAMS, "position equals look_at", NULL, NULL);
    expect_error("[camera c]\nposition = 0,3,0\nlook_at = 0,0,0\n[grid]\n", INSITU_ERR_PARAMS, "up is parallel", NULL, NULL);
    expect_error("[camera c\nposition = 0,3,0\n", INSITU_ERR_PARAMS, "sim.ini:1:", "syntax error", NULL);
}

static void missing_required(void)
{
    expect_error("[grid]\n", INSITU_ERR_PARAMS, "no camera", NULL, NULL);
    expect_error("[camera c]\nlook_at = 0,0,0\n[grid]\n", INSITU_ERR_PARAMS, "sim.ini:1:", "missing required key position", NULL);
    expect_error("[camera c]\nposition = 0,0,1\n[grid]\n", INSITU_ERR_PARAMS, "missing required key look_at", NULL, NULL);
    expect_error(CAM, INSITU_ERR_PARAMS, "nothing to render", "[grid]", NULL);
}

static void duplicate_camera(void)
{
    expect_error(CAM "[grid]\n" CAM, INSITU_ERR_PARAMS, "sim.ini:5:", "[camera c] appears twice", "line 1");
    expect_error(CAM "[grid]\n[grid]\n", INSITU_ERR_PARAMS, "sim.ini:5:", "[grid] appears twice", NULL);
    expect_error(CAM "fov = 10\nfov = 20\n[grid]\n", INSITU_ERR_PARAMS, "sim.ini:5:", "fov is set twice", NULL);
    expect_error(CAM "[camera d]\nposition = 0,0,3\nlook_at = 0,0,0\n[grid]\n[output]\npattern = f_{step}.exr\n",
                 INSITU_ERR_PARAMS, "{camera}", "2 cameras", NULL);
}

static void line_too_long(void)
{
    char text[1024];
    char longv[400];
    memset(longv, '1', sizeof longv - 1);
    longv[sizeof longv - 1] = '\0';
    snprintf(text, sizeof text, CAM "[grid]\nfield = %s\n", longv);
    expect_error(text, INSITU_ERR_PARAMS, "sim.ini:5:", "line longer than", NULL);
}

static void defaults(void)
{
    insitu__config c;
    insitu__msg m = {{0}};
    insitu_result r = insitu__config_parse(CAM "[grid]\n", "d.ini", "/tmp/x", &c, &m);
    CHECK_MSG(r == INSITU_OK, "%s", m.text);
    if (r != INSITU_OK)
        return;
    CHECK(!strcmp(c.directory, "/tmp/x/frames"));
    CHECK(!strcmp(c.pattern, "{camera}_{step}.exr"));
    CHECK_EQ_INT(c.every, 1);
    CHECK(c.half);
    CHECK_EQ_INT(c.compression, INSITU__COMPRESS_ZIP);
    CHECK_EQ_INT(c.layers, 0);
    CHECK(c.grid_enabled && !c.particles_enabled);
    CHECK(c.grid_tf.range_auto && !c.grid_tf.log_scale);
    CHECK(c.grid_tf.cmap.count >= 2); /* viridis */
    CHECK_EQ_INT(c.render.quality, INSITU__QUALITY_BALANCED);
    CHECK(isinf(c.render.far_field_distance));
    CHECK_NEAR(c.cameras[0].fov_deg, 30, 0);
    insitu__config_free(&c);
}

static void presets(void)
{
    const char *names[] = {"draft", "balanced", "high", "reference"};
    double prev_step = 1e9;
    for (int q = 0; q < 4; ++q) {
        char text[512];
        snprintf(text, sizeof text, CAM "[grid]\n[render]\nquality = %s\n", names[q]);
        insitu__config c;
        insitu__msg m = {{0}};
        CHECK(insitu__config_parse(text, "p.ini", "", &c, &m) == INSITU_OK);
        CHECK_EQ_INT(c.render.quality, q);
        if (q < 3)
            CHECK(c.render.step_voxels < prev_step);
        prev_step = c.render.step_voxels;
        insitu__config_free(&c);
    }
    /* an explicit key overrides the preset whatever the order in the file */
    insitu__config c;
    insitu__msg m = {{0}};
    CHECK(insitu__config_parse(CAM "[grid]\n[render]\nstep = 0.3\nquality = draft\n", "p.ini", "", &c, &m) == INSITU_OK);
    CHECK_NEAR(c.render.step_voxels, 0.3, 0);
    CHECK_EQ_INT(c.render.point_mode, INSITU__POINTS_PROJECT);
    CHECK_EQ_INT(c.render.leaf_threshold, 0);        /* every preset: auto */
    CHECK_NEAR(c.render.particle_memory, 64, 0);
    insitu__config_free(&c);
    CHECK(insitu__config_parse(CAM "[grid]\n[render]\nleaf_threshold = 16\nquality = high\n"
                               "particle_memory = 120.5\n", "p.ini", "", &c, &m) == INSITU_OK);
    CHECK_EQ_INT(c.render.leaf_threshold, 16);
    CHECK_NEAR(c.render.particle_memory, 120.5, 0);
    insitu__config_free(&c);
    CHECK(insitu__config_parse(CAM "[grid]\n[render]\nleaf_threshold = auto\n", "p.ini", "", &c, &m) == INSITU_OK);
    CHECK_EQ_INT(c.render.leaf_threshold, 0);
    insitu__config_free(&c);
    expect_error(CAM "[grid]\n[render]\nleaf_threshold = automatic\n", INSITU_ERR_PARAMS, "sim.ini:6:",
                 "auto or an integer", NULL);
    expect_error(CAM "[grid]\n[render]\nparticle_memory = -4\n", INSITU_ERR_PARAMS, "sim.ini:6:",
                 "particle_memory", "bytes a particle");
}

static void pattern_safety(void)
{
    expect_error(CAM "[grid]\n[output]\npattern = frame_%s%n_{step}.exr\n", INSITU_ERR_PARAMS, "sim.ini:6:", "pattern", NULL);
    expect_error(CAM "[grid]\n[output]\npattern = frame_{stepp}.exr\n", INSITU_ERR_PARAMS, "placeholders", NULL, NULL);
    expect_error(CAM "[grid]\n[output]\npattern = ../frame_{step}.exr\n", INSITU_ERR_PARAMS, "'/'", NULL, NULL);
    expect_error(CAM "[grid]\n[output]\npattern = frame.exr\n", INSITU_ERR_PARAMS, "{step}", NULL, NULL);
    char out[64];
    CHECK(insitu__expand_pattern("a_{camera}_{step}.exr", "top", 42, 6, out, sizeof out));
    CHECK(!strcmp(out, "a_top_000042.exr"));
    CHECK(insitu__expand_pattern("{step}{step}", "x", -3, 3, out, sizeof out));
    CHECK(!strcmp(out, "-03-03"));
    CHECK(insitu__expand_pattern("{step}", "x", 123456789012LL, 0, out, sizeof out));
    CHECK(!strcmp(out, "123456789012"));
    CHECK(!insitu__expand_pattern("{camera}{camera}{camera}", "abcdefghijklmnopqrstuvwxyz", 0, 0, out, 40));
}

/* The limits a params file is held to (README "Reliability"): each refusal names the key and
 * the real limit, not a misleading neighbour. */
static void limits(void)
{
    /* the work a step may do */
    expect_error(CAM "[grid]\n[render]\nstep = 1e-9\n", INSITU_ERR_PARAMS, "sim.ini:6: [render] step", ">= 0.01", NULL);
    expect_error(CAM "[grid]\n[render]\nparticle_step = 1e-300\n", INSITU_ERR_PARAMS, "sim.ini:6: [render] particle_step",
                 "from 0.001 to 2", NULL);
    insitu__config c;
    insitu__msg m = {{0}};
    CHECK_EQ_INT(insitu__config_parse(CAM "[grid]\n[render]\nstep = 0.01\nparticle_step = 0.001\n", "sim.ini", "", &c, &m),
                 INSITU_OK);
    insitu__config_free(&c);
    /* float's range */
    expect_error("[camera c]\nposition = 1e200, 0, 0\nlook_at = 0,0,0\n[grid]\n", INSITU_ERR_PARAMS,
                 "sim.ini:2: [camera c] position", "within +-1e30", NULL);
    expect_error("[camera c]\nposition = 1, 0, 0\nlook_at = 0,-1e31,0\n[grid]\n", INSITU_ERR_PARAMS,
                 "[camera c] look_at", "within +-1e30", NULL);
    expect_error(CAM "[particles]\nkappa = 1e-308\n", INSITU_ERR_PARAMS, "sim.ini:5: [particles] kappa",
                 "from 1e-6 to 1e6", "'1e-308'");
    expect_error(CAM "[grid]\nopacity = 1e39\n", INSITU_ERR_PARAMS, "sim.ini:5: [grid] opacity", "up to 1e30", NULL);
    expect_error(CAM "[grid]\nopacity = 0:0, 1:1e20\nopacity_scale = 1e20\n", INSITU_ERR_PARAMS, "sim.ini:5: [grid] opacity",
                 "opacity_scale 1e+20", "got 1e+20");
    expect_error(CAM "[grid]\nopacity_scale = inf\n", INSITU_ERR_PARAMS, "[grid] opacity_scale", "0 to 1e30", NULL);
    expect_error(CAM "[particles]\nsigma = 1e39\n", INSITU_ERR_PARAMS, "sim.ini:5: [particles] sigma", "0 to 1e30", NULL);
    /* the file itself: a camera name past inih's section buffer, a NUL byte, the size cap */
    char text[4096];
    const char *n42 = "abcdefghijklmnopqrstuvwxyzabcdefghijklmnop"; /* 42 */
    snprintf(text, sizeof text, "[camera %s]\nposition = 0,0,3\nlook_at = 0,0,0\n[grid]\n", n42);
    CHECK_EQ_INT(insitu__config_parse(text, "sim.ini", "", &c, &m), INSITU_OK);
    if (c.camera_count == 1)
        CHECK(!strcmp(c.cameras[0].name, n42));
    insitu__config_free(&c);
    snprintf(text, sizeof text, "[camera %sq]\nposition = 0,0,3\nlook_at = 0,0,0\n[grid]\n", n42);
    expect_error(text, INSITU_ERR_PARAMS, "sim.ini:1:", "is 43 characters long: at most 42", NULL);
    static const char with_nul[] = CAM "[grid]\n\0[bogus]\nkey = 1\n";
    CHECK_EQ_INT(insitu__config_parse_n(with_nul, sizeof with_nul - 1, "sim.ini", "", &c, &m), INSITU_ERR_PARAMS);
    CHECK_MSG(strstr(m.text, "sim.ini:5: a NUL byte"), "'%s'", m.text);
    size_t big = INSITU__MAX_PARAMS_BYTES + 1;
    char *huge = malloc(big + 1);
    if (huge) {
        memset(huge, ';', big);
        huge[big] = '\0';
        CHECK_EQ_INT(insitu__config_parse(huge, "sim.ini", "", &c, &m), INSITU_ERR_PARAMS);
        CHECK_MSG(strstr(m.text, "at most 1048576"), "'%s'", m.text);
        free(huge);
    }
}

CHECK_MAIN({"limits", limits}, {"roundtrip", roundtrip}, {"unknown_section", unknown_section}, {"unknown_key", unknown_key},
           {"bad_value", bad_value}, {"missing_required", missing_required},
           {"duplicate_camera", duplicate_camera}, {"line_too_long", line_too_long},
           {"defaults", defaults}, {"presets", presets}, {"pattern_safety", pattern_safety})
