/* test_camera.c -- camera placement, orbits, pixel rays and the EXR matrices. */
#include "check.h"
#include "util.h"
#include "camera.h"

static insitu__camera cam(void)
{
    insitu__camera c;
    memset(&c, 0, sizeof c);
    c.position[2] = 5;
    c.up[1] = 1;
    c.fov_deg = 90;
    c.width = 200;
    c.height = 100;
    return c;
}

static void basis(void)
{
    insitu__camera c = cam();
    insitu__view v;
    insitu__camera_view(&c, 0, &v);
    /* on +z looking at the origin with y up: right = +x, up = +y, forward = -z */
    CHECK_NEAR(v.right[0], 1, 1e-15); CHECK_NEAR(v.up[1], 1, 1e-15); CHECK_NEAR(v.forward[2], -1, 1e-15);
    CHECK_NEAR(v.aspect, 2.0, 0);
    CHECK_NEAR(v.tan_half_fov, 1.0, 1e-15);
    /* a tilted up vector is orthogonalised */
    c.up[0] = 0.3;
    insitu__camera_view(&c, 0, &v);
    double d = v.up[0] * v.forward[0] + v.up[1] * v.forward[1] + v.up[2] * v.forward[2];
    CHECK_NEAR(d, 0, 1e-15);
}

static void orbit(void)
{
    insitu__camera c = cam();
    c.orbit_deg = 90;
    insitu__view v;
    insitu__camera_view(&c, 1, &v);
    /* +90 degrees about +y (right-handed) takes +z to +x */
    CHECK_NEAR(v.eye[0], 5, 1e-12); CHECK_NEAR(v.eye[2], 0, 1e-12);
    insitu__camera_view(&c, 4, &v);
    CHECK_NEAR(v.eye[0], 0, 1e-12); CHECK_NEAR(v.eye[2], 5, 1e-12);
    /* a long run: the angle stays exact */
    c.orbit_deg = 0.5;
    insitu__camera_view(&c, 720000001, &v);
    CHECK_NEAR(v.eye[0], 5 * sin(0.5 * INSITU__PI / 180), 1e-9);
}

static void pixel_rays(void)
{
    insitu__camera c = cam();
    insitu__view v;
    insitu__camera_view(&c, 0, &v);
    double d[3];
    insitu__view_ray(&v, 100, 50, d); /* image centre */
    CHECK_NEAR(d[2], -1, 1e-15);
    insitu__view_ray(&v, 200, 50, d); /* right edge: 45 deg * aspect */
    CHECK_NEAR(d[0] / -d[2], 2.0, 1e-12);
    insitu__view_ray(&v, 100, 0, d); /* top edge: +y */
    CHECK_NEAR(d[1] / -d[2], 1.0, 1e-12);
}

static void matrices(void)
{
    insitu__camera c = cam();
    c.position[0] = 1; c.position[1] = 2; c.position[2] = 7;
    c.look_at[0] = 1; c.look_at[1] = 2; c.look_at[2] = 0;
    insitu__view v;
    insitu__camera_view(&c, 0, &v);
    float w2c[16], w2n[16];
    insitu__view_matrices(&v, w2c, w2n);
    /* row vectors: p_cam = p * M. The look-at point is 7 units down -z in camera space. */
    double p[4] = {1, 2, 0, 1}, q[4] = {0};
    for (int col = 0; col < 4; ++col)
        for (int k = 0; k < 4; ++k)
            q[col] += p[k] * w2c[k * 4 + col];
    CHECK_NEAR(q[0], 0, 1e-5); CHECK_NEAR(q[1], 0, 1e-5); CHECK_NEAR(q[2], -7, 1e-5);
    /* a point at the top edge of the view lands at NDC y = 1 */
    double t[4] = {1, 2 + 7 * v.tan_half_fov, 0, 1}, n[4] = {0};
    for (int col = 0; col < 4; ++col)
        for (int k = 0; k < 4; ++k)
            n[col] += t[k] * w2n[k * 4 + col];
    CHECK_NEAR(n[1] / n[3], 1.0, 1e-5);
    CHECK_NEAR(n[0] / n[3], 0.0, 1e-5);
}

CHECK_MAIN({"basis", basis}, {"orbit", orbit}, {"pixel_rays", pixel_rays}, {"matrices", matrices})
