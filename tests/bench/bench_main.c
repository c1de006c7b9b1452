/* insitu_bench -- measured speed against measured accuracy. A program, not a test: CTest runs
 * each scene only in a reduced form, to keep it building and running.
 *
 *   insitu_bench --scene NAME --csv FILE [--quick] [--frames N] [--steps N] [--check]
 *                [--plot FILE.png] [scene options]
 *
 * Scenes (each in scene_NAME.c, which documents its CSV columns):
 *   paper        the paper's scene: every particle mode and preset against the reference
 *   incremental  octree update against rebuild, by fraction of particles moved
 *   soak         many steps of a small scene: resident memory and GL objects
 *   farfield     far-field splats at several distances against the plain raycast
 *   tradeoff     speed against accuracy: every knob swept, presets, Pareto front
 *   host         the time a step blocks the simulation, [output] write = foreground/background
 *   sph          SPH-like overlapping kernels and the Gadget-4 snapshot against the paper frame
 * Exit status: 0 done, 1 failed (or --check failed), 2 bad arguments. */
#include "bench.h"

static const struct {
    const char *name;
    int (*run)(const bench_args *);
} scenes[] = {
    {"paper", bench_scene_paper},         {"incremental", bench_scene_incremental},
    {"soak", bench_scene_soak},           {"farfield", bench_scene_farfield},
    {"tradeoff", bench_scene_tradeoff},   {"host", bench_scene_host},
    {"sph", bench_scene_sph},
};

static void usage(void)
{
    fprintf(stderr, "usage: insitu_bench --scene NAME --csv FILE [--quick] [--frames N] [--steps N] [--check]\n"
                    "                    [--plot FILE.png] [scene options]\nscenes:");
    for (size_t i = 0; i < sizeof scenes / sizeof scenes[0]; ++i)
        fprintf(stderr, " %s", scenes[i].name);
    fprintf(stderr, "\n");
}

int main(int argc, char **argv)
{
    bench_args a;
    memset(&a, 0, sizeof a);
    a.frames = 5;
    char **rest = calloc((size_t)argc + 1, sizeof *rest);
    if (!rest)
        return 1;
    for (int i = 1; i < argc; ++i) {
        if (!strcmp(argv[i], "--scene") && i + 1 < argc)
            a.scene = argv[++i];
        else if (!strcmp(argv[i], "--csv") && i + 1 < argc)
            a.csv = argv[++i];
        else if (!strcmp(argv[i], "--plot") && i + 1 < argc)
            a.plot = argv[++i];
        else if (!strcmp(argv[i], "--quick"))
            a.quick = true;
        else if (!strcmp(argv[i], "--check"))
            a.check = true;
        else if (!strcmp(argv[i], "--frames") && i + 1 < argc)
            a.frames = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--steps") && i + 1 < argc)
            a.steps = atol(argv[++i]);
        else
            rest[a.argc++] = argv[i];
    }
    a.argv = rest;
    if (!a.scene || !a.csv || a.frames < 1 || a.steps < 0) {
        usage();
        free(rest);
        return 2;
    }
    for (size_t i = 0; i < sizeof scenes / sizeof scenes[0]; ++i)
        if (!strcmp(a.scene, scenes[i].name)) {
            int rc = scenes[i].run(&a);
            free(rest);
            return rc;
        }
    fprintf(stderr, "insitu_bench: unknown scene '%s'\n", a.scene);
    usage();
    free(rest);
    return 2;
}
