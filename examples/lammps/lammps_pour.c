/*
 * lammps_pour.c -- LAMMPS as an insitu client: a granular pour, pictured while it runs.
 *
 * LAMMPS runs in this process through its C library interface (library.h, Debian's
 * liblammps-dev): lammps_open_no_mpi, lammps_file(pour.lmp), then `run N` again and again.
 * After every N LAMMPS steps the atoms are handed to insitu as they lie in LAMMPS's own arrays:
 * lammps_extract_atom "x" (positions; LAMMPS keeps x[i] in one contiguous block, so the
 * interleaved layout is borrowed without a copy), "radius" (each grain's radius, borrowed) and
 * "v" (speed, an attribute for colour), and "id" as particle ids (LAMMPS's int tags, borrowed:
 * ids_dtype INSITU_INT32). insitu renders the hand-over
 * as step 1, 2, 3, ... at the simulated time.
 *
 * Usage: insitu_example_lammps PARAMS [HANDOVERS] [--every N] [--particles N] [--input FILE]
 *                              [--grid N (ignored)] [--require-frames]
 *   HANDOVERS  how many times atoms are handed over (default 12); N LAMMPS steps apart
 *   --every    LAMMPS steps between hand-overs (default 500)
 *   --particles  grains to pour (default 800)
 *   --input    the LAMMPS input (default pour.lmp next to PARAMS, else examples/lammps/pour.lmp)
 * Exit status 77 when this LAMMPS lacks the GRANULAR package (the test then skips and says so).
 */
#include <insitu.h>
#include <library.h>

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int usage(void)
{
    fprintf(stderr, "usage: insitu_example_lammps PARAMS [HANDOVERS] [--every N] [--particles N] "
                    "[--input FILE] [--require-frames]\n");
    return 2;
}

static int lammps_failed(void *lmp, const char *what)
{
    char msg[1024] = "";
    if (lammps_has_error(lmp)) {
        lammps_get_last_error_message(lmp, msg, sizeof msg);
        fprintf(stderr, "insitu_example_lammps: LAMMPS %s: %s\n", what, msg);
        return 1;
    }
    return 0;
}

