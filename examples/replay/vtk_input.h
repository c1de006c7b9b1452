/*
 * vtk_input.h -- insitu_replay's VTK inputs (.vti, .vtp, .vtk), read with VTK's readers and
 * handed to insitu through the VTK adapter (adapters/vtk). Built only when VTK is found.
 */
#ifndef INSITU_REPLAY_VTK_INPUT_H
#define INSITU_REPLAY_VTK_INPUT_H

#include <insitu.h>

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct replay_vtk_request {
    const char *path;
    const char *field;          /* grid array name, NULL: the active scalars */
    const char *radius_array;   /* .vtp point-data array of radii, NULL: "radius" if present */
    int radius_mode;            /* replay_radius_mode */
    int knn;                    /* k for REPLAY_RADIUS_KNN */
    double constant_radius;     /* > 0, or 0 for the default */
    int64_t step;               /* step number of the frame */
    int repeat;                 /* render the step this many times (timing) */
} replay_vtk_request;

typedef struct replay_vtk_info {
    int has_grid;
    int64_t dims[3];
    char field[64];
    size_t particles;
    char radii[64];             /* how the radii were chosen, for the log line */
    size_t copied_bytes;        /* what the adapter had to convert (non-float arrays) */
} replay_vtk_info;

/* Reads rq->path, hands its image data (grid) or poly data (particles) to ctx and calls
 * insitu_step rq->repeat times, storing each step's wall time in step_ms[i] (milliseconds).
 * Returns 0, or -1 with a message in err (a read error, or insitu's error from the step). */
int replay_vtk_run(insitu_context *ctx, const replay_vtk_request *rq, replay_vtk_info *info,
                   double *step_ms, char *err, size_t errlen);

#ifdef __cplusplus
}
#endif
#endif
