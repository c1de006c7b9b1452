#version 450 core
// One ray per pixel through the grid and the particle octree, front to back, in one integral:
//   dT/ds = -(xi_g + xi_p) T,   dC/ds = (xi_g c_g + xi_p c_p) T
// Each step composites alpha = 1 - exp(-(tau_g + tau_p)) with colour weighted by each
// component's share of tau (paper Eqs. 1-4). Coordinates are "scene space": world shifted
// and scaled on the CPU (in double) so that the scene box is about [0,1]^3 in float.
//
// gl/raycast.c inserts gl/gpu_layout.h (the binding numbers, INSITU_*) and feature #defines
// after the #version line, so a scene without particles compiles no particle code and one
// without a grid no grid code:
//   HAS_GRID, GRID_INVALID (grid texture holds (t*valid, valid)), EXACT_FILTER (trilinear and
//   LUT lerp from texelFetch, no fixed-point hardware weights), HAS_PARTICLES,
//   POINT_MODE (0 exact, 1 project, 2 sample), SORT, LAYERS, DEPTH, LOCAL_MAX,
//   HAS_SPLATS (far-field splats, the paper's hybrid mode: gl/splat.c drew the far particles
//   into a colour + depth layer; the ray integrates grid and near particles up to that depth,
//   composites the layer there (Eqs. 3-4), and only the grid beyond; the octree bound here
//   then holds the near particles alone).

// Ray state, kept in images so that a ray can stop after a budget of loop iterations and go
// on in the next pass (llvmpipe ends every shader invocation's loops after 65535 iterations
// in all, silently; GPUs have watchdogs). gl/raycast.c repeats the pass until no ray is left.
layout(rgba32f, binding = INSITU_IMG_STATE0) uniform image2D u_state0;  // C.rgb, T
layout(rgba32f, binding = INSITU_IMG_STATE1) uniform image2D u_state1;  // t (resume), status, depth, 2 * samples + splat done
#ifdef LAYERS
layout(rgba32f, binding = INSITU_IMG_STATE2) uniform image2D u_state2;  // grid share: C, A
layout(rgba32f, binding = INSITU_IMG_STATE3) uniform image2D u_state3;  // points share
#endif
layout(binding = INSITU_ATOMIC_COUNTERS, offset = 0) uniform atomic_uint u_unfinished;
layout(binding = INSITU_ATOMIC_COUNTERS, offset = 4) uniform atomic_uint u_failed;
uniform int u_budget;          // loop iterations one invocation may spend
uniform int u_first_pass;      // 1: no state to read yet
const float ST_RUNNING = 1.0, ST_DONE = 2.0, ST_FAILED = 3.0;
int it = 0;                    // loop iterations spent in this invocation (all loops count)

uniform vec2 u_resolution;
uniform vec3 u_eye;
uniform vec3 u_right;
uniform vec3 u_up;
uniform vec3 u_forward;
uniform float u_tan_half_fov;
uniform float u_aspect;
uniform float u_termination;
uniform float u_world_scale;   // world length per scene length
uniform float u_step;          // ray step (scene units) on the grid's lattice
uniform vec3 u_scene_lo;       // box that holds everything to integrate
uniform vec3 u_scene_hi;

#ifdef HAS_GRID
layout(binding = INSITU_TEX_GRID) uniform sampler3D u_grid;
layout(binding = INSITU_TEX_TF) uniform sampler1D u_tf;        // rgb linear colour, a extinction per world length
uniform vec3 u_grid_lo;
uniform vec3 u_grid_hi;
uniform vec3 u_grid_origin;    // scene position of node (0,0,0)
uniform vec3 u_grid_inv_spacing;
uniform vec3 u_grid_dims;
uniform float u_tf_size;
#endif

#if defined(HAS_PARTICLES) && POINT_MODE == 1
#define CHUNKED 1
#endif

#ifdef HAS_PARTICLES
// Octree layout: see insitu/src/octree/encode.c.
// Read through buffer textures over the octree's buffers (gl/renderer_int.h says why).
layout(binding = INSITU_TEX_NODES) uniform usamplerBuffer u_tb_nodes;    // uvec2 per child slot
layout(binding = INSITU_TEX_ENTRIES) uniform usamplerBuffer u_tb_entries;  // particle index per entry
layout(binding = INSITU_TEX_POINTS) uniform samplerBuffer u_tb_points;    // centre, radius (scene)
// Per particle: x = linear rgb as 10-bit unorms (r in bits 0-9, g 10-19, b 20-29; a
// quantisation of 1/1023, RMS 2.8e-4, below the presets' error budgets), y = the bits of
// sigma as a float (per scene length). 8 bytes instead of 16: the GPU memory budget.
layout(binding = INSITU_TEX_COLORS) uniform usamplerBuffer u_tb_colors;
#define NODE(k) texelFetch(u_tb_nodes, int(k)).xy
#define ENTRY(k) texelFetch(u_tb_entries, int(k)).x
#define POINT(k) texelFetch(u_tb_points, int(k))
#define COLOR(k) texelFetch(u_tb_colors, int(k)).xy
vec3 p_rgb(uint i)
{
    uint c = COLOR(i).x;
    return vec3(float(c & INSITU_RGB_MASK), float((c >> INSITU_RGB_BITS) & INSITU_RGB_MASK),
                float((c >> (2 * INSITU_RGB_BITS)) & INSITU_RGB_MASK)) * (1.0 / 1023.0);
}
float p_sigma(uint i) { return uintBitsToFloat(COLOR(i).y); }
uniform vec3 u_oct_min;
uniform float u_oct_size;
uniform float u_kappa;
uniform float u_particle_step; // sample/exact step as a fraction of the leaf's smallest radius
#endif

#ifdef HAS_SPLATS
layout(binding = INSITU_TEX_SPLAT_COLOR) uniform sampler2D u_splat_color;   // premultiplied colour and opacity of the far splats
layout(binding = INSITU_TEX_SPLAT_DEPTH) uniform sampler2D u_splat_depth;   // r: distance along the ray (scene units from the eye) of the nearest
#endif

