/* fuzz_params.c -- libFuzzer target for the params parser (params.c, through inih).
 * The input is a params file's bytes (NUL bytes included); it is parsed as insitu_create would
 * parse it, with a base folder
 * that does not exist (so relative colormap paths name nothing). Whatever the bytes, the
 * parser must return a result, never crash, read out of bounds, leak or hang; a success must
 * give a configuration the rest of the library can rely on (checked below). */
#include "util.h"
#include "camera.h"
#include "params.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size > (1 << 20) + 64)
        return 0;
    char *text = malloc(size + 1);
    if (!text)
        return 0;
    memcpy(text, data, size);
    text[size] = '\0';
    insitu__config cfg;
    insitu__msg m = {{0}};
    /* every byte, as insitu_create hands over a params file's: a NUL inside must be refused */
    insitu_result r = insitu__config_parse_n(text, size, "fuzz.ini", "/nonexistent-insitu-fuzz", &cfg, &m);
    if (r == INSITU_OK) {
        /* what context.c relies on without checking again */
        if (cfg.every < 1 || cfg.camera_count < 1 || cfg.camera_count > INSITU__MAX_CAMERAS ||
            (!cfg.grid_enabled && !cfg.particles_enabled) || !cfg.params_text)
            abort();
        if (memchr(text, '\0', size) || size > INSITU__MAX_PARAMS_BYTES)
            abort(); /* a NUL byte or an oversized file accepted */
        for (int i = 0; i < cfg.camera_count; ++i) {
            const insitu__camera *cam = &cfg.cameras[i];
            if (cam->width < 1 || cam->height < 1 || strlen(cam->name) > INSITU__MAX_CAMERA_NAME)
                abort();
            for (int a = 0; a < 3; ++a)
                if (!(fabs(cam->position[a]) <= INSITU__MAX_COORD) || !(fabs(cam->look_at[a]) <= INSITU__MAX_COORD))
                    abort(); /* beyond float's range */
        }
        /* the bounds on a step's work and on float's range (README "Reliability") */
        if (!(cfg.render.step_voxels >= INSITU__MIN_STEP_VOXELS) ||
            !(cfg.render.particle_step >= INSITU__MIN_PARTICLE_STEP) || !(cfg.sigma <= INSITU__MAX_EXTINCTION) ||
            !(cfg.kappa >= 1e-6 && cfg.kappa <= 1e6) || !(cfg.grid_tf.opacity_scale <= INSITU__MAX_EXTINCTION))
            abort();
        for (int i = 0; i < cfg.grid_tf.curve_count; ++i)
            if (!(cfg.grid_tf.curve_xi[i] * cfg.grid_tf.opacity_scale <= INSITU__MAX_EXTINCTION))
                abort();
        char file[512];
        insitu__expand_pattern(cfg.pattern, cfg.cameras[0].name, -1234567890123LL, cfg.step_digits, file,
                               sizeof file);
        insitu__config_free(&cfg);
    } else if (!m.text[0]) {
        abort(); /* every failure names its cause */
    }
    free(text);
    return 0;
}
