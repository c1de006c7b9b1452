/* camera.c -- camera placement, orbits, rays and the matrices written into EXR headers. */
#include "camera.h"

#include <math.h>

static void sub3(const double a[3], const double b[3], double o[3])
{
    o[0] = a[0] - b[0]; o[1] = a[1] - b[1]; o[2] = a[2] - b[2];
}
static double dot3(const double a[3], const double b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
static void cross3(const double a[3], const double b[3], double o[3])
{
    double x = a[1] * b[2] - a[2] * b[1], y = a[2] * b[0] - a[0] * b[2], z = a[0] * b[1] - a[1] * b[0];
    o[0] = x; o[1] = y; o[2] = z;
}
static void normalize3(double v[3])
{
    double l = sqrt(dot3(v, v));
    if (l > 0) { v[0] /= l; v[1] /= l; v[2] /= l; }
}

/* Rodrigues rotation of v about unit axis k by angle a. */
static void rotate3(const double v[3], const double k[3], double a, double o[3])
{
    double c = cos(a), s = sin(a), kxv[3];
    cross3(k, v, kxv);
    double kv = dot3(k, v);
    for (int i = 0; i < 3; ++i)
        o[i] = v[i] * c + kxv[i] * s + k[i] * kv * (1 - c);
}

void insitu__camera_view(const insitu__camera *c, int64_t step, insitu__view *v)
{
    double axis[3] = {c->up[0], c->up[1], c->up[2]};
    normalize3(axis);
    double rel[3];
    sub3(c->position, c->look_at, rel);
    if (c->orbit_deg != 0.0) {
        /* fmod keeps the angle exact for long runs (step * deg grows without bound). */
        double deg = fmod(c->orbit_deg * (double)step, 360.0);
        double r[3];
        rotate3(rel, axis, deg * INSITU__PI / 180.0, r);
        rel[0] = r[0]; rel[1] = r[1]; rel[2] = r[2];
    }
    for (int i = 0; i < 3; ++i)
        v->eye[i] = c->look_at[i] + rel[i];
    sub3(c->look_at, v->eye, v->forward);
    normalize3(v->forward);
    cross3(v->forward, axis, v->right);
    normalize3(v->right);
    cross3(v->right, v->forward, v->up);
    normalize3(v->up);
    v->tan_half_fov = tan(c->fov_deg * INSITU__PI / 360.0);
    v->width = c->width;
    v->height = c->height;
    v->aspect = (double)c->width / (double)c->height;
    double dist = sqrt(dot3(rel, rel));
    v->near_plane = dist > 0 ? dist * 1e-3 : 1e-3;
    v->far_plane = dist > 0 ? dist * 1e3 : 1e3;
}

void insitu__view_ray(const insitu__view *v, double px, double py, double dir[3])
{
    double sx = (2.0 * px / v->width - 1.0) * v->tan_half_fov * v->aspect;
    double sy = (1.0 - 2.0 * py / v->height) * v->tan_half_fov;
    for (int i = 0; i < 3; ++i)
        dir[i] = v->forward[i] + sx * v->right[i] + sy * v->up[i];
    normalize3(dir);
}

void insitu__view_matrices(const insitu__view *v, float w2c[16], float w2ndc[16])
{
    /* Camera space: x = right, y = up, z = -forward. Row-vector convention: p_cam = p * M,
     * so the basis vectors are the matrix's columns and the translation its last row. */
    double m[16] = {0};
    const double *ax[3] = {v->right, v->up, v->forward};
    for (int col = 0; col < 3; ++col) {
        double sgn = col == 2 ? -1.0 : 1.0;
        for (int row = 0; row < 3; ++row)
            m[row * 4 + col] = sgn * ax[col][row];
        m[12 + col] = -sgn * dot3(ax[col], v->eye);
    }
    m[15] = 1.0;
    /* OpenGL-style perspective projection, written for row vectors (transpose of the usual). */
    double f = 1.0 / v->tan_half_fov, n = v->near_plane, fa = v->far_plane;
    double p[16] = {0};
    p[0] = f / v->aspect;
    p[5] = f;
    p[10] = (fa + n) / (n - fa);
    p[11] = -1.0;
    p[14] = 2.0 * fa * n / (n - fa);
    for (int i = 0; i < 16; ++i)
        w2c[i] = (float)m[i];
    for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) {
            double s = 0;
            for (int k = 0; k < 4; ++k)
                s += m[r * 4 + k] * p[k * 4 + c];
            w2ndc[r * 4 + c] = (float)s;
        }
}
