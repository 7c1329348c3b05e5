#version 450
#extension GL_GOOGLE_include_directive : require
// Global average pooling: one invocation per (n, c), mean over H x W.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
#include "linear_index.glsl"
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) writeonly buffer Output { float y[]; };
layout(push_constant) uniform Params { int NC, HW; } p;

void main() {
  int i = linear_index();
  if (i >= p.NC) return;
  float s = 0.0;
  int b = i * p.HW;
  for (int k = 0; k < p.HW; ++k) s += x[b + k];
  y[i] = s / float(p.HW);
}
