#version 450 core
// Far-field splats (paper Sec. 3.2, end): one screen-facing quad per far particle, drawn
// back to front (gl/splat.c sorts them on the CPU), as two triangles: vertex v belongs to
// splat v / 6 (one plain draw, not instanced: llvmpipe runs its vertex pipeline once per
// instance, measured ~5 us per splat). Each quad is a square
// perpendicular to the eye->centre axis, at the centre, of half side D r / sqrt(D^2 - r^2):
// it holds the disk in which the sphere's cone of rays from the eye cuts that plane, so every
// pixel whose ray meets the sphere is covered (point sprites would be capped in size).
// Coordinates are the raycast's scene space; the projection is the raycast's pixel -> ray
// mapping inverted, so a fragment's ray is exactly the ray the raycast casts for that pixel.
layout(std430, binding = INSITU_BUF_POINTS) readonly buffer Points { vec4 points[]; };  // centre, radius (scene)
layout(std430, binding = INSITU_BUF_ORDER) readonly buffer Order { uint order[]; };    // far particles, far to near

uniform vec3 u_eye;
uniform vec3 u_right;
uniform vec3 u_up;
uniform vec3 u_forward;
uniform float u_tan_half_fov;
uniform float u_aspect;

flat out uint v_index;

void main()
{
    int splat = gl_VertexID / 6, corner_id = gl_VertexID - 6 * splat;
    uint i = order[splat];
    v_index = i;
    vec4 pr = points[i];
    vec3 oc = pr.xyz - u_eye;
    float D2 = dot(oc, oc);
    float r = pr.w;
    float D = sqrt(D2);
    vec3 ax = oc / D;
    // gl/splat.c sends only particles whose sphere does not hold the eye (D > r).
    float half_side = 1.0001 * r * D / sqrt(max(D2 - r * r, 1e-30 * D2));
    vec3 a = abs(ax.y) < 0.9 ? vec3(0.0, 1.0, 0.0) : vec3(1.0, 0.0, 0.0);
    vec3 u = normalize(cross(ax, a));
    vec3 v = cross(ax, u);
    const ivec2 corners[6] = ivec2[6](ivec2(-1, -1), ivec2(1, -1), ivec2(-1, 1), ivec2(-1, 1), ivec2(1, -1), ivec2(1, 1));
    vec2 corner = vec2(corners[corner_id]);
    vec3 p = oc + half_side * (corner.x * u + corner.y * v);   // relative to the eye
    float xc = dot(p, u_right), yc = dot(p, u_up), zc = dot(p, u_forward);
    // w = zc: perspective divide gives the raycast's sx, sy; z = zc - near clips what lies
    // behind the eye (near: a tiny fraction of the particle's distance).
    gl_Position = vec4(xc / (u_tan_half_fov * u_aspect), yc / u_tan_half_fov, zc - 1e-6 * D, zc);
}
