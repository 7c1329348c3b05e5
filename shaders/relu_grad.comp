#version 450
#extension GL_GOOGLE_include_directive : require
// ReLU backward: dx (+)= dy where the forward output (or input: same sign) is positive, else 0.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
#include "vec4_elementwise.glsl"
layout(std430, binding = 0) readonly buffer Fwd { vec4 y[]; };
layout(std430, binding = 1) readonly buffer Dy { vec4 dy[]; };
layout(std430, binding = 2) buffer Dx { vec4 dx[]; };
layout(push_constant) uniform Params { int total, accumulate; } p;

void main() {
  int i = vec4_index(p.total);
  if (i < 0) return;
  vec4 g = mix(vec4(0.0), dy[i], greaterThan(y[i], vec4(0.0)));
  dx[i] = p.accumulate != 0 ? dx[i] + g : g;
}
