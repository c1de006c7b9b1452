/* camera.h -- cameras, views, matrices (camera.c). Never installed. */
#ifndef INSITU_CAMERA_H
#define INSITU_CAMERA_H

#include "util.h"

#define INSITU__MAX_CAMERAS 32
#define INSITU__MAX_CAMERA_NAME 42   /* "camera " + 42 fills inih's section name */

typedef struct insitu__camera {
    char name[64];
    double position[3];
    double look_at[3];
    double up[3];
    double fov_deg;            /* vertical field of view */
    int width, height;
    double orbit_deg;          /* degrees per step about the axis through look_at along up */
} insitu__camera;

/* A camera placed for one step: orthonormal right/up/forward (right-handed world; forward
 * points from the eye to look_at; image x goes along right, image y down against up). */
typedef struct insitu__view {
    double eye[3], right[3], up[3], forward[3];
    double tan_half_fov;       /* vertical */
    double aspect;             /* width / height */
    int width, height;
    double near_plane, far_plane; /* for worldToNDC only */
} insitu__view;

/* Places camera c for `step` (orbit angle = orbit_deg * step). */
void insitu__camera_view(const insitu__camera *c, int64_t step, insitu__view *v);
/* Unit direction of the ray through image point (px, py): pixel (i, j) has its centre at
 * (i + 0.5, j + 0.5), row j = 0 at the top of the image. */
void insitu__view_ray(const insitu__view *v, double px, double py, double dir[3]);
/* worldToCamera and worldToNDC as Imath M44f stores them (row-vector convention,
 * p' = p * M, translation in m[12..14]), the form EXR compositing tools read. The camera
 * space is OpenEXR's/Imath's: x right, y up, looking down -z. */
void insitu__view_matrices(const insitu__view *v, float world_to_camera[16], float world_to_ndc[16]);

#endif /* INSITU_CAMERA_H */
