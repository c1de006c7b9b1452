/* scene_tradeoff.c -- insitu_bench --scene tradeoff (not written yet). */
#include "bench.h"

int bench_scene_tradeoff(const bench_args *a)
{
    (void)a;
    fprintf(stderr, "insitu_bench: scene 'tradeoff' is not built yet\n");
    return 2;
}