// Ray state
float T = 1.0;
vec3 C = vec3(0.0);
#ifdef LAYERS
vec4 Cg = vec4(0.0);
vec4 Cp = vec4(0.0);
#endif
float depth_s = -1.0;
float splat_done = 0.0;
float n_samples = 0.0;         // march steps taken (the benchmark's samples per pixel)

vec2 box_hit(vec3 o, vec3 d, vec3 lo, vec3 hi)
{
    vec3 inv = 1.0 / d;              // +-inf for axis-parallel rays: IEEE does the right thing
    vec3 t0 = (lo - o) * inv;
    vec3 t1 = (hi - o) * inv;
    // An axis-parallel ray exactly on a face gives 0 * inf = NaN: treat the slab as open.
    // Test t0 and t1 themselves: GLSL leaves min/max of a NaN undefined (llvmpipe returns
    // the other operand), so a NaN is gone after them and the ray missed the box.
    bvec3 on_face = bvec3(uvec3(isnan(t0)) | uvec3(isnan(t1)));
    vec3 tmin = mix(min(t0, t1), vec3(-1e30), on_face);
    vec3 tmax = mix(max(t0, t1), vec3(1e30), on_face);
    return vec2(max(max(tmin.x, tmin.y), max(tmin.z, 0.0)), min(min(tmax.x, tmax.y), tmax.z));
}

// 1 - exp(-tau) without cancellation for small tau.
float opacity_of(float tau)
{
    return tau < 1e-3 ? tau * (1.0 - tau * (0.5 - tau * (1.0 / 6.0))) : 1.0 - exp(-tau);
}

// Composites one step of length h starting at s: grid optical depth tau_g with colour c_g,
// particles' optical depth tau_p with tau-weighted colour sum ctau_p.
void composite(float s, float h, float tau_g, vec3 c_g, float tau_p, vec3 ctau_p)
{
    float tau = tau_g + tau_p;
    if (!(tau > 0.0))
        return;
    float a = opacity_of(tau);
    float w = T * a / tau;
    C += w * (tau_g * c_g + ctau_p);
#ifdef LAYERS
    Cg += w * vec4(tau_g * c_g, tau_g);
    Cp += w * vec4(ctau_p, tau_p);
#endif
    float Tn = T * (1.0 - a);
#ifdef DEPTH
    if (depth_s < 0.0 && Tn <= 0.5)
        depth_s = s + h * clamp(log(T / 0.5) / tau, 0.0, 1.0);
#endif
    T = Tn;
}

#ifdef HAS_SPLATS
// Adds the splat layer at ray parameter s, front to back (paper Eqs. 3-4).
void composite_splat(float s, vec4 sp)
{
    splat_done = 1.0;
    if (!(sp.a > 0.0))
        return;
    C += T * sp.rgb;
#ifdef LAYERS
    Cp += T * sp;
#endif
    float Tn = T * (1.0 - sp.a);
#ifdef DEPTH
    if (depth_s < 0.0 && Tn <= 0.5)
        depth_s = s;
#endif
    T = Tn;
}
#endif

#ifdef HAS_GRID
vec4 lut(float t)
{
#ifdef EXACT_FILTER
    float x = clamp(t, 0.0, 1.0) * (u_tf_size - 1.0);
    float f = floor(x);
    int i0 = int(f);
    int i1 = min(i0 + 1, int(u_tf_size) - 1);
    return mix(texelFetch(u_tf, i0, 0), texelFetch(u_tf, i1, 0), x - f);
#else
    // The nearest of the table's u_tf_size entries: a linear lookup costs llvmpipe a second
    // texel per channel for no visible gain (docs/renderer_notes.md); EXACT_FILTER interpolates.
    return texelFetch(u_tf, int(clamp(t, 0.0, 1.0) * (u_tf_size - 1.0) + 0.5), 0);
#endif
}

// Extinction (per scene length) and colour of the grid at p.
float grid_sample(vec3 p, out vec3 c)
{
    vec3 u = (p - u_grid_origin) * u_grid_inv_spacing;   // node index space
#ifdef EXACT_FILTER
    u = clamp(u, vec3(0.0), u_grid_dims - 1.0);
    vec3 f = floor(u);
    vec3 w = u - f;
    ivec3 i0 = ivec3(f);
    ivec3 i1 = min(i0 + 1, ivec3(u_grid_dims) - 1);
    vec2 v000 = texelFetch(u_grid, ivec3(i0.x, i0.y, i0.z), 0).rg;
    vec2 v100 = texelFetch(u_grid, ivec3(i1.x, i0.y, i0.z), 0).rg;
    vec2 v010 = texelFetch(u_grid, ivec3(i0.x, i1.y, i0.z), 0).rg;
    vec2 v110 = texelFetch(u_grid, ivec3(i1.x, i1.y, i0.z), 0).rg;
    vec2 v001 = texelFetch(u_grid, ivec3(i0.x, i0.y, i1.z), 0).rg;
    vec2 v101 = texelFetch(u_grid, ivec3(i1.x, i0.y, i1.z), 0).rg;
    vec2 v011 = texelFetch(u_grid, ivec3(i0.x, i1.y, i1.z), 0).rg;
    vec2 v111 = texelFetch(u_grid, ivec3(i1.x, i1.y, i1.z), 0).rg;
    vec2 v = mix(mix(mix(v000, v100, w.x), mix(v010, v110, w.x), w.y),
                 mix(mix(v001, v101, w.x), mix(v011, v111, w.x), w.y), w.z);
#else
    vec2 v = texture(u_grid, (u + 0.5) / u_grid_dims).rg;
#endif
#ifdef GRID_INVALID
    float W = v.g;
    if (!(W > 1e-6)) {
        c = vec3(0.0);
        return 0.0;
    }
    float t = v.r / W;
#else
    float W = 1.0;
    float t = v.r;
#endif
    vec4 tf = lut(t);
    c = tf.rgb;
    return tf.a * W * u_world_scale;
}

