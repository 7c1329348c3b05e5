#version 450
#extension GL_GOOGLE_include_directive : require
// y (+)= alpha * x, elementwise: gradient accumulation where a tensor feeds several layers, and the
// identity backward of Add (a copy when accumulate is 0).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
#include "vec4_elementwise.glsl"
layout(std430, binding = 0) readonly buffer Input { vec4 x[]; };
layout(std430, binding = 1) buffer Output { vec4 y[]; };
layout(push_constant) uniform Params { int total, accumulate; float alpha; } p;

void main() {
  int i = vec4_index(p.total);
  if (i < 0) return;
  vec4 g = p.alpha * x[i];
  y[i] = p.accumulate != 0 ? y[i] + g : g;
}
