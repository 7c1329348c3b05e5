#version 450
#extension GL_GOOGLE_include_directive : require
// Clip backward: dx (+)= dy where the forward output lies strictly inside (lo, hi), else 0 (the clamped
// values do not depend on x).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
#include "vec4_elementwise.glsl"
layout(std430, binding = 0) readonly buffer Fwd { vec4 y[]; };
layout(std430, binding = 1) readonly buffer Dy { vec4 dy[]; };
layout(std430, binding = 2) buffer Dx { vec4 dx[]; };
layout(push_constant) uniform Params { int total, accumulate; float lo, hi; } p;

void main() {
  int i = vec4_index(p.total);
  if (i < 0) return;
  vec4 v = y[i];
  bvec4 inside = bvec4(uvec4(greaterThan(v, vec4(p.lo))) & uvec4(lessThan(v, vec4(p.hi))));
  vec4 g = mix(vec4(0.0), dy[i], inside);
  dx[i] = p.accumulate != 0 ? dx[i] + g : g;
}