// The end of the grid's step from s, at most `end`: the box's entry face before the box, the
// next point of its lattice (counted from where the ray enters the box) inside it. on_lattice:
// s is inside the box.
float grid_step_end(float s, float end, vec2 gspan, out bool on_lattice)
{
    on_lattice = false;
    if (s < gspan.x)
        return min(end, gspan.x);
    if (s < gspan.y) {
        on_lattice = true;
        float k = floor((s - gspan.x) / u_step) + 1.0;
        return min(end, min(gspan.x + k * u_step, gspan.y));
    }
    return end;
}

// The grid's optical depth over the step [s, s1] (midpoint rule) and its colour there; none
// outside the box.
float grid_step_tau(vec3 o, vec3 d, float s, float s1, vec2 gspan, out vec3 c_g)
{
    c_g = vec3(0.0);
    float mid = 0.5 * (s + s1);
    return mid > gspan.x && mid < gspan.y ? grid_sample(o + d * mid, c_g) * (s1 - s) : 0.0;
}
#endif

#ifdef HAS_PARTICLES
// A hole in a leaf's list (an incremental update's; HOLES in octree/): flagged, skipped, and
// not counted in `it`, so that a list with holes costs the budget what it would without them
// and every pass ends where it would after a fresh build (gl/raycast.c's budget leaves room).
const uint GAP = 0x80000000u;

// Leaf of the octree at scene point p: its particle count, the offset into entries and word
// count (holes included) of its list, its box.
// The root box is closed, like box_hit's boxes and the octree's membership test: a point on
// an upper face (q == 1) is in the last cell along that axis. Were that face open, a ray
// lying in it (axis-parallel, in the plane x = root_min + root_size) would be outside the
// tree at every t yet inside the box by box_hit, and so creep through the whole box by eps
// steps: ~10^6 composites in float, whose rounded 1 - a moved alpha by 4e-3 (and a cost of
// many passes). Every sphere lies in the root box, so such a ray only touches them.
bool find_leaf(vec3 p, out uint count, out uint offset, out uint span, out vec3 lo, out vec3 hi)
{
    count = 0u;
    offset = 0u;
    span = 0u;
    vec3 q = (p - u_oct_min) / u_oct_size;
    if (any(lessThan(q, vec3(0.0))) || any(greaterThan(q, vec3(1.0))))
        return false;
    uvec3 ci = uvec3(min(q * 2097152.0, vec3(2097151.0)));
    uint node = 0u;
    for (int d = 1; d <= 21; ++d) {
        it++;
        uvec3 b = (ci >> uint(21 - d)) & 1u;
        uvec2 s = NODE(8u * node + b.x + 2u * b.y + 4u * b.z);
        uint type = s.x & 3u;
        if (type == 2u) {
            node = s.y;
            continue;
        }
        count = type != 0u ? (s.x >> 2) : 0u;
        offset = s.y;
        span = count;
        if (type == 3u) {   // a list with holes: its word count first
            span = ENTRY(offset);
            offset++;
        }
        float cell = u_oct_size / float(1u << uint(d));
        lo = u_oct_min + vec3(ci >> uint(21 - d)) * cell;
        hi = lo + cell;
        return true;
    }
    return false;
}

const float SQRT_PI = 1.7724538509055159;

// erf with |error| < 1.2e-7 (Numerical Recipes' erfc Chebyshev fit).
float erf_approx(float x)
{
    float z = abs(x);
    float t = 1.0 / (1.0 + 0.5 * z);
    float r = t * exp(-z * z - 1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418 +
              t * (-0.18628806 + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587 +
              t * (-0.82215223 + t * 0.17087277)))))))));
    return x >= 0.0 ? 1.0 - r : r - 1.0;
}

// Sums over a whole leaf list in fixed point, whose addition (unlike float's) gives the same
// sum in any order (ORDER-FREE LISTS, at walk): a 64-bit accumulator (lo, hi) counting units
// of 2^-fx, fx = fx_bits(count) so that count terms of at most FX_MAX fit. A term is clamped
// to FX_MAX (exp(-4096) is 0 in float: an opaque step stays opaque) and truncated to a unit
// (below 2^-40 for leaves of up to 4096 particles, 2^-32 up to 2^20).
const float FX_MAX = 4096.0;
int fx_bits(uint count)
{
    return min(40, 52 - (findMSB(max(count, 1u)) + 1));
}

void fx_add(inout uvec2 acc, float x, float scale)
{
    float v = clamp(x, 0.0, FX_MAX) * scale;
    float hi = floor(v * (1.0 / 4294967296.0));
    uint carry;
    acc.x = uaddCarry(acc.x, uint(v - hi * 4294967296.0), carry);
    acc.y += uint(hi) + carry;
}

float fx_value(uvec2 acc, float inv_scale)
{
    return (float(acc.y) * 4294967296.0 + float(acc.x)) * inv_scale;
}

// Particles the ray hits within the current leaf segment.
uint l_idx[LOCAL_MAX];
float l_tc[LOCAL_MAX];
float l_d2[LOCAL_MAX];
int l_n = 0;

// Optical depth of particle i over [a, b] on the ray (closest approach tc, impact^2 d2).
float particle_tau(uint i, float tc, float d2, float a, float b)
{
    vec4 pr = POINT(i);
    float r = pr.w;
    float h = sqrt(max(r * r - d2, 0.0));
    a = max(a, tc - h);
    b = min(b, tc + h);
    if (!(b > a))
        return 0.0;
    float k = sqrt(u_kappa) / r;
    return p_sigma(i) * exp(-u_kappa * d2 / (r * r)) * (0.5 * SQRT_PI / k) *
           (erf_approx(k * (b - tc)) - erf_approx(k * (a - tc)));
}

