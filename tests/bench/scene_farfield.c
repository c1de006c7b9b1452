/* scene_farfield.c -- insitu_bench --scene farfield (not written yet). */
#include "bench.h"

int bench_scene_farfield(const bench_args *a)
{
    (void)a;
    fprintf(stderr, "insitu_bench: scene 'farfield' is not built yet\n");
    return 2;
}
