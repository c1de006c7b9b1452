/* frame_memory.c -- host bytes a pixel a frame costs, measured (README "Reliability").
 * Build: cc -O2 tools/frame_memory.c -Iinsitu/include build/insitu/libinsitu.so -o /tmp/frame_memory
 * Run:   /tmp/frame_memory W H "layers line" ["quality line"]
 * Creates a context with one W x H camera (grid + 40 particles), then renders one step and
 * prints the peak resident set (VmHWM) growth over the step divided by the pixels. Run it at
 * two sizes and take the difference to cancel fixed costs. */
#define _GNU_SOURCE
#include "insitu.h"
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static long vm_hwm_kb(void)
{
    FILE *f = fopen("/proc/self/status", "r");
    char line[256];
    long kb = -1;
    while (f && fgets(line, sizeof line, f))
        if (!strncmp(line, "VmHWM:", 6))
            kb = atol(line + 6);
    if (f)
        fclose(f);
    return kb;
}

int main(int argc, char **argv)
{
    int w = argc > 1 ? atoi(argv[1]) : 1024, h = argc > 2 ? atoi(argv[2]) : 1024;
    const char *layers = argc > 3 ? argv[3] : "";
    const char *quality = argc > 4 ? argv[4] : "";
    char text[2048];
    snprintf(text, sizeof text,
             "[output]\ndirectory = /tmp/insitu_frame_memory\npattern = f_{step}.exr\n%s\n"
             "[camera main]\nposition = 0.5, 0.5, 3\nlook_at = 0.5, 0.5, 0.5\nwidth = %d\nheight = %d\n"
             "[grid]\nopacity = 0:0, 1:8\n[particles]\nsigma = 40\n[render]\n%s\n",
             layers, w, h, quality);
    insitu_desc d = {0};
    d.params_text = text;
    insitu_context *ctx = NULL;
    if (insitu_create(&d, &ctx) != INSITU_OK) {
        fprintf(stderr, "%s\n", insitu_last_error(NULL));
        return 1;
    }
    static float field[16 * 16 * 16];
    for (int i = 0; i < 16 * 16 * 16; ++i)
        field[i] = (float)(i % 16) / 16.0f;
    insitu_grid g = {{16, 16, 16}, {0.5 / 16, 0.5 / 16, 0.5 / 16}, {1.0 / 16, 1.0 / 16, 1.0 / 16},
                     INSITU_FLOAT32, field, NULL};
    static double x[40], y[40], z[40];
    for (int i = 0; i < 40; ++i) {
        x[i] = 0.2 + 0.015 * i;
        y[i] = 0.5;
        z[i] = 0.5;
    }
    insitu_particles p = {0};
    p.count = 40;
    p.position_dtype = INSITU_FLOAT64;
    p.x = x;
    p.y = y;
    p.z = z;
    p.constant_radius = 0.05;
    long before = vm_hwm_kb();
    insitu_set_grid(ctx, &g);
    insitu_set_particles(ctx, &p);
    insitu_result r = insitu_step(ctx, 0, 0.0);
    long after = vm_hwm_kb();
    printf("%dx%d %s %s: %s, VmHWM %ld -> %ld kB, %.1f bytes a pixel over the step\n", w, h, layers, quality,
           insitu_result_string(r), before, after, (after - before) * 1024.0 / ((double)w * h));
    insitu_destroy(&ctx);
    return r == INSITU_OK ? 0 : 1;
}