// Midpoint-rule optical depth of particle i over [a, b] clipped to its chord. The kernel
// drops to zero at the sphere; sampling a step that straddles the sphere at its middle would
// charge the whole step or none of it (measured: 0.04 in alpha for kappa = 0.1).
float particle_sample(uint i, float tc, float d2, float a, float b)
{
    vec4 pr = POINT(i);
    float r2 = pr.w * pr.w;
    float h = sqrt(max(r2 - d2, 0.0));
    a = max(a, tc - h);
    b = min(b, tc + h);
    if (!(b > a))
        return 0.0;
    float m = 0.5 * (a + b) - tc;
    return p_sigma(i) * exp(-u_kappa * (d2 + m * m) / r2) * (b - a);
}

// Full-chord optical depth tau(d) of DESIGN.md.
float particle_tau_full(uint i, float d2)
{
    vec4 pr = POINT(i);
    float r = pr.w;
    float q = d2 / (r * r);
    return p_sigma(i) * exp(-u_kappa * q) * r * sqrt(3.14159265 / u_kappa) *
           erf_approx(sqrt(u_kappa * max(1.0 - q, 0.0)));
}
#endif

#ifdef CHUNKED
// Project mode: a ray alternates two loops over stretches ("chunks") of its length. The walk
// goes through CHUNK_LEAVES octree leaves from the chunk's start and lists the particles
// projected in each leaf's segment (tc in [segment start, segment end): a particle in several
// leaves is listed once), at most LOCAL_MAX of them: when more come, the list keeps those
// projected first (a max-heap on tc) and the chunk ends at the first one left out. The list
// is then sorted by projection, each particle's whole tau(d) evaluated once, and particles
// projected at the same point merged. The march integrates the grid over the chunk on its
// lattice and deposits each listed particle in the step holding its projection; off the
// lattice (outside the grid) and with SORT, steps also end at every projection.
// Why not one loop per leaf with the march nested in it (the layout exact and sample keep):
// llvmpipe runs 8 rays in lock step and executes every branch of every `if` for all of them,
// so a march nested in a per-leaf loop costs, per leaf, the most steps any of the 8 rays
// takes in its own leaf, and neighbouring rays fall out of step at the first leaf corner one
// of them clips; the grid's steps were also cut at every leaf face (docs/renderer_notes.md
// has the figures, and those of CHUNK_LEAVES).
const int CHUNK_LEAVES = 4;
float c_t[LOCAL_MAX];    // projection: ray parameter of the closest approach
uint c_i[LOCAL_MAX];     // particle (during the walk)
uint h_i[32];            // the walk's block of a leaf's list: its particles' words
float c_tau[LOCAL_MAX];  // whole tau(d) (after the walk)
vec3 c_ctau[LOCAL_MAX];  // tau times linear colour (after the walk)
int c_n = 0;

void c_swap(int a, int b)
{
    float t = c_t[a];
    c_t[a] = c_t[b];
    c_t[b] = t;
    uint i = c_i[a];
    c_i[a] = c_i[b];
    c_i[b] = i;
}

// One level of the heap's sift-down; j = n once it has settled.
#define C_SIFT_LEVEL                                                        \
    {                                                                       \
        int l = 2 * j + 1;                                                  \
        if (l < n) {                                                        \
            int m = (l + 1 < n && c_t[l + 1] > c_t[l]) ? l + 1 : l;         \
            if (c_t[m] > c_t[j]) {                                          \
                c_swap(j, m);                                               \
                j = m;                                                      \
            } else {                                                        \
                j = n;                                                      \
            }                                                               \
        } else {                                                            \
            j = n;                                                          \
        }                                                                   \
    }
#if LOCAL_MAX > 32
#error "c_sift_down goes down 5 levels: a heap of at most 32"
#endif
// Written out, without a loop: its work depends on the order the leaf's list comes in, and a
// loop's iterations would count in `it` (ORDER-FREE LISTS, at walk).
void c_sift_down(int j, int n)
{
    C_SIFT_LEVEL
    C_SIFT_LEVEL
    C_SIFT_LEVEL
    C_SIFT_LEVEL
    C_SIFT_LEVEL
}

// Closest approach of the ray to particle i: tc, and the squared impact distance d2.
float c_approach(uint i, vec3 o, vec3 d, out float d2, out float r)
{
    vec4 pr = POINT(i);
    vec3 oc = pr.xyz - o;
    float tc = dot(oc, d);
    vec3 perp = oc - tc * d;
    d2 = dot(perp, perp);
    r = pr.w;
    return tc;
}

// ORDER-FREE LISTS. A leaf's list is a set: an update (octree/, DENSE LISTS) puts an
// arriving particle in a departed one's word, or the list's last word there, or the arrival
// after the list, so an updated tree's lists hold a fresh build's particles in another
// order. Frames must still equal the fresh build's bit for bit, so nothing a ray computes or
// charges to `it` (which decides where a pass ends) may depend on that order:
//  - the walk checks a leaf's whole cost before it (its blocks, entries and hits, bounded by
//    what the leaf holds) and charges it after, never within;
//  - the hits are sorted by (projection, particle) and the sort charged k (k - 1) / 2 for the
//    k hits of each leaf (the walk's leaves come in ray order, so only a leaf's own hits can
//    be out of order); the overflow heap's sift-down has no loop, and the heap pass charges
//    its entries and its heapify alone;
//  - a leaf of more than BIG_LEAF particles goes to the heap pass alone (one read charged);
//  - the exact and sample gathers are sorted by particle (a sort charged its bound, not run
//    when the gather is in order already), and the sums over a whole list (a leaf streamed
//    for more hits than the local list holds, a pile merged at one projection) are taken in
//    fixed point (fx_add), where addition is associative.
int c_sortcost = 0;   // the walk's hits' sort charge, k (k - 1) / 2 summed over its leaves
const int BIG_LEAF = 1024;

