/* fuzz_params.c -- libFuzzer target for the params parser (params.c, through inih).
 * The input is a params text; it is parsed as insitu_create would parse it, with a base folder
 * that does not exist (so relative colormap paths name nothing). Whatever the bytes, the
 * parser must return a result, never crash, read out of bounds, leak or hang; a success must
 * give a configuration the rest of the library can rely on (checked below). */
#include "util.h"
#include "camera.h"
#include "params.h"

#include <stdlib.h>
#include <string.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size > 1 << 20)
        return 0;
    char *text = malloc(size + 1);
    if (!text)
        return 0;
    memcpy(text, data, size);
    text[size] = '\0'; /* params text is a C string: an embedded NUL ends it, as in insitu_create */
    insitu__config cfg;
    insitu__msg m = {{0}};
    insitu_result r = insitu__config_parse(text, "fuzz.ini", "/nonexistent-insitu-fuzz", &cfg, &m);
    if (r == INSITU_OK) {
        /* what context.c relies on without checking again */
        if (cfg.every < 1 || cfg.camera_count < 1 || cfg.camera_count > INSITU__MAX_CAMERAS ||
            (!cfg.grid_enabled && !cfg.particles_enabled) || !cfg.params_text)
            abort();
        for (int i = 0; i < cfg.camera_count; ++i)
            if (cfg.cameras[i].width < 1 || cfg.cameras[i].height < 1)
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
