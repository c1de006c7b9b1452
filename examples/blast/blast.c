/*
 * blast.c -- a small simulation that takes pictures of itself with insitu.
 *
 * A Sedov-like blast in a clumpy medium on an n^3 grid covering the unit cube, plus a few
 * clusters of dark-matter-like particles orbiting in their own potentials.
 *
 * Gas: the continuity equation d(rho)/dt + div(rho v) = 0, solved with a conservative
 * first-order upwind scheme, in a prescribed velocity field: inside the shock radius
 * R(t) = R0 (t/t0)^(2/5) the gas moves radially at (3/4) dR/dt * r/R (the post-shock speed of
 * a strong gamma = 5/3 shock), outside it drifts in a slow rotation about the y axis. The
 * velocity jump at R compresses the swept-up gas by about 4, the strong-shock ratio, and
 * empties the interior: the expanding shell of a Sedov-Taylor blast.
 *
 * Particles: each cluster has a Plummer-like distribution; every particle moves on a circular
 * orbit about its cluster's centre, in its own plane, at the circular speed of a Plummer
 * potential, and the cluster centres circle the box centre.
 *
 * Usage: insitu_example_blast PARAMS [STEPS] [--grid N] [--particles N] [--require-frames]
 * Pictures are optional: if insitu fails, the run goes on and says so on stderr. With
 * --require-frames the exit code is 1 when any insitu call failed or no frame was written.
 * With INSITU_VERBOSE set in the environment, insitu's info log (one line per rendered step:
 * octree update, upload, render and write times) goes to stderr too.
 */
#include <insitu.h>

#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define PI 3.14159265358979323846

/* ---------------------------------------------------------------- settings */

typedef struct settings {
    const char *params_path;
    long steps;
    int n;                  /* grid cells per axis */
    size_t particles;
    int require_frames;
} settings;

/* The blast: shock radius R0 at time t0, centred in the box. */
static const double blast_t0 = 0.02;
static const double blast_r0 = 0.06;
static const double blast_centre[3] = {0.5, 0.5, 0.5};
static const double ambient_omega = 0.15; /* rotation of the ambient gas, radians per time */
static const double cfl = 0.8;

/* ---------------------------------------------------------------- small helpers */

static double now_ms(void)
{
    struct timespec ts;
    timespec_get(&ts, TIME_UTC);
    return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}