// Lists the particles hit and projected in [t, t_end).
// Returns where the list stops being complete: t_end, the first projection left out
// (overflow), or where this pass's iteration budget ran out (out_of_budget).
float walk(vec3 o, vec3 d, float t, float t_end, out bool overflow, out bool out_of_budget)
{
    c_n = 0;
    c_sortcost = 0;
    overflow = false;
    out_of_budget = false;
    // what the list's sort and tau and one march step take after the walk
    const int reserve = LOCAL_MAX * LOCAL_MAX / 2 + 8 * LOCAL_MAX + 64;
    float cut = t_end;
    float tw = t;
    float eps = 1e-6 * u_oct_size;
    bool full = false;
    int leaves = 0;
    uint count = 0u, offset = 0u, span = 0u;
    float seg_end = cut;
    while (tw < cut) {
        it++;
        if (it + 32 + reserve > u_budget) {
            out_of_budget = true;
            return tw;
        }
        vec3 lo, hi;
        count = 0u;
        seg_end = cut;
        if (find_leaf(o + d * (tw + eps), count, offset, span, lo, hi)) {
            vec3 inv = 1.0 / d;
            vec3 ta = (lo - o) * inv, tb = (hi - o) * inv;
            bvec3 on_face = bvec3(uvec3(isnan(ta)) | uvec3(isnan(tb)));   // see box_hit
            vec3 tf = mix(max(ta, tb), vec3(1e30), on_face);
            seg_end = min(seg_end, min(min(tf.x, tf.y), tf.z));
        } else {
            // Outside the octree box: on to its entry, if ahead (creeping by eps at a grazing
            // face, as in the per-leaf loop), else nothing more to list.
            vec2 ob = box_hit(o + d * tw, d, u_oct_min, u_oct_min + u_oct_size);
            seg_end = ob.x < ob.y ? min(seg_end, tw + max(ob.x, eps)) : cut;
        }
        if (!(seg_end > tw))
            seg_end = min(tw + eps, cut);
        // The leaf in blocks of 32 entries: first the hits' bits (the loop every entry goes
        // through, kept short: llvmpipe runs all of an `if` for every ray), then the list
        // work for each set bit alone.
        // A block is 32 particles, the holes between them left out (h_i: its particles).
        int n0 = c_n;
        // A leaf of more than BIG_LEAF particles goes straight to the heap pass below, which
        // takes one read of its list (a scan that overflowed would be charged a whole read
        // first: ORDER-FREE LISTS); the chunk then ends at the leaf's end or the heap's cut.
        if (count > uint(BIG_LEAF)) {
            full = true;
            break;
        }
        // Its cost, whatever its list's order: a block, an entry and a hit (up to the one
        // that overflows the list) each count one.
        int nblk = int((min(count, 1u << 28) + 31u) / 32u);
        int lim = int(min(count, uint(LOCAL_MAX - n0 + 1)));
        int leaf_cost = nblk + int(min(count, 1u << 28)) + lim;
        if (it + leaf_cost + reserve > u_budget) {
            // Out of budget: the list is complete up to this leaf.
            out_of_budget = true;
            return tw;
        }
        uint w = 0u;   // the list's next word
        for (uint b0 = 0u; b0 < count && !full; b0 += 32u) {
            uint nb = min(32u, count - b0);
            uint hits = 0u;
            for (uint j = 0u; j < nb && w < span; ++w) {
                uint e = ENTRY(offset + w);
                float d2, r;
                float tc = c_approach(e & ~GAP, o, d, d2, r);
                bool live = e < GAP;
                bool hit = live && d2 < r * r && tc >= tw && tc < seg_end;
                h_i[j] = e;
                hits |= hit ? 1u << j : 0u;
                j += live ? 1u : 0u;
            }
            while (hits != 0u) {
                int j = findLSB(hits);
                hits &= hits - 1u;
                if (c_n == LOCAL_MAX) {
                    full = true;
                    break;
                }
                uint i = h_i[j];
                float d2, r;
                c_t[c_n] = c_approach(i, o, d, d2, r);
                c_i[c_n] = i;
                c_n++;
            }
        }
        if (full) {
            it += nblk + int(min(count, 1u << 28)) + lim;
            c_n = n0;
            break;
        }
        int k = c_n - n0;
        it += nblk + int(min(count, 1u << 28)) + k;
        c_sortcost += k * (k - 1) / 2;
        tw = seg_end;
        // A chunk is a few leaves long: the walk cannot know where the march will stop the
        // ray (early termination), and every leaf walked past that point is wasted.
        if (++leaves >= CHUNK_LEAVES) {
            cut = tw;
            break;
        }
    }
    if (full) {
        // More hits in the leaf at [tw, seg_end) than the list has room for: that leaf again,
        // keeping the earliest projections in a max-heap over the whole list; the chunk ends
        // at the first one left out. An earlier leaf's entries (tc < tw) never leave: this
        // leaf's all project later.
        // Charged its entries and its heapify, checked before (ORDER-FREE LISTS).
        overflow = true;
        cut = seg_end;
        int heap_cost = int(min(count, 1u << 28)) + LOCAL_MAX / 2;
        if (it + heap_cost + reserve > u_budget) {
            out_of_budget = true;
            return tw;
        }
        it += heap_cost;
        for (uint e = 0u; e < span; ++e) {
            uint i = ENTRY(offset + e);
            if (i >= GAP)
                continue;
            float d2, r;
            float tc = c_approach(i, o, d, d2, r);
            if (!(d2 < r * r && tc >= tw && tc < cut))
                continue;
            if (c_n < LOCAL_MAX) {
                c_t[c_n] = tc;
                c_i[c_n] = i;
                c_n++;
                if (c_n == LOCAL_MAX)
                    for (int q = c_n / 2 - 1; q >= 0; --q)
                        c_sift_down(q, c_n);
            } else if (tc >= c_t[0]) {
                cut = min(cut, tc);
            } else {
                // the list's last projection leaves it, and the chunk ends there
                cut = min(cut, c_t[0]);
                c_t[0] = tc;
                c_i[0] = i;
                c_sift_down(0, c_n);
            }
        }
    }
    return cut;
}