int main(int argc, char **argv)
{
    const char *params = NULL, *input = NULL;
    long handovers = 12, every = 500, natoms = 800;
    int require_frames = 0;
    for (int i = 1; i < argc; ++i) {
        const char *a = argv[i];
        if ((!strcmp(a, "--every") || !strcmp(a, "--particles") || !strcmp(a, "--input") ||
             !strcmp(a, "--grid")) && i + 1 < argc) {
            const char *v = argv[++i];
            if (!strcmp(a, "--input"))
                input = v;
            else if (!strcmp(a, "--every"))
                every = strtol(v, NULL, 10);
            else if (!strcmp(a, "--particles"))
                natoms = strtol(v, NULL, 10);
        } else if (!strcmp(a, "--require-frames")) {
            require_frames = 1;
        } else if (a[0] == '-') {
            return usage();
        } else if (!params) {
            params = a;
        } else {
            handovers = strtol(a, NULL, 10);
        }
    }
    if (!params || handovers < 0 || every < 1 || natoms < 1)
        return usage();

    /* The LAMMPS input: --input, else pour.lmp next to the params file, else the one in the
     * source folder. Checked here, because LAMMPS ends the process (MPI_Abort) on a missing
     * input file rather than returning an error. */
    char input_buf[4096];
    if (!input && strlen(params) < sizeof input_buf - 16) {
        const char *slash = strrchr(params, '/');
        int dir = slash ? (int)(slash - params + 1) : 0;
        snprintf(input_buf, sizeof input_buf, "%.*spour.lmp", dir, params);
        input = input_buf;
        FILE *f = fopen(input, "r");
        if (f)
            fclose(f);
        else
            input = INSITU_LAMMPS_DEFAULT_INPUT;
    }
    FILE *f = input ? fopen(input, "r") : NULL;
    if (!f) {
        fprintf(stderr, "insitu_example_lammps: cannot open the LAMMPS input '%s'\n", input ? input : "");
        return 1;
    }
    fclose(f);

    if (!lammps_config_has_package("GRANULAR")) {
        printf("SKIP: this LAMMPS library was built without the GRANULAR package "
               "(pair_style gran/hooke/history, fix pour, fix wall/gran)\n");
        return 77;
    }

    /* LAMMPS: quiet (its log and screen output off), the atom count as a variable. */
    char nvar[64];
    snprintf(nvar, sizeof nvar, "%ld", natoms);
    char *largs[] = {"insitu_example_lammps", "-log", "none", "-screen", "none", "-nocite",
                     "-var", "natoms", nvar, NULL};
    void *lmp = lammps_open_no_mpi(9, largs, NULL);
    if (!lmp) {
        fprintf(stderr, "insitu_example_lammps: lammps_open_no_mpi failed\n");
        return 1;
    }
    printf("LAMMPS version %d, GRANULAR package present\n", lammps_version(lmp));
    lammps_file(lmp, input);
    if (lammps_failed(lmp, input)) {
        lammps_close(lmp);
        return 1;
    }

    insitu_desc desc = {0};
    desc.params_path = params;
    insitu_context *vis = NULL;
    int failures = 0, frames = 0;
    if (insitu_create(&desc, &vis) != INSITU_OK) {
        fprintf(stderr, "insitu_example_lammps: no pictures: %s\n", insitu_last_error(NULL));
        failures++;
    }

    double *speed = NULL;
    size_t cap = 0;
    double dt = 0.001;
    char cmd[64];
    snprintf(cmd, sizeof cmd, "run %ld pre no post no", every);
    for (long h = 1; h <= handovers; ++h) {
        lammps_command(lmp, cmd);
        if (lammps_failed(lmp, "run")) {
            failures++;
            break;
        }
        int nlocal = lammps_extract_setting(lmp, "nlocal");
        double **x = lammps_extract_atom(lmp, "x");
        double **v = lammps_extract_atom(lmp, "v");
        double *radius = lammps_extract_atom(lmp, "radius");
        int *id = lammps_extract_atom(lmp, "id");   /* tagint is int (LAMMPS_SMALLBIG) */
        double step_time = (double)(h * every) * dt;
        if (nlocal <= 0 || !x || !v || !radius || !id) {
            printf("hand-over %ld (t = %.2f): no atoms yet\n", h, step_time);
            continue;
        }
        if ((size_t)nlocal > cap) {
            cap = (size_t)nlocal;
            free(speed);
            speed = malloc(cap * sizeof *speed);
            if (!speed) {
                fprintf(stderr, "insitu_example_lammps: out of memory\n");
                failures++;
                break;
            }
        }
        double zmax = 0, vmax = 0;
        int contiguous = 1;
        for (int i = 0; i < nlocal; ++i) {
            speed[i] = sqrt(v[i][0] * v[i][0] + v[i][1] * v[i][1] + v[i][2] * v[i][2]);
            contiguous &= x[i] == x[0] + 3 * i;
            zmax = fmax(zmax, x[i][2]);
            vmax = fmax(vmax, speed[i]);
        }
        if (!contiguous) {  /* never seen: LAMMPS allocates x as one block */
            fprintf(stderr, "insitu_example_lammps: LAMMPS's x is not one contiguous block\n");
            failures++;
            break;
        }
        insitu_attribute attr = {"speed", INSITU_FLOAT64, speed, 0};
        insitu_particles p = {0};
        p.count = (size_t)nlocal;
        p.position_dtype = INSITU_FLOAT64;
        p.xyz = x[0];
        p.radius_dtype = INSITU_FLOAT64;
        p.radius = radius;
        p.ids = id;   /* LAMMPS's own tags, read in place */
        p.ids_dtype = sizeof *id == 4 ? INSITU_INT32 : INSITU_INT64;
        p.attribute_count = 1;
        p.attributes = &attr;
        insitu_result r = insitu_set_particles(vis, &p);
        if (r == INSITU_OK)
            r = insitu_step(vis, h, step_time);
        insitu_step_stats st = {0};
        if (r == INSITU_OK && insitu_get_step_stats(vis, &st) == INSITU_OK && st.step == h)
            frames += st.frames_written;
        if (vis && r != INSITU_OK) {
            fprintf(stderr, "insitu_example_lammps: hand-over %ld: %s\n", h, insitu_last_error(vis));
            failures++;
        }
        printf("hand-over %ld (LAMMPS step %ld, t = %.2f): %d grains, highest z %.2f, max speed %.2f, "
               "render %.0f ms\n", h, h * every, step_time, nlocal, zmax, vmax, st.render_ms);
    }
    insitu_destroy(&vis);
    lammps_close(lmp);
    free(speed);
    printf("frames written: %d \n", frames);
    /* out before exit: a sanitizer build's leak check ends the process without flushing */
    fflush(stdout);
    if (require_frames && (failures || frames == 0))
        return 1;
    return 0;
}