/* splitmix64: reproducible runs without depending on the C library's rand(). */
static uint64_t rng_state = 0x9e3779b97f4a7c15ull;
static double rng_uniform(void)
{
    uint64_t z = (rng_state += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    z ^= z >> 31;
    return (double)(z >> 11) * (1.0 / 9007199254740992.0);
}

static void rng_unit_vector(double v[3])
{
    double z = 2.0 * rng_uniform() - 1.0, phi = 2.0 * PI * rng_uniform();
    double s = sqrt(1.0 - z * z);
    v[0] = s * cos(phi);
    v[1] = s * sin(phi);
    v[2] = z;
}

static void cross(const double a[3], const double b[3], double out[3])
{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

static void normalize(double v[3])
{
    double l = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    v[0] /= l;
    v[1] /= l;
    v[2] /= l;
}

/* Two unit vectors spanning the plane normal to `axis`. */
static void plane_basis(const double axis[3], double e1[3], double e2[3])
{
    double helper[3] = {1.0, 0.0, 0.0};
    if (fabs(axis[0]) > 0.9) {
        helper[0] = 0.0;
        helper[1] = 1.0;
    }
    cross(axis, helper, e1);
    normalize(e1);
    cross(axis, e1, e2);
}

static int compare_doubles(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* ---------------------------------------------------------------- gas */

typedef struct gas {
    int n;
    double dx;
    double *rho, *next;
} gas;

static double shock_radius(double t) { return blast_r0 * pow(t / blast_t0, 0.4); }
static double shock_speed(double t) { return 0.4 * shock_radius(t) / t; }

/* The velocity field at one time: post-shock radial flow inside the shock radius R, blended
 * over about a cell into the slowly rotating ambient gas outside. */
typedef struct flow {
    double R, h;
    double radial;          /* inside: v = radial * (x - centre) */
} flow;

static flow flow_at(const gas *g, double t)
{
    flow fl;
    fl.R = shock_radius(t);
    fl.h = 0.75 * g->dx;
    fl.radial = 0.75 * shock_speed(t) / fl.R;
    return fl;
}

static void flow_velocity(const flow *fl, const double x[3], double v[3])
{
    double d[3] = {x[0] - blast_centre[0], x[1] - blast_centre[1], x[2] - blast_centre[2]};
    double r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    double R = fl->R, h = fl->h;
    double inside;
    if (r2 <= (R - h) * (R - h))
        inside = R > h ? 1.0 : 0.0;
    else if (r2 >= (R + h) * (R + h))
        inside = 0.0;
    else
        inside = 0.5 - 0.5 * sin(0.5 * PI * (sqrt(r2) - R) / h);
    double vr = fl->radial * inside;
    double spin = ambient_omega * (1.0 - inside); /* Omega y x d */
    v[0] = vr * d[0] + spin * d[2];
    v[1] = vr * d[1];
    v[2] = vr * d[2] - spin * d[0];
}

static size_t gas_index(const gas *g, int i, int j, int k)
{
    return (size_t)i + (size_t)g->n * ((size_t)j + (size_t)g->n * (size_t)k);
}

static int gas_init(gas *g, int n)
{
    size_t cells = (size_t)n * (size_t)n * (size_t)n;
    g->n = n;
    g->dx = 1.0 / n;
    g->rho = malloc(cells * sizeof *g->rho);
    g->next = malloc(cells * sizeof *g->next);
    if (!g->rho || !g->next)
        return -1;

    /* A clumpy ambient medium of density ~1, and the blast already at R0: an evacuated
     * interior and the swept-up mass in a thin shell. */
    enum { clumps = 7 };
    static const double clump[clumps][5] = { /* x, y, z, radius, overdensity */
        {0.22, 0.30, 0.35, 0.06, 5.0}, {0.75, 0.70, 0.30, 0.08, 3.0}, {0.30, 0.75, 0.70, 0.05, 6.0},
        {0.70, 0.25, 0.75, 0.07, 4.0}, {0.50, 0.85, 0.45, 0.04, 8.0}, {0.85, 0.50, 0.60, 0.05, 5.0},
        {0.40, 0.40, 0.20, 0.035, 7.0}};
    double shell_width = 1.5 * g->dx;
    double interior = 0.2;
    /* mass the blast swept out of the sphere, put into the shell */
    double swept = (1.0 - interior) * blast_r0 / 3.0 / (shell_width * sqrt(PI));
    for (int k = 0; k < n; ++k)
        for (int j = 0; j < n; ++j)
            for (int i = 0; i < n; ++i) {
                double x = (i + 0.5) * g->dx, y = (j + 0.5) * g->dx, z = (k + 0.5) * g->dx;
                double rho = 1.0;
                for (int c = 0; c < clumps; ++c) {
                    double dx = x - clump[c][0], dy = y - clump[c][1], dz = z - clump[c][2];
                    double s = clump[c][3];
                    rho += clump[c][4] * exp(-(dx * dx + dy * dy + dz * dz) / (s * s));
                }
                double bx = x - blast_centre[0], by = y - blast_centre[1], bz = z - blast_centre[2];
                double r = sqrt(bx * bx + by * by + bz * bz);
                if (r < blast_r0)
                    rho = interior;
                double u = (r - blast_r0) / shell_width;
                rho += swept * exp(-u * u);
                g->rho[gas_index(g, i, j, k)] = rho;
            }
    return 0;
}

static void gas_free(gas *g)
{
    free(g->rho);
    free(g->next);
    g->rho = g->next = NULL;
}

/* The largest stable time step at time t. The unsplit 3D upwind scheme needs
 * (|vx| + |vy| + |vz|) dt / dx <= 1; inside the shock that sum is at most sqrt(3) |v|, outside
 * the rotation's is at most Omega * (largest distance from the axis) * sqrt(2). */
static double gas_time_step(const gas *g, double t)
{
    double vsum_blast = sqrt(3.0) * 0.75 * shock_speed(t);
    double vsum_spin = ambient_omega * sqrt(0.5) * sqrt(2.0);
    return cfl * g->dx / (vsum_blast > vsum_spin ? vsum_blast : vsum_spin);
}

/* Moves the upwind flux through the face on the low side of cell (i, j, k) along `axis`,
 * where the index along `axis` runs to n: face f lies between cells f-1 and f. The flux is
 * taken from one cell and given to the other, so mass is conserved to rounding except
 * through the box faces, where a zero-gradient boundary lets gas in and out. */
static void gas_face(gas *g, const flow *fl, int axis, int i, int j, int k, double c)
{
    int n = g->n, ijk[3] = {i, j, k};
    int f = ijk[axis];
    double x[3] = {(i + 0.5) * g->dx, (j + 0.5) * g->dx, (k + 0.5) * g->dx};
    x[axis] = f * g->dx;
    double v[3];
    flow_velocity(fl, x, v);
    size_t stride = axis == 0 ? 1 : axis == 1 ? (size_t)n : (size_t)n * (size_t)n;
    ijk[axis] = f > 0 ? f - 1 : 0;
    size_t left = gas_index(g, ijk[0], ijk[1], ijk[2]);
    size_t right = f > 0 && f < n ? left + stride : left;
    double flux = c * v[axis] * (v[axis] > 0.0 ? g->rho[left] : g->rho[right]);
    if (f > 0)
        g->next[left] -= flux;
    if (f < n)
        g->next[right] += flux;
}

/* One upwind step from t to t + dt, velocities taken at the half step. */
static void gas_advance(gas *g, double t, double dt)
{
    int n = g->n;
    size_t cells = (size_t)n * (size_t)n * (size_t)n;
    memcpy(g->next, g->rho, cells * sizeof *g->rho);
    flow fl = flow_at(g, t + 0.5 * dt);
    for (int axis = 0; axis < 3; ++axis) {
        int end[3] = {n, n, n};
        end[axis] = n + 1;
        for (int k = 0; k < end[2]; ++k)
            for (int j = 0; j < end[1]; ++j)
                for (int i = 0; i < end[0]; ++i)
                    gas_face(g, &fl, axis, i, j, k, dt / g->dx);
    }
    double *swap = g->rho;
    g->rho = g->next;
    g->next = swap;
}

static void gas_summary(const gas *g, double *mass, double *rho_max)
{
    size_t cells = (size_t)g->n * (size_t)g->n * (size_t)g->n;
    double sum = 0.0, max = 0.0;
    for (size_t c = 0; c < cells; ++c) {
        sum += g->rho[c];
        if (g->rho[c] > max)
            max = g->rho[c];
    }
    *mass = sum * g->dx * g->dx * g->dx;
    *rho_max = max;
}

/* ---------------------------------------------------------------- particles */

enum { cluster_count = 4 };

typedef struct cluster {
    double orbit_radius, orbit_omega, phase;  /* of the centre about the box centre */
    double e1[3], e2[3];                      /* plane of the centre's orbit */
    double plummer_b;                         /* core radius */
    double gm_sqrt;                           /* sqrt(G M) */
} cluster;

typedef struct dark_matter {
    size_t count;
    cluster clusters[cluster_count];
    /* per particle: cluster, orbit radius, angular speed, phase, orbital plane */
    int *which;
    double *a, *omega, *phase, *e1, *e2;
    /* handed to insitu */
    float *x, *y, *z, *radius, *speed;
} dark_matter;

static void cluster_centre(const cluster *c, double t, double pos[3], double vel[3])
{
    double ph = c->phase + c->orbit_omega * t;
    double r = c->orbit_radius, w = c->orbit_omega;
    for (int d = 0; d < 3; ++d) {
        pos[d] = blast_centre[d] + r * (cos(ph) * c->e1[d] + sin(ph) * c->e2[d]);
        vel[d] = r * w * (-sin(ph) * c->e1[d] + cos(ph) * c->e2[d]);
    }
}

static int dark_matter_init(dark_matter *dm, size_t count)
{
    memset(dm, 0, sizeof *dm);
    dm->count = count;
    dm->which = malloc(count * sizeof *dm->which);
    dm->a = malloc(count * sizeof *dm->a);
    dm->omega = malloc(count * sizeof *dm->omega);
    dm->phase = malloc(count * sizeof *dm->phase);
    dm->e1 = malloc(3 * count * sizeof *dm->e1);
    dm->e2 = malloc(3 * count * sizeof *dm->e2);
    dm->x = malloc(count * sizeof *dm->x);
    dm->y = malloc(count * sizeof *dm->y);
    dm->z = malloc(count * sizeof *dm->z);
    dm->radius = malloc(count * sizeof *dm->radius);
    dm->speed = malloc(count * sizeof *dm->speed);
    if (!dm->which || !dm->a || !dm->omega || !dm->phase || !dm->e1 || !dm->e2 || !dm->x ||
        !dm->y || !dm->z || !dm->radius || !dm->speed)
        return -1;

    static const double weight[cluster_count] = {0.4, 0.25, 0.2, 0.15};
    for (int c = 0; c < cluster_count; ++c) {
        cluster *cl = &dm->clusters[c];
        double axis[3];
        rng_unit_vector(axis);
        plane_basis(axis, cl->e1, cl->e2);
        cl->orbit_radius = 0.22 + 0.05 * c;
        cl->orbit_omega = (c % 2 ? -1.0 : 1.0) * (0.5 + 0.1 * c);
        cl->phase = 2.0 * PI * c / cluster_count;
        cl->plummer_b = 0.025 + 0.02 * weight[c];
        /* a particle at the core radius goes round once per time unit */
        cl->gm_sqrt = 2.0 * PI * pow(2.0 * cl->plummer_b * cl->plummer_b, 0.75);
    }
    for (size_t p = 0; p < count; ++p) {
        double u = rng_uniform(), acc = 0.0;
        int c = cluster_count - 1;
        for (int i = 0; i < cluster_count; ++i) {
            acc += weight[i];
            if (u < acc) {
                c = i;
                break;
            }
        }
        const cluster *cl = &dm->clusters[c];
        /* Plummer cumulative mass M(<a) = a^3 / (a^2 + b^2)^(3/2), truncated at 6 b */
        double m = 0.002 + 0.9 * rng_uniform();
        double a = cl->plummer_b / sqrt(pow(m, -2.0 / 3.0) - 1.0);
        if (a > 6.0 * cl->plummer_b)
            a = 6.0 * cl->plummer_b;
        double axis[3];
        rng_unit_vector(axis);
        dm->which[p] = c;
        dm->a[p] = a;
        dm->omega[p] = cl->gm_sqrt / pow(a * a + cl->plummer_b * cl->plummer_b, 0.75);
        dm->phase[p] = 2.0 * PI * rng_uniform();
        plane_basis(axis, &dm->e1[3 * p], &dm->e2[3 * p]);
        /* smoothing length grows outward, as it does with the local particle density */
        dm->radius[p] = (float)(0.003 + 0.03 * a);
    }
    return 0;
}

static void dark_matter_free(dark_matter *dm)
{
    free(dm->which); free(dm->a); free(dm->omega); free(dm->phase); free(dm->e1); free(dm->e2);
    free(dm->x); free(dm->y); free(dm->z); free(dm->radius); free(dm->speed);
    memset(dm, 0, sizeof *dm);
}

/* Positions and speeds at time t (the orbits are exact, so no integration error builds up). */
static void dark_matter_at(dark_matter *dm, double t)
{
    double centre[cluster_count][3], drift[cluster_count][3];
    for (int c = 0; c < cluster_count; ++c)
        cluster_centre(&dm->clusters[c], t, centre[c], drift[c]);
    for (size_t p = 0; p < dm->count; ++p) {
        int c = dm->which[p];
        double ph = dm->phase[p] + dm->omega[p] * t, a = dm->a[p], w = dm->omega[p];
        const double *e1 = &dm->e1[3 * p], *e2 = &dm->e2[3 * p];
        double pos[3], vel[3];
        for (int d = 0; d < 3; ++d) {
            pos[d] = centre[c][d] + a * (cos(ph) * e1[d] + sin(ph) * e2[d]);
            vel[d] = drift[c][d] + a * w * (-sin(ph) * e1[d] + cos(ph) * e2[d]);
        }
        dm->x[p] = (float)pos[0];
        dm->y[p] = (float)pos[1];
        dm->z[p] = (float)pos[2];
        dm->speed[p] = (float)sqrt(vel[0] * vel[0] + vel[1] * vel[1] + vel[2] * vel[2]);
    }
}

/* ---------------------------------------------------------------- insitu glue */

typedef struct pictures {
    insitu_context *vis;
    long failures;
    long frames;
    double *frame_ms;
    size_t frame_ms_count;
} pictures;

static void log_to_stderr(void *user, insitu_log_level level, const char *message)
{
    (void)user;
    static const char *const names[] = {"error", "warning", "info", "debug"};
    int l = (int)level;
    fprintf(stderr, "insitu %s: %s\n", names[l >= 0 && l <= 3 ? l : 0], message);
}

static void pictures_warn(pictures *pic, const char *what, insitu_result r, long step)
{
    pic->failures++;
    if (pic->failures <= 5)
        fprintf(stderr, "warning: step %ld: %s: %s: %s\n", step, what, insitu_result_string(r),
                insitu_last_error(pic->vis));
    if (pic->failures == 5)
        fprintf(stderr, "warning: further insitu warnings are not shown\n");
}

/* Hands this step's data to insitu and lets it decide whether to render. */
static void pictures_step(pictures *pic, const gas *g, const dark_matter *dm, long step, double t)
{
    if (!pic->vis)
        return;
    insitu_grid grid = {0};
    for (int d = 0; d < 3; ++d) {
        grid.dims[d] = g->n;
        grid.spacing[d] = g->dx;
        grid.origin[d] = 0.5 * g->dx;
    }
    grid.dtype = INSITU_FLOAT64;
    grid.values = g->rho;
    grid.name = "density";
    insitu_result r = insitu_set_grid(pic->vis, &grid);
    if (r != INSITU_OK)
        pictures_warn(pic, "insitu_set_grid", r, step);

    insitu_attribute speed = {0};
    speed.name = "speed";
    speed.dtype = INSITU_FLOAT32;
    speed.values = dm->speed;
    insitu_particles parts = {0};
    parts.count = dm->count;
    parts.position_dtype = INSITU_FLOAT32;
    parts.x = dm->x;
    parts.y = dm->y;
    parts.z = dm->z;
    parts.radius_dtype = INSITU_FLOAT32;
    parts.radius = dm->radius;
    parts.attribute_count = 1;
    parts.attributes = &speed;
    r = insitu_set_particles(pic->vis, &parts);
    if (r != INSITU_OK)
        pictures_warn(pic, "insitu_set_particles", r, step);

    r = insitu_step(pic->vis, step, t);
    if (r != INSITU_OK) {
        pictures_warn(pic, "insitu_step", r, step);
        return;
    }
    insitu_step_stats stats;
    r = insitu_get_step_stats(pic->vis, &stats);
    if (r != INSITU_OK) {
        pictures_warn(pic, "insitu_get_step_stats", r, step);
        return;
    }
    if (stats.step == step && stats.frames_written > 0) {
        /* a rendered step renders and writes one frame per camera */
        double *grown = realloc(pic->frame_ms, (pic->frame_ms_count + 1) * sizeof *grown);
        if (grown) {
            pic->frame_ms = grown;
            pic->frame_ms[pic->frame_ms_count++] = stats.render_ms + stats.write_ms;
        }
        pic->frames += stats.frames_written;
    }
}

/* ---------------------------------------------------------------- main */

static int parse_count(const char *text, long lo, long hi, long *out)
{
    char *end = NULL;
    errno = 0;
    long v = strtol(text, &end, 10);
    if (errno || end == text || *end != '\0' || v < lo || v > hi)
        return -1;
    *out = v;
    return 0;
}

static void usage(const char *argv0)
{
    fprintf(stderr,
            "usage: %s PARAMS [STEPS] [--grid N] [--particles N] [--require-frames]\n"
            "  PARAMS            insitu params file (frames go where its [output] says)\n"
            "  STEPS             number of time steps (default 100)\n"
            "  --grid N          grid cells per axis (default 128)\n"
            "  --particles N     number of dark-matter particles (default 20000)\n"
            "  --require-frames  exit 1 if any insitu call failed or no frame was written\n",
            argv0);
}

static int parse_args(int argc, char **argv, settings *s)
{
    s->params_path = NULL;
    s->steps = 100;
    s->n = 128;
    s->particles = 20000;
    s->require_frames = 0;
    int positional = 0;
    for (int i = 1; i < argc; ++i) {
        long v;
        if (strcmp(argv[i], "--require-frames") == 0) {
            s->require_frames = 1;
        } else if (strcmp(argv[i], "--grid") == 0 && i + 1 < argc) {
            if (parse_count(argv[++i], 4, 1024, &v))
                return -1;
            s->n = (int)v;
        } else if (strcmp(argv[i], "--particles") == 0 && i + 1 < argc) {
            if (parse_count(argv[++i], 1, 100000000, &v))
                return -1;
            s->particles = (size_t)v;
        } else if (argv[i][0] == '-') {
            return -1;
        } else if (positional == 0) {
            s->params_path = argv[i];
            positional++;
        } else if (positional == 1) {
            if (parse_count(argv[i], 1, 100000000, &v))
                return -1;
            s->steps = v;
            positional++;
        } else {
            return -1;
        }
    }
    return s->params_path ? 0 : -1;
}

int main(int argc, char **argv)
{
    settings set;
    if (parse_args(argc, argv, &set)) {
        usage(argv[0]);
        return 2;
    }

    gas g = {0};
    dark_matter dm = {0};
    if (gas_init(&g, set.n) || dark_matter_init(&dm, set.particles)) {
        fprintf(stderr, "error: out of memory for a %d^3 grid and %zu particles\n", set.n,
                set.particles);
        gas_free(&g);
        dark_matter_free(&dm);
        return 1;
    }

    pictures pic = {0};
    insitu_desc desc = {0};
    desc.params_path = set.params_path;
    desc.log = log_to_stderr;
    desc.log_level = getenv("INSITU_VERBOSE") ? INSITU_LOG_INFO : INSITU_LOG_WARNING;
    insitu_result r = insitu_create(&desc, &pic.vis);
    if (r != INSITU_OK) {
        fprintf(stderr, "warning: no pictures this run: %s: %s\n", insitu_result_string(r),
                insitu_last_error(pic.vis));
        pic.failures++;
        insitu_destroy(&pic.vis);
    }

    double mass0, rho_max;
    gas_summary(&g, &mass0, &rho_max);
    printf("blast: %d^3 cells, %zu particles, %ld steps, params %s\n", set.n, set.particles,
           set.steps, set.params_path);

    double t = blast_t0, sim_ms = 0.0, hook_ms = 0.0, run_start = now_ms();
    for (long step = 1; step <= set.steps; ++step) {
        double t_start = now_ms();
        double dt = gas_time_step(&g, t);
        gas_advance(&g, t, dt);
        t += dt;
        dark_matter_at(&dm, t);
        double elapsed = now_ms() - t_start;
        sim_ms += elapsed;

        double mass;
        gas_summary(&g, &mass, &rho_max);
        printf("step %5ld  t = %.5f  shock R = %.4f  max density %6.3f  mass %.5f  (%.0f ms)\n",
               step, t, shock_radius(t), rho_max, mass, elapsed);
        fflush(stdout);

        double h0 = now_ms();
        pictures_step(&pic, &g, &dm, step, t);
        hook_ms += now_ms() - h0;
    }

    double median = 0.0;
    if (pic.frame_ms_count > 0) {
        qsort(pic.frame_ms, pic.frame_ms_count, sizeof *pic.frame_ms, compare_doubles);
        size_t h = pic.frame_ms_count / 2;
        median = pic.frame_ms_count % 2 ? pic.frame_ms[h]
                                        : 0.5 * (pic.frame_ms[h - 1] + pic.frame_ms[h]);
    }
    printf("simulation: %.1f ms per step (mean of %ld)\n", sim_ms / (double)set.steps, set.steps);
    printf("frames written: %ld in %zu rendered steps, median frame time %.1f ms "
           "(render + write of all cameras, per rendered step)\n",
           pic.frames, pic.frame_ms_count, median);
    if (pic.failures > 0)
        fprintf(stderr, "warning: %ld insitu call(s) failed\n", pic.failures);

    int status = 0;
    if (set.require_frames && (pic.failures > 0 || pic.frames == 0)) {
        fprintf(stderr, "error: --require-frames: %s\n",
                pic.failures > 0 ? "an insitu call failed" : "no frame was written");
        status = 1;
    }
    /* with [output] write = background, insitu_destroy writes the frames still queued */
    double d0 = now_ms();
    insitu_destroy(&pic.vis);
    double destroy_ms = now_ms() - d0, run_ms = now_ms() - run_start;
    printf("insitu's share of the run: %.1f ms in the steps + %.1f ms in insitu_destroy of %.1f ms (%.1f%%)\n",
           hook_ms, destroy_ms, run_ms, run_ms > 0 ? 100.0 * (hook_ms + destroy_ms) / run_ms : 0.0);
    free(pic.frame_ms);
    dark_matter_free(&dm);
    gas_free(&g);
    return status;
}