// After the walk: sorts the list by (projection, particle), drops what lies at the cut or
// beyond, and turns each entry into its tau and tau-weighted colour, merging equal
// projections (in particle order: ORDER-FREE LISTS). The sort is charged its bound: the
// walk's (its leaves' hits out of order among themselves alone), or after the overflow heap
// the whole list's.
void c_finish(vec3 o, vec3 d, float cut, bool overflow)
{
    it += c_n + (overflow ? c_n * (c_n - 1) / 2 : c_sortcost);
    for (int a = 1; a < c_n; ++a) {
        float kt = c_t[a];
        uint ki = c_i[a];
        int b = a - 1;
        while (b >= 0 && (c_t[b] > kt || (c_t[b] == kt && c_i[b] > ki))) {
            c_t[b + 1] = c_t[b];
            c_i[b + 1] = c_i[b];
            b--;
        }
        c_t[b + 1] = kt;
        c_i[b + 1] = ki;
    }
    int n = 0;
    for (int q = 0; q < c_n; ++q) {
        it++;
        if (!(c_t[q] < cut))
            break;
        float d2, r;
        c_approach(c_i[q], o, d, d2, r);
        float tp = particle_tau_full(c_i[q], d2);
        if (n > 0 && c_t[n - 1] == c_t[q]) {
            c_tau[n - 1] += tp;
            c_ctau[n - 1] += tp * p_rgb(c_i[q]);
        } else {
            c_t[n] = c_t[q];
            c_tau[n] = tp;
            c_ctau[n] = tp * p_rgb(c_i[q]);
            n++;
        }
    }
    c_n = n;
}

// More than LOCAL_MAX particles projected at t itself (a lattice of particles seen along an
// axis, a pile at one centre): their tau summed over the leaf holding t. False: out of budget.
bool c_merge_at(vec3 o, vec3 d, float t, out float tau, out vec3 ctau)
{
    tau = 0.0;
    ctau = vec3(0.0);
    uint count = 0u, offset = 0u, span = 0u;
    vec3 lo, hi;
    if (!find_leaf(o + d * (t + 1e-6 * u_oct_size), count, offset, span, lo, hi))
        return true;
    if (it + int(min(count, 4096u)) + 64 > u_budget)
        return false;
    int fx = fx_bits(count);
    float scale = exp2(float(fx)), inv = exp2(float(-fx));
    uvec2 a_tau = uvec2(0u), a_r = uvec2(0u), a_g = uvec2(0u), a_b = uvec2(0u);
    for (uint e = 0u; e < span; ++e) {
        uint i = ENTRY(offset + e);
        if (i >= GAP)
            continue;
        it++;
        float d2, r;
        float tc = c_approach(i, o, d, d2, r);
        if (tc == t && d2 < r * r) {
            float tp = min(particle_tau_full(i, d2), FX_MAX);
            vec3 ct = tp * p_rgb(i);
            fx_add(a_tau, tp, scale);
            fx_add(a_r, ct.r, scale);
            fx_add(a_g, ct.g, scale);
            fx_add(a_b, ct.b, scale);
        }
    }
    tau = fx_value(a_tau, inv);
    ctau = vec3(fx_value(a_r, inv), fx_value(a_g, inv), fx_value(a_b, inv));
    return true;
}
#endif

#ifdef HAS_SPLATS
// At the start of each stretch of the ray (a chunk, a leaf segment): composites the splat
// layer once t has reached it (true: go round again), else ends the stretch at the layer.
bool at_splat(float t, vec4 splat, float t_splat, inout float end)
{
    if (splat_done != 0.0)
        return false;
    if (t >= t_splat) {
        composite_splat(t, splat);
        return true;
    }
    end = min(end, t_splat);
    return false;
}
#endif

void save(ivec2 px, float t, float status)
{
    imageStore(u_state0, px, vec4(C, T));
    imageStore(u_state1, px, vec4(t, status, depth_s, 2.0 * n_samples + splat_done));
#ifdef LAYERS
    imageStore(u_state2, px, Cg);
    imageStore(u_state3, px, Cp);
#endif
}

