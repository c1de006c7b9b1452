/*
 * readers.h -- readers of saved simulation data for insitu_replay, and the k-nearest-
 * neighbour radii.
 *
 * Every reader fills a replay_data it owns on success and returns 0; on failure it returns -1,
 * leaves *out empty (replay_data_free is still safe) and writes a message into err (errlen
 * bytes, NUL-terminated). Readers never trust a count, length or offset in a file: each is
 * checked against the bytes actually there, so a malformed or truncated file gives a message,
 * never a read out of bounds. The *_memory functions take the whole file as a buffer and are
 * meant for fuzz harnesses as much as for the tool; they never read past buf + len.
 *
 * Grid convention (insitu's): value (i,j,k) is the centre of a cell at origin + (i,j,k)*spacing,
 * stored x fastest.
 */
#ifndef INSITU_REPLAY_READERS_H
#define INSITU_REPLAY_READERS_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define REPLAY_MAX_ATTRS 8

typedef struct replay_data {
    /* grid (has_grid == 0: none) */
    int has_grid;
    int64_t dims[3];
    double origin[3], spacing[3];
    double *grid;                 /* dims[0]*dims[1]*dims[2] values, x fastest, malloc'd */
    char grid_name[64];
    /* particles */
    size_t count;
    double *pos;                  /* 3 * count, interleaved x y z, malloc'd (NULL if count 0) */
    double *radius;               /* count smoothing lengths from the file, or NULL */
    /* the domain the file states (BoxSize, Enzo domain); has_box == 0: unknown */
    int has_box;
    double box_lo[3], box_hi[3];
    /* time stored in the file; has_time == 0: none */
    int has_time;
    double time;
    /* cycle number stored with the data (Enzo InitialCycleNumber); has_cycle == 0: none */
    int has_cycle;
    long cycle;
    /* named per-particle attributes, count doubles each, malloc'd ("mass", "u", ...) */
    size_t attr_count;
    char attr_name[REPLAY_MAX_ATTRS][32];
    double *attr[REPLAY_MAX_ATTRS];
    int enzo_grids;               /* grids in the Enzo hierarchy (0 for other formats) */
    char format[32];              /* "gadget1", "gadget-hdf5", "enzo", "npy", "vtk" */
} replay_data;

void replay_data_free(replay_data *d);

/* Reads a whole file into a malloc'd buffer (*len bytes, plus a NUL after them). */
int replay_read_file(const char *path, unsigned char **buf, size_t *len, char *err, size_t errlen);

/* Gadget-2 "format 1" binary snapshot or initial conditions: Fortran records with 4-byte
 * length markers (either byte order, found from the first marker, which must be 256), the
 * 256-byte header, then the POS block (float32, or float64 when its length says so) holding
 * the positions of all particle types in order. The particle count is the sum of the header's
 * npart[6], which must match the POS record's length. Format 1 records carry no names, so
 * smoothing lengths are not read (radius stays NULL). Attributes: "mass" (from the header's
 * mass table or the MASS block) when VEL, ID and MASS are there, and "u" (the U block) when
 * every particle is gas. BoxSize (when > 0) gives the box,
 * the header's time the time. Bytes after the blocks read are ignored. */
int replay_read_gadget1_memory(const void *buf, size_t len, replay_data *out, char *err, size_t errlen);

/* NumPy .npy (versions 1-3): a little-endian float32 or float64 C-order array of shape (N, 3),
 * read as N particle positions. */
int replay_read_npy_memory(const void *buf, size_t len, replay_data *out, char *err, size_t errlen);

/* One grid of an Enzo .hierarchy file. */
typedef struct replay_enzo_grid {
    long id;
    int64_t dims[3];              /* active cells, End - Start + 1 */
    double left[3], right[3];
    double time;
    long particles;
    char file[256];               /* base name of its HDF5 file (the folder is dropped) */
} replay_enzo_grid;

/* Parses the text of an Enzo .hierarchy file (len bytes, need not be NUL-terminated) into a
 * malloc'd array of *count grids. Grids must be numbered 1, 2, ... in order; each needs
 * GridRank 3, GridDimension, GridStartIndex, GridEndIndex, GridLeftEdge and GridRightEdge
 * with start <= end < dimension and left < right. */
int replay_parse_enzo_hierarchy(const char *text, size_t len, replay_enzo_grid **grids, size_t *count,
                                char *err, size_t errlen);

/* Whether the readers that need HDF5 were built (1) or not (0). */
int replay_have_hdf5(void);

/* Enzo packed-AMR output: `path` is the parameter file (e.g. moving7_0010), its .hierarchy or
 * one of its .cpuNNNN files. Reads the root grid's (Grid 1's) dataset `field` (default
 * "Density"; stored C [z][y][x], no ghost zones, any float or integer type) as the grid over
 * the root grid's edges, and particle_position_x/y/z of every grid that has particles (each
 * Enzo particle lives in exactly one grid, the finest that holds it), with the attribute
 * "particle_mass" where every grid has it. Time: the root grid's; cycle: the parameter
 * file's InitialCycleNumber when the parameter file is there. */
int replay_read_enzo(const char *path, const char *field, replay_data *out, char *err, size_t errlen);

/* Gadget HDF5 snapshot: /PartType0/Coordinates (N x 3, float or double), the optional
 * /PartType0/SmoothingLength (N, each > 0) as radii, the optional Masses, InternalEnergy and
 * Density as attributes "mass", "u", "density" (without Masses, "mass" is the /Header's
 * MassTable[0] for every particle when that is > 0), /Header attributes BoxSize and Time. */
int replay_read_gadget_hdf5(const char *path, replay_data *out, char *err, size_t errlen);

/* Distance from each of the n points (pos, 3 doubles each) to its k-th nearest other point,
 * into radius[n], with a k-d tree (O(n log n) build, about O(log n + k) per query).
 * k is clamped to n - 1. A radius of 0 (coincident points) is raised to the smallest positive
 * radius found, or, if none, to 1e-6 of the bounding box's diagonal (or 1 for a single point),
 * so every radius is positive. Returns 0, or -1 on bad arguments or out of memory. */
int replay_knn_radii(const double *pos, size_t n, int k, double *radius, char *err, size_t errlen);

/* How particle radii are chosen (insitu_replay --radius). */
typedef enum replay_radius_mode {
    REPLAY_RADIUS_AUTO = 0,   /* the file's smoothing lengths where it has them, else KNN */
    REPLAY_RADIUS_FILE,       /* the file's smoothing lengths; an error if it has none */
    REPLAY_RADIUS_KNN,        /* distance to the k-th nearest neighbour */
    REPLAY_RADIUS_CONSTANT    /* one radius for all */
} replay_radius_mode;

/* Half the mean interparticle spacing, (bounding-box volume / n)^(1/3) / 2, with flat axes
 * given the largest extent; 1 for a single point. The default constant radius. */
double replay_default_constant_radius(const double *pos, size_t n);

/* Cloud-in-cell deposit of the particles onto an n^3 grid covering their bounding box (padded
 * by one cell), in particles per unit volume, as the data's grid (replacing any). */
int replay_deposit_grid(replay_data *d, int n, char *err, size_t errlen);

#ifdef __cplusplus
}
#endif
#endif
