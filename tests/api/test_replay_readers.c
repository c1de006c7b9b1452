/* test_replay_readers.c -- the replay tool's readers (examples/replay/readers.c) on the real
 * data in ../shared/data, on damaged copies of it, and the k-nearest-neighbour radii against
 * a brute-force search. */
#include "check.h"
#include "readers.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#ifdef INSITU_REPLAY_HAVE_HDF5
#include <hdf5.h>
#endif

static const char *gadget_path = INSITU_DATA_DIR "/gadget2_gassphere/gassphere_littleendian.dat";
static const char *npy_path = INSITU_DATA_DIR "/vtk/halo_low_res.npy";
static const char *enzo_path = INSITU_DATA_DIR "/enzo_moving7/moving7_0010";

#define GADGET_WHAT "the Gadget-2 gassphere initial conditions (gadget2_gassphere/, from the Gadget-2.0.7 distribution)"
#define NPY_WHAT "the halo particle positions (vtk/halo_low_res.npy, VTK's test data)"
#define ENZO_WHAT "the Enzo moving7 output (enzo_moving7/, yt's test data)"

static unsigned char *slurp(const char *path, size_t *len)
{
    unsigned char *b = NULL;
    char err[512];
    if (replay_read_file(path, &b, len, err, sizeof err)) {
        fprintf(stderr, "%s\n", err);
        exit(1);
    }
    return b;
}

static void gadget1_real(void)
{
    check_need_data(gadget_path, GADGET_WHAT);
    size_t len;
    unsigned char *b = slurp(gadget_path, &len);
    replay_data d;
    char err[512] = "";
    CHECK_MSG(replay_read_gadget1_memory(b, len, &d, err, sizeof err) == 0, "%s", err);
    CHECK_EQ_INT(d.count, 1472);
    double rmax = 0;
    for (size_t i = 0; i < d.count; ++i) {
        double *p = d.pos + 3 * i;
        rmax = fmax(rmax, sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]));
    }
    /* The Evrard sphere has unit radius (the ICs place particles inside it). */
    CHECK_NEAR(rmax, 1.0, 0.1);
    CHECK(d.radius == NULL);
    int have_mass = 0, have_u = 0;
    for (size_t a = 0; a < d.attr_count; ++a) {
        have_mass |= strcmp(d.attr_name[a], "mass") == 0;
        have_u |= strcmp(d.attr_name[a], "u") == 0;
    }
    CHECK(have_mass);
    CHECK(have_u);
    double msum = 0;
    for (size_t a = 0; a < d.attr_count; ++a)
        if (strcmp(d.attr_name[a], "mass") == 0)
            for (size_t i = 0; i < d.count; ++i)
                msum += d.attr[a][i];
    printf("gassphere: %zu particles, max radius %.4f, total mass %.6f\n", d.count, rmax, msum);
    CHECK_NEAR(msum, 1.0, 1e-3); /* the Evrard ICs have unit total mass */
    replay_data_free(&d);
    free(b);
}

/* Every truncation of the file and a few corruptions give a message, never a crash (run
 * under the sanitizer build too); only the full file (and longer) reads. */
static void gadget1_damaged(void)
{
    check_need_data(gadget_path, GADGET_WHAT);
    size_t len;
    unsigned char *b = slurp(gadget_path, &len);
    size_t ok = 0;
    for (size_t n = 0; n < len; n += (n < 300 ? 1 : 97)) {
        unsigned char *c = malloc(n ? n : 1);
        memcpy(c, b, n);
        replay_data d;
        char err[512] = "";
        int rc = replay_read_gadget1_memory(c, n, &d, err, sizeof err);
        if (rc == 0)
            ++ok;
        else
            CHECK_MSG(err[0] != 0, "no message for a file cut at %zu bytes", n);
        if (n == 300)
            printf("cut at 300 bytes: %s\n", err);
        replay_data_free(&d);
        free(c);
    }
    /* Positions alone (cut after the POS block) are a valid input. */
    CHECK_MSG(ok > 0, "no truncated prefix read at all");
    unsigned char *c = malloc(len);
    memcpy(c, b, len);
    c[4] = 0xff; c[5] = 0xff; c[6] = 0xff; c[7] = 0x7f;  /* npart[0] huge */
    replay_data d;
    char err[512] = "";
    CHECK(replay_read_gadget1_memory(c, len, &d, err, sizeof err) != 0);
    printf("npart[0] = 2^31-1: %s\n", err);
    replay_data_free(&d);
    memcpy(c, b, len);
    c[264] ^= 0x40;  /* POS start marker */
    CHECK(replay_read_gadget1_memory(c, len, &d, err, sizeof err) != 0);
    printf("POS marker changed: %s\n", err);
    replay_data_free(&d);
    free(c);
    free(b);
}

