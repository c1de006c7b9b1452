/* scene_soak.c -- insitu_bench --scene soak (not written yet). */
#include "bench.h"

int bench_scene_soak(const bench_args *a)
{
    (void)a;
    fprintf(stderr, "insitu_bench: scene 'soak' is not built yet\n");
    return 2;
}
