/* scene_incremental.c -- insitu_bench --scene incremental (not written yet). */
#include "bench.h"

int bench_scene_incremental(const bench_args *a)
{
    (void)a;
    fprintf(stderr, "insitu_bench: scene 'incremental' is not built yet\n");
    return 2;
}
