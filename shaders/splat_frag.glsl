#version 450 core
// Far-field splat footprint: the exact projected opacity of DESIGN.md's particle model along
// this pixel's ray, alpha = 1 - exp(-tau(d)), with the closed-form column
//   tau(d) = sigma exp(-kappa d^2/r^2) r sqrt(pi/kappa) erf(sqrt(kappa (1 - d^2/r^2))),
// so a lone splat equals the exact integral of its particle. Output 0: premultiplied colour,
// blended "over" back to front; output 1: the distance along the ray to the particle centre's
// projection, blended with MIN, so it ends up holding the nearest far particle's depth (the
// depth at which the raycast composites the splat layer, paper Eqs. 3-4).
layout(std430, binding = INSITU_BUF_POINTS) readonly buffer Points { vec4 points[]; };
// Per particle (as in raycast_frag.glsl): x = linear rgb as 10-bit unorms, y = sigma's float bits.
layout(std430, binding = INSITU_BUF_COLORS) readonly buffer Colors { uvec2 colors[]; };

uniform vec2 u_resolution;
uniform vec3 u_eye;
uniform vec3 u_right;
uniform vec3 u_up;
uniform vec3 u_forward;
uniform float u_tan_half_fov;
uniform float u_aspect;
uniform float u_kappa;

flat in uint v_index;
layout(location = 0) out vec4 o_color;
layout(location = 1) out vec4 o_depth;

const float SQRT_PI = 1.7724538509055159;

// erf with |error| < 1.2e-7 (Numerical Recipes' erfc Chebyshev fit; as in raycast_frag.glsl).
float erf_approx(float x)
{
    float z = abs(x);
    float t = 1.0 / (1.0 + 0.5 * z);
    float r = t * exp(-z * z - 1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418 +
              t * (-0.18628806 + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587 +
              t * (-0.82215223 + t * 0.17087277)))))))));
    return x >= 0.0 ? 1.0 - r : r - 1.0;
}

float opacity_of(float tau)
{
    return tau < 1e-3 ? tau * (1.0 - tau * (0.5 - tau * (1.0 / 6.0))) : 1.0 - exp(-tau);
}

void main()
{
    vec2 frag = gl_FragCoord.xy;
    float sx = (2.0 * frag.x / u_resolution.x - 1.0) * u_tan_half_fov * u_aspect;
    float sy = (2.0 * frag.y / u_resolution.y - 1.0) * u_tan_half_fov;
    vec3 d = normalize(u_forward + sx * u_right + sy * u_up);
    vec4 pr = points[v_index];
    vec3 oc = pr.xyz - u_eye;
    float tc = dot(oc, d);
    vec3 perp = oc - tc * d;
    float d2 = dot(perp, perp);
    float r = pr.w;
    float q = d2 / (r * r);
    if (!(q < 1.0) || !(tc > 0.0))
        discard;
    float tau = uintBitsToFloat(colors[v_index].y) * exp(-u_kappa * q) * r * (SQRT_PI / sqrt(u_kappa)) *
                erf_approx(sqrt(u_kappa * (1.0 - q)));
    float a = opacity_of(tau);
    if (!(a > 0.0))
        discard;
    uint c = colors[v_index].x;
    vec3 rgb = vec3(float(c & INSITU_RGB_MASK), float((c >> INSITU_RGB_BITS) & INSITU_RGB_MASK),
                    float((c >> (2 * INSITU_RGB_BITS)) & INSITU_RGB_MASK)) * (1.0 / 1023.0);
    o_color = vec4(rgb * a, a);
    o_depth = vec4(tc, 0.0, 0.0, 0.0);
}
