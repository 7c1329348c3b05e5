#version 450
#extension GL_GOOGLE_include_directive : require
// Softmax along one axis of a tensor seen as [outer][axis][inner]; one invocation per (outer, inner).
// Subtracts the maximum first so that large logits do not overflow.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
#include "linear_index.glsl"
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) writeonly buffer Output { float y[]; };
layout(push_constant) uniform Params { int outer, axis, inner; } p;

void main() {
  int i = linear_index();
  if (i >= p.outer * p.inner) return;
  int o = i / p.inner;
  int r = i - o * p.inner;
  int b = o * p.axis * p.inner + r;
  float m = x[b];
  for (int k = 1; k < p.axis; ++k) m = max(m, x[b + k * p.inner]);
  float s = 0.0;
  for (int k = 0; k < p.axis; ++k) s += exp(x[b + k * p.inner] - m);
  float inv = 1.0 / s;
  for (int k = 0; k < p.axis; ++k) y[b + k * p.inner] = exp(x[b + k * p.inner] - m) * inv;
}
