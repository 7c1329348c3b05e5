#version 450
#extension GL_GOOGLE_include_directive : require
// y (+)= alpha * x, elementwise: gradient accumulation where a tensor feeds several layers, and the
// identity backward of Add (a copy when accumulate is 0).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
#include "linear_index.glsl"
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) buffer Output { float y[]; };
layout(push_constant) uniform Params { int total, accumulate; float alpha; } p;

void main() {
  int i = linear_index();
  if (i >= p.total) return;
  float g = p.alpha * x[i];
  y[i] = p.accumulate != 0 ? y[i] + g : g;
}