void main()
{
    ivec2 px = ivec2(gl_FragCoord.xy);
    float t_resume = 0.0;
    bool resumed = false;
    if (u_first_pass == 0) {
        vec4 s1 = imageLoad(u_state1, px);
        if (s1.y >= ST_DONE)
            return;
        vec4 s0 = imageLoad(u_state0, px);
        C = s0.rgb;
        T = s0.a;
        t_resume = s1.x;
        depth_s = s1.z;
        splat_done = mod(s1.w, 2.0);
        n_samples = floor(0.5 * s1.w);
#ifdef LAYERS
        Cg = imageLoad(u_state2, px);
        Cp = imageLoad(u_state3, px);
#endif
        resumed = true;
    }
    vec2 frag = gl_FragCoord.xy;
    float sx = (2.0 * frag.x / u_resolution.x - 1.0) * u_tan_half_fov * u_aspect;
    float sy = (2.0 * frag.y / u_resolution.y - 1.0) * u_tan_half_fov;
    vec3 o = u_eye;
    vec3 d = normalize(u_forward + sx * u_right + sy * u_up);

    vec2 span = box_hit(o, d, u_scene_lo, u_scene_hi);
#ifdef HAS_GRID
    vec2 gspan = box_hit(o, d, u_grid_lo, u_grid_hi);
    bool grid_hit = gspan.x < gspan.y;
#endif
    // Re-origin the ray where it enters the scene box: inside it, ray parameters stay small
    // and float keeps its precision however far away the camera is.
    float t_base = max(span.x, 0.0);
    o += d * t_base;
    span -= t_base;
#ifdef HAS_GRID
    gspan -= t_base;
#endif
    float stop = 1.0 - u_termination;
    float t = resumed ? t_resume : span.x;
#ifdef HAS_SPLATS
    vec4 splat = texelFetch(u_splat_color, px, 0);
    float t_splat = texelFetch(u_splat_depth, px, 0).r - t_base;
    if (!(splat.a > 0.0))
        splat_done = 1.0;
#endif
    bool progress = false;     // has this pass done any work yet
#ifdef CHUNKED
    while (t < span.y && T > stop) {
        it++;
        float t_end = span.y;
#ifdef HAS_SPLATS
        if (at_splat(t, splat, t_splat, t_end))
            continue;
#endif
        bool overflow, out_of_budget;
        float cut = walk(o, d, t, t_end, overflow, out_of_budget);
        if (!(cut > t)) {
            float tp;
            vec3 ctp;
            if (overflow && !out_of_budget && c_merge_at(o, d, t, tp, ctp)) {
                composite(t, 0.0, 0.0, vec3(0.0), tp, ctp);
                progress = true;
                // on just past them (the next float up: the grid over that is nothing), so
                // that the next walk, in this pass or the next, leaves them out
                t += max(t * 1.2e-7, 1e-30);
                continue;
            }
            // Out of budget before anything fitted: go on from t in the next pass (a leaf
            // too large for one pass at its start fails: nothing would ever fit).
            if (!progress) {
                save(px, t, ST_FAILED);
                atomicCounterIncrement(u_failed);
            } else {
                save(px, t, ST_RUNNING);
                atomicCounterIncrement(u_unfinished);
            }
            return;
        }
        c_finish(o, d, cut, overflow);
        progress = true;
        int p = 0;             // next particle to deposit; c_t[p] >= s at every step's start
        float s = t;
        while (s < cut && T > stop) {
            it++;
            if (it + 8 + c_n - p > u_budget) {
                // Every particle projected before s is in: go on from s in the next pass.
                save(px, s, ST_RUNNING);
                atomicCounterIncrement(u_unfinished);
                return;
            }
            n_samples += 1.0;
            float s1 = cut;
            bool on_lattice = false;
#ifdef HAS_GRID
            if (grid_hit)
                s1 = grid_step_end(s, s1, gspan, on_lattice);
#endif
#ifndef SORT
            if (!on_lattice)
#endif
            if (p < c_n) {
                // steps end at projections: the next one past s (merged ones are distinct)
                float tn = c_t[p] > s ? c_t[p] : (p + 1 < c_n ? c_t[p + 1] : s1);
                s1 = min(s1, tn);
            }
            if (!(s1 > s))
                s1 = min(cut, s + max(1e-7, abs(s) * 4e-7));
            float h = s1 - s;
            float tau_g = 0.0;
            vec3 c_g = vec3(0.0);
#ifdef HAS_GRID
            if (grid_hit)
                tau_g = grid_step_tau(o, d, s, s1, gspan, c_g);
#endif
            float tau_p = 0.0;
            vec3 ctau_p = vec3(0.0);
            while (p < c_n && c_t[p] < s1) {
                it++;
                tau_p += c_tau[p];
                ctau_p += c_ctau[p];
                p++;
            }
            composite(s, h, tau_g, c_g, tau_p, ctau_p);
            s = s1;
        }
        t = cut;
    }
#else
    while (t < span.y && T > stop) {
        it++;
        float seg_end = span.y;
#ifdef HAS_SPLATS
        if (at_splat(t, splat, t_splat, seg_end))
            continue;
#endif
        uint count = 0u;
#ifdef HAS_PARTICLES
        uint offset = 0u, span = 0u;
        vec3 lo, hi;
        // Look the leaf up a hair past t so that a ray on a face picks the cell ahead.
        float eps = 1e-6 * u_oct_size;
        bool in_tree = find_leaf(o + d * (t + eps), count, offset, span, lo, hi);
        if (in_tree) {
            vec3 inv = 1.0 / d;
            vec3 ta = (lo - o) * inv, tb = (hi - o) * inv;
            // NaN (on a face, parallel to it) before max, which would drop it (see box_hit)
            bvec3 on_face = bvec3(uvec3(isnan(ta)) | uvec3(isnan(tb)));
            vec3 tf = mix(max(ta, tb), vec3(1e30), on_face);
            seg_end = min(seg_end, min(min(tf.x, tf.y), tf.z));
        } else {
            // Outside the octree box: go to its entry, if ahead, else to the end. A ray that
            // meets a face at a grazing angle can still be outside at t + eps, rounded: then
            // creep on by eps rather than skip the box (ob.x <= eps, the box not yet behind).
            vec2 ob = box_hit(o + d * t, d, u_oct_min, u_oct_min + u_oct_size);
            if (ob.x < ob.y)
                seg_end = min(seg_end, t + max(ob.x, eps));
        }
        if (!(seg_end > t))
            seg_end = t + eps;
        // The gather costs `count` iterations (and the sort up to LOCAL_MAX^2 / 2).
        int seg_cost = int(min(count, uint(1u << 30))) + LOCAL_MAX * LOCAL_MAX / 2 + 32;
        if (it + seg_cost > u_budget) {
            if (!progress) {
                save(px, t, ST_FAILED);
                atomicCounterIncrement(u_failed);
            } else {
                save(px, t, ST_RUNNING);
                atomicCounterIncrement(u_unfinished);
            }
            return;
        }
        // Gather the particles whose chord meets this segment.
        l_n = 0;
        bool overflow = false, ascending = true;
        float rmin = 1e30;
        for (uint e = 0u; e < span; ++e) {
            uint i = ENTRY(offset + e);
            if (i >= GAP)
                continue;
            it++;
            vec4 pr = POINT(i);
            vec3 oc = pr.xyz - o;
            float tc = dot(oc, d);
            vec3 perp = oc - tc * d;
            float d2 = dot(perp, perp);
            float r2 = pr.w * pr.w;
            if (d2 >= r2)
                continue;
            float h = sqrt(r2 - d2);
            if (tc + h <= t || tc - h >= seg_end)
                continue;
            if (l_n < LOCAL_MAX) {
                ascending = ascending && (l_n == 0 || i > l_idx[l_n - 1]);
                l_idx[l_n] = i;
                l_tc[l_n] = tc;
                l_d2[l_n] = d2;
                l_n++;
            } else {
                overflow = true;
            }
            rmin = min(rmin, pr.w);
        }
        if (overflow) {
            l_n = 0;   // more hits than the local list holds: stream the leaf's list each step
        } else {
            // in particle order, whatever the list's (ORDER-FREE LISTS, at walk); charged its
            // bound, which seg_cost kept room for
            it += l_n * (l_n - 1) / 2;
            for (int a = 1; a < (ascending ? 0 : l_n); ++a) {
                uint ki = l_idx[a];
                float kt = l_tc[a], kd = l_d2[a];
                int b = a - 1;
                while (b >= 0 && l_idx[b] > ki) {
                    l_idx[b + 1] = l_idx[b];
                    l_tc[b + 1] = l_tc[b];
                    l_d2[b + 1] = l_d2[b];
                    b--;
                }
                l_idx[b + 1] = ki;
                l_tc[b + 1] = kt;
                l_d2[b + 1] = kd;
            }
        }
        bool has_points = l_n > 0 || overflow;
#else
        bool has_points = false;
        bool overflow = false;
#endif
#ifdef HAS_GRID
        bool grid_here = grid_hit && seg_end > gspan.x && t < gspan.y;
#else
        bool grid_here = false;
#endif
        if (!grid_here && !has_points) {
            t = seg_end;   // empty space: skip the whole segment (paper Sec. 3.2)
            progress = true;
            continue;
        }
        // March the segment. Steps end on the grid's lattice (so the grid is sampled the
        // same way whatever the leaves), at the grid box's faces, and, for particles, at
        // a fraction of the smallest radius (exact and sample; project takes the chunked loop).
        float s = t;
#ifdef HAS_PARTICLES
        int step_cost = (overflow ? int(min(count, uint(1u << 30))) : l_n) * 2 + 8;
#else
        int step_cost = 8;
#endif
        while (s < seg_end && T > stop) {
            it++;
            if (it + step_cost > u_budget) {
                // Out of budget: go on from s in the next pass.
                if (!progress && s == t) {
                    save(px, s, ST_FAILED);
                    atomicCounterIncrement(u_failed);
                } else {
                    save(px, s, ST_RUNNING);
                    atomicCounterIncrement(u_unfinished);
                }
                return;
            }
            progress = true;
            n_samples += 1.0;
            float s1 = seg_end;
#ifdef HAS_GRID
            bool on_lattice;
            if (grid_here)
                s1 = grid_step_end(s, s1, gspan, on_lattice);
#endif
#ifdef HAS_PARTICLES
#if POINT_MODE == 0
            if (has_points)
                s1 = min(s1, s + u_particle_step * rmin);
#elif POINT_MODE == 2
            // steps resolve the kernel: its width is r / sqrt(kappa), narrower than r for
            // kappa > 4 (at kappa = 1000 steps of r/8 alias: 0.6 in alpha)
            if (has_points)
                s1 = min(s1, s + u_particle_step * rmin * min(1.0, 2.0 * inversesqrt(u_kappa)));
#endif
#endif
            if (!(s1 > s))
                s1 = min(seg_end, s + max(1e-7, abs(s) * 4e-7));
            float h = s1 - s;
            float tau_g = 0.0;
            vec3 c_g = vec3(0.0);
#ifdef HAS_GRID
            if (grid_here)
                tau_g = grid_step_tau(o, d, s, s1, gspan, c_g);
#endif
            float tau_p = 0.0;
            vec3 ctau_p = vec3(0.0);
#ifdef HAS_PARTICLES
#if POINT_MODE == 0
            for (int q = 0; q < l_n; ++q) {
                it++;
                float tp = particle_tau(l_idx[q], l_tc[q], l_d2[q], s, s1);
                tau_p += tp;
                ctau_p += tp * p_rgb(l_idx[q]);
            }
#elif POINT_MODE == 2
            for (int q = 0; q < l_n; ++q) {
                it++;
                float tp = particle_sample(l_idx[q], l_tc[q], l_d2[q], s, s1);
                tau_p += tp;
                ctau_p += tp * p_rgb(l_idx[q]);
            }
#endif
            if (overflow) {
                // the whole list, summed in fixed point (ORDER-FREE LISTS, at walk)
                int fx = fx_bits(count);
                float scale = exp2(float(fx)), inv = exp2(float(-fx));
                uvec2 a_tau = uvec2(0u), a_r = uvec2(0u), a_g = uvec2(0u), a_b = uvec2(0u);
                for (uint e = 0u; e < span; ++e) {
                    uint i = ENTRY(offset + e);
                    if (i >= GAP)
                        continue;
                    it++;
                    vec4 pr = POINT(i);
                    vec3 oc = pr.xyz - o;
                    float tc = dot(oc, d);
                    vec3 perp = oc - tc * d;
                    float d2 = dot(perp, perp);
                    if (d2 >= pr.w * pr.w)
                        continue;
#if POINT_MODE == 0
                    float tp = particle_tau(i, tc, d2, s, s1);
#elif POINT_MODE == 2
                    float tp = particle_sample(i, tc, d2, s, s1);
#endif
                    tp = min(tp, FX_MAX);
                    vec3 ct = tp * p_rgb(i);
                    fx_add(a_tau, tp, scale);
                    fx_add(a_r, ct.r, scale);
                    fx_add(a_g, ct.g, scale);
                    fx_add(a_b, ct.b, scale);
                }
                tau_p += fx_value(a_tau, inv);
                ctau_p += vec3(fx_value(a_r, inv), fx_value(a_g, inv), fx_value(a_b, inv));
            }
#endif
            composite(s, h, tau_g, c_g, tau_p, ctau_p);
            s = s1;
        }
        t = seg_end;
    }
#endif
#ifdef HAS_SPLATS
    if (splat_done == 0.0 && T > stop)
        composite_splat(t_splat, splat);   // the layer lies at (or, rounded, beyond) the box's end
#endif
#ifdef DEPTH
    // Depth along the camera's viewing axis, world units; never reached: a huge finite value.
    depth_s = depth_s >= 0.0 ? (depth_s + t_base) * u_world_scale * dot(d, u_forward) : 3.4e38;
#endif
    save(px, 0.0, ST_DONE);
}