static void npy_real_and_damaged(void)
{
    check_need_data(npy_path, NPY_WHAT);
    size_t len;
    unsigned char *b = slurp(npy_path, &len);
    replay_data d;
    char err[512] = "";
    CHECK_MSG(replay_read_npy_memory(b, len, &d, err, sizeof err) == 0, "%s", err);
    CHECK_EQ_INT(d.count, 32314);
    double lo = INFINITY, hi = -INFINITY;
    for (size_t i = 0; i < d.count; ++i) {
        lo = fmin(lo, d.pos[3 * i]);
        hi = fmax(hi, d.pos[3 * i]);
    }
    printf("halo: %zu points, x in [%.3f, %.3f]\n", d.count, lo, hi);
    CHECK_NEAR(lo, 74.5105, 1e-3);
    CHECK_NEAR(hi, 78.9183, 1e-3);
    replay_data_free(&d);
    for (size_t n = 0; n < 200; ++n) {
        CHECK(replay_read_npy_memory(b, n, &d, err, sizeof err) != 0);
        replay_data_free(&d);
    }
    CHECK(replay_read_npy_memory(b, len - 1, &d, err, sizeof err) != 0);
    printf("one byte short: %s\n", err);
    replay_data_free(&d);
    free(b);
}

/* Distances to the k-th neighbour from the k-d tree equal a brute-force search's, on random
 * points, on a lattice (many equal distances) and with coincident points. */
