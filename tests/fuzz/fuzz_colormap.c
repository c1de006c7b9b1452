/* fuzz_colormap.c -- libFuzzer target for the ParaView JSON colormap reader (colormap.c,
 * through cJSON). Input: an optional preset name, a NUL byte, then the JSON (without a NUL
 * the whole input is JSON and the first preset with RGBPoints is taken). A success must give
 * a colormap colormap.c's own contract holds for: >= 2 points, x from 0 to 1 strictly
 * increasing, colours in [0,1]; evaluating it anywhere stays in [0,1]. */
#include "util.h"
#include "colormap.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size > 1 << 20)
        return 0;
    const uint8_t *nul = memchr(data, 0, size);
    char *preset = NULL;
    const uint8_t *json = data;
    size_t json_len = size;
    if (nul) {
        size_t n = (size_t)(nul - data);
        preset = malloc(n + 1);
        if (!preset)
            return 0;
        memcpy(preset, data, n);
        preset[n] = '\0';
        json = nul + 1;
        json_len = size - n - 1;
    }
    /* the reader gets exactly json_len bytes, not NUL-terminated, in their own allocation so
     * that AddressSanitizer sees any read past them */
    char *buf = malloc(json_len ? json_len : 1);
    if (!buf) {
        free(preset);
        return 0;
    }
    memcpy(buf, json, json_len);
    insitu__colormap cm;
    insitu__msg m = {{0}};
    insitu_result r = insitu__colormap_parse_paraview(buf, json_len, preset, &cm, &m);
    if (r == INSITU_OK) {
        if (cm.count < 2 || cm.x[0] != 0.0 || cm.x[cm.count - 1] != 1.0)
            abort();
        for (int i = 0; i < cm.count; ++i) {
            if (i > 0 && !(cm.x[i] > cm.x[i - 1]))
                abort();
            for (int k = 0; k < 3; ++k)
                if (!(cm.rgb[3 * i + k] >= 0.0 && cm.rgb[3 * i + k] <= 1.0))
                    abort();
        }
        const double ts[] = {-1.0, 0.0, 0.25, 0.5, 0.999, 1.0, 2.0, NAN};
        for (size_t i = 0; i < sizeof ts / sizeof ts[0]; ++i) {
            double rgb[3];
            insitu__colormap_eval(&cm, ts[i], rgb);
            for (int k = 0; k < 3; ++k)
                if (!(rgb[k] >= -1e-12 && rgb[k] <= 1.0 + 1e-12))
                    abort();
        }
        insitu__colormap_free(&cm);
    } else if (!m.text[0]) {
        abort();
    }
    free(buf);
    free(preset);
    return 0;
}
