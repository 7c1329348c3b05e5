#version 450
#extension GL_GOOGLE_include_directive : require
// Clip backward: dx (+)= dy where the forward output lies strictly inside (lo, hi), else 0 (the clamped
// values do not depend on x).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
#include "linear_index.glsl"
layout(std430, binding = 0) readonly buffer Fwd { float y[]; };
layout(std430, binding = 1) readonly buffer Dy { float dy[]; };
layout(std430, binding = 2) buffer Dx { float dx[]; };
layout(push_constant) uniform Params { int total, accumulate; float lo, hi; } p;

void main() {
  int i = linear_index();
  if (i >= p.total) return;
  float g = (y[i] > p.lo && y[i] < p.hi) ? dy[i] : 0.0;
  dx[i] = p.accumulate != 0 ? dx[i] + g : g;
}