static int cmp_d(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static void knn_vs_brute_force(void)
{
    uint64_t s = 12345;
    for (int trial = 0; trial < 3; ++trial) {
        size_t n = trial == 1 ? 512 : 1500;
        double *pos = malloc(3 * n * sizeof *pos), *r = malloc(n * sizeof *r), *d2 = malloc(n * sizeof *d2);
        for (size_t i = 0; i < n; ++i)
            for (int a = 0; a < 3; ++a) {
                s = s * 6364136223846793005ull + 1442695040888963407ull;
                double u = (double)(s >> 11) / 9007199254740992.0;
                if (trial == 1)
                    pos[3 * i + a] = (double)((i >> (3 * a)) & 7);   /* 8^3 lattice */
                else
                    pos[3 * i + a] = trial == 2 && i % 3 == 0 && i > 0 ? pos[3 * (i - 1) + a] : u * u;
            }
        int ks[3] = {1, 8, 32};
        for (int ki = 0; ki < 3; ++ki) {
            int k = ks[ki];
            char err[256];
            CHECK(replay_knn_radii(pos, n, k, r, err, sizeof err) == 0);
            size_t bad = 0;
            for (size_t i = 0; i < n; ++i) {
                size_t m = 0;
                for (size_t j = 0; j < n; ++j)
                    if (j != i) {
                        double dx = pos[3 * i] - pos[3 * j], dy = pos[3 * i + 1] - pos[3 * j + 1],
                               dz = pos[3 * i + 2] - pos[3 * j + 2];
                        d2[m++] = dx * dx + dy * dy + dz * dz;
                    }
                qsort(d2, m, sizeof *d2, cmp_d);
                double want = sqrt(d2[k - 1]);
                /* a zero distance (coincident points) is raised to a positive radius */
                if (want > 0 && fabs(r[i] - want) > 1e-12 * (1 + want))
                    ++bad;
            }
            for (size_t i = 0; i < n; ++i)
                CHECK(r[i] > 0);
            printf("trial %d, n %zu, k %d: %zu radii differ from brute force\n", trial, n, k, bad);
            CHECK_EQ_INT(bad, 0);
        }
        free(pos);
        free(r);
        free(d2);
    }
}

static void enzo_hierarchy_errors(void)
{
    replay_enzo_grid *g;
    size_t n;
    char err[512];
    const char *good = "Grid = 1\nGridRank = 3\nGridDimension = 22 22 22\nGridStartIndex = 3 3 3\n"
                       "GridEndIndex = 18 18 18\nGridLeftEdge = 0 0 0\nGridRightEdge = 1 1 1\n"
                       "NumberOfParticles = 5\nBaryonFileName = /a/b/x.cpu0000\n";
    CHECK_MSG(replay_parse_enzo_hierarchy(good, strlen(good), &g, &n, err, sizeof err) == 0, "%s", err);
    if (n == 1) {
        CHECK_EQ_INT(g[0].dims[0], 16);
        CHECK_EQ_INT(g[0].particles, 5);
        CHECK(strcmp(g[0].file, "x.cpu0000") == 0);
    }
    free(g);
    const char *bad[] = {
        "",
        "Grid = 2\n",
        "Grid = 1\nGridRank = 2\n",
        "Grid = 1\nGridRank = 3\nGridDimension = 22 22\n",
        "Grid = 1\nGridRank = 3\nGridDimension = 22 22 22\nGridStartIndex = 3 3 3\nGridEndIndex = 18 18 30\n"
        "GridLeftEdge = 0 0 0\nGridRightEdge = 1 1 1\n",
        "Grid = 1\nGridRank = 3\nGridDimension = 22 22 22\nGridStartIndex = 3 3 3\nGridEndIndex = 18 18 18\n"
        "GridLeftEdge = 0 0 1\nGridRightEdge = 1 1 1\n",
        "Grid = 1\nGridRank = 3\nGridDimension = 22 22 22\nGridStartIndex = 3 3 3\nGridEndIndex = 18 18 18\n"
        "GridLeftEdge = 0 0 0\n",
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; ++i) {
        err[0] = 0;
        CHECK_MSG(replay_parse_enzo_hierarchy(bad[i], strlen(bad[i]), &g, &n, err, sizeof err) != 0,
                  "bad hierarchy %zu accepted", i);
        CHECK(err[0] != 0);
        printf("bad hierarchy %zu: %s\n", i, err);
    }
}

static void enzo_real(void)
{
    check_need_data(INSITU_DATA_DIR "/enzo_moving7/moving7_0010.cpu0000", ENZO_WHAT);
    check_need_data(INSITU_DATA_DIR "/enzo_moving7/moving7_0010.hierarchy", ENZO_WHAT);
    check_need_data(enzo_path, ENZO_WHAT);
    if (!replay_have_hdf5())
        check_skip("built without HDF5");
    replay_data d;
    char err[1024] = "";
    const char *variants[3] = {enzo_path, INSITU_DATA_DIR "/enzo_moving7/moving7_0010.hierarchy",
                               INSITU_DATA_DIR "/enzo_moving7/moving7_0010.cpu0000"};
    for (int v = 0; v < 3; ++v) {
        CHECK_REQUIRE(replay_read_enzo(variants[v], NULL, &d, err, sizeof err) == 0, "%s", err);
        CHECK_REQUIRE(d.has_grid, "no grid read from %s", variants[v]);
        CHECK_EQ_INT(d.dims[0], 16);
        CHECK_EQ_INT(d.dims[1], 16);
        CHECK_EQ_INT(d.dims[2], 16);
        CHECK_NEAR(d.spacing[0], 1.0 / 16, 1e-12);
        CHECK_NEAR(d.origin[0], 0.5 / 16, 1e-12);
        /* the particle counts of the 10 grids in moving7_0010.hierarchy */
        CHECK_EQ_INT(d.count, 4962 + 577 + 49 + 28 + 1670 + 1173 + 490 + 169 + 67 + 48);
        CHECK_EQ_INT(d.enzo_grids, 10);
        CHECK(d.has_cycle && d.cycle == 10);
        CHECK_NEAR(d.time, 0.81751317119117, 1e-12);
        double lo = INFINITY, hi = 0, sum = 0;
        for (size_t i = 0; i < 16 * 16 * 16; ++i) {
            lo = fmin(lo, d.grid[i]);
            hi = fmax(hi, d.grid[i]);
            sum += d.grid[i];
        }
        size_t inside = 0;
        for (size_t i = 0; i < 3 * d.count; ++i)
            inside += d.pos[i] >= 0 && d.pos[i] <= 1;
        if (v == 0)
            printf("enzo: 16^3 Density in [%.4g, %.4g], mean %.4g; %zu particles, %zu attributes\n",
                   lo, hi, sum / 4096, d.count, d.attr_count);
        CHECK(lo > 0);
        CHECK(hi > 10 * lo);   /* a collapse: the density has structure */
        CHECK_EQ_INT(inside, 3 * d.count);
        replay_data_free(&d);
    }
    CHECK(replay_read_enzo(enzo_path, "NoSuchField", &d, err, sizeof err) != 0);
    printf("missing field: %s\n", err);
    CHECK(strstr(err, "NoSuchField") != NULL);
    CHECK(replay_read_enzo(INSITU_TEST_TMP "/no_such_enzo_0000", NULL, &d, err, sizeof err) != 0);
    printf("missing output: %s\n", err);
}

/* A Gadget HDF5 snapshot written here (the shared data has none): the gassphere's positions,
 * smoothing lengths 0.1 + i * 1e-5, its masses, BoxSize 3, Time 0.25; read back exactly. */
static void gadget_hdf5_roundtrip(void)
{
    check_need_data(gadget_path, GADGET_WHAT);
    check_need_data(INSITU_DATA_DIR "/enzo_moving7/moving7_0010.cpu0000", ENZO_WHAT);
#ifndef INSITU_REPLAY_HAVE_HDF5
    check_skip("built without HDF5");
#else
    size_t len;
    unsigned char *b = slurp(gadget_path, &len);
    replay_data g1;
    char err[1024] = "";
    CHECK(replay_read_gadget1_memory(b, len, &g1, err, sizeof err) == 0);
    free(b);
    char path[512];
    snprintf(path, sizeof path, "%s/gadget_hdf5_%ld.hdf5", INSITU_TEST_TMP, (long)getpid());
    hid_t f = H5Fcreate(path, H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    hid_t hdr = H5Gcreate2(f, "/Header", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    hid_t scalar = H5Screate(H5S_SCALAR);
    double box = 3.0, t = 0.25;
    hid_t a = H5Acreate2(hdr, "BoxSize", H5T_NATIVE_DOUBLE, scalar, H5P_DEFAULT, H5P_DEFAULT);
    H5Awrite(a, H5T_NATIVE_DOUBLE, &box);
    H5Aclose(a);
    a = H5Acreate2(hdr, "Time", H5T_NATIVE_DOUBLE, scalar, H5P_DEFAULT, H5P_DEFAULT);
    H5Awrite(a, H5T_NATIVE_DOUBLE, &t);
    H5Aclose(a);
    H5Sclose(scalar);
    H5Gclose(hdr);
    hid_t p0 = H5Gcreate2(f, "/PartType0", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    hsize_t dims[2] = {g1.count, 3};
    float *pf = malloc(3 * g1.count * sizeof *pf);
    for (size_t i = 0; i < 3 * g1.count; ++i)
        pf[i] = (float)g1.pos[i];
    hid_t sp = H5Screate_simple(2, dims, NULL);
    hid_t ds = H5Dcreate2(p0, "Coordinates", H5T_NATIVE_FLOAT, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    H5Dwrite(ds, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, pf);
    H5Dclose(ds);
    H5Sclose(sp);
    double *h = malloc(g1.count * sizeof *h);
    for (size_t i = 0; i < g1.count; ++i)
        h[i] = 0.1 + 1e-5 * (double)i;
    sp = H5Screate_simple(1, dims, NULL);
    ds = H5Dcreate2(p0, "SmoothingLength", H5T_NATIVE_DOUBLE, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    H5Dwrite(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, h);
    H5Dclose(ds);
    H5Sclose(sp);
    for (size_t a = 0; a < g1.attr_count; ++a)
        if (strcmp(g1.attr_name[a], "mass") == 0) {
            sp = H5Screate_simple(1, dims, NULL);
            ds = H5Dcreate2(p0, "Masses", H5T_NATIVE_DOUBLE, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
            H5Dwrite(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, g1.attr[a]);
            H5Dclose(ds);
            H5Sclose(sp);
        }
    H5Gclose(p0);
    H5Fclose(f);

    replay_data d;
    CHECK_MSG(replay_read_gadget_hdf5(path, &d, err, sizeof err) == 0, "%s", err);
    CHECK_EQ_INT(d.count, g1.count);
    size_t diff = 0;
    for (size_t i = 0; i < 3 * d.count && i < 3 * g1.count; ++i)
        diff += d.pos[i] != (double)pf[i];
    CHECK_EQ_INT(diff, 0);
    CHECK(d.radius != NULL);
    if (d.radius)
        for (size_t i = 0; i < d.count; ++i)
            diff += d.radius[i] != h[i];
    CHECK_EQ_INT(diff, 0);
    CHECK(d.has_box && d.box_hi[0] == 3.0);
    CHECK(d.has_time && d.time == 0.25);
    CHECK(d.attr_count == 1 && strcmp(d.attr_name[0], "mass") == 0);
    replay_data_free(&d);
    /* Not a Gadget snapshot: an Enzo file has no /PartType0. */
    CHECK(replay_read_gadget_hdf5(INSITU_DATA_DIR "/enzo_moving7/moving7_0010.cpu0000", &d, err, sizeof err) != 0);
    printf("enzo file as gadget-hdf5: %s\n", err);
    /* The snapshot is left for the test replay.gadget_hdf5, under a fixed name. */
    char keep[512];
    snprintf(keep, sizeof keep, "%s/gadget_hdf5_snapshot.hdf5", INSITU_TEST_TMP);
    CHECK(rename(path, keep) == 0);
    free(pf);
    free(h);
    replay_data_free(&g1);
#endif
}

/* Random byte corruptions of the real files (headers, record markers, the npy header text,
 * the hierarchy's numbers): every reader either reads or names a problem, never crashes or
 * reads out of bounds (the sanitizer build, INSITU_SANITIZE=ON, checks the latter). */
static void random_corruption(void)
{
    check_need_data(gadget_path, GADGET_WHAT);
    check_need_data(npy_path, NPY_WHAT);
    check_need_data(INSITU_DATA_DIR "/enzo_moving7/moving7_0010.hierarchy", ENZO_WHAT);
    const char *paths[3] = {gadget_path, npy_path, INSITU_DATA_DIR "/enzo_moving7/moving7_0010.hierarchy"};
    uint64_t s = 99;
    for (int f = 0; f < 3; ++f) {
        size_t len;
        unsigned char *b = slurp(paths[f], &len);
        unsigned char *c = malloc(len + 1);
        size_t ok = 0, failed = 0, silent = 0;
        for (int trial = 0; trial < 1500; ++trial) {
            memcpy(c, b, len + 1);
            int flips = 1 + trial % 4;
            for (int k = 0; k < flips; ++k) {
                s = s * 6364136223846793005ull + 1442695040888963407ull;
                size_t at = (size_t)(s >> 33) % (len < 700 ? len : 700);
                c[at] = (unsigned char)(s >> 17);
            }
            size_t n = trial % 5 == 4 ? (size_t)(s >> 40) % len : len;  /* sometimes truncated too */
            char err[512] = "";
            int rc;
            if (f == 2) {
                replay_enzo_grid *g = NULL;
                size_t ng = 0;
                rc = replay_parse_enzo_hierarchy((const char *)c, n, &g, &ng, err, sizeof err);
                free(g);
            } else {
                replay_data d;
                rc = f == 0 ? replay_read_gadget1_memory(c, n, &d, err, sizeof err)
                            : replay_read_npy_memory(c, n, &d, err, sizeof err);
                replay_data_free(&d);
            }
            if (rc == 0)
                ++ok;
            else {
                ++failed;
                silent += err[0] == 0;
            }
        }
        printf("%s: 1500 corruptions: %zu read, %zu refused (%zu without a message)\n", paths[f], ok, failed, silent);
        CHECK_EQ_INT(silent, 0);
        free(c);
        free(b);
    }
}

static void deposit_conserves_count(void)
{
    check_need_data(gadget_path, GADGET_WHAT);
    size_t len;
    unsigned char *b = slurp(gadget_path, &len);
    replay_data d;
    char err[512] = "";
    CHECK(replay_read_gadget1_memory(b, len, &d, err, sizeof err) == 0);
    free(b);
    CHECK_MSG(replay_deposit_grid(&d, 24, err, sizeof err) == 0, "%s", err);
    double sum = 0, vol = d.spacing[0] * d.spacing[1] * d.spacing[2];
    for (size_t i = 0; i < 24 * 24 * 24; ++i)
        sum += d.grid[i] * vol;
    CHECK_NEAR(sum, (double)d.count, 1e-9 * d.count);
    replay_data_free(&d);
}

int main(int argc, char **argv)
{
    static const check_case cases[] = {
        {"gadget1_real", gadget1_real},
        {"gadget1_damaged", gadget1_damaged},
        {"npy_real_and_damaged", npy_real_and_damaged},
        {"knn_vs_brute_force", knn_vs_brute_force},
        {"enzo_hierarchy_errors", enzo_hierarchy_errors},
        {"enzo_real", enzo_real},
        {"gadget_hdf5_roundtrip", gadget_hdf5_roundtrip},
        {"deposit_conserves_count", deposit_conserves_count},
        {"random_corruption", random_corruption},
    };
    return check_main(argc, argv, cases, sizeof cases / sizeof cases[0]);
}
