#version 450
#extension GL_GOOGLE_include_directive : require
// ReLU, elementwise; input and output may be the same buffer.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
#include "vec4_elementwise.glsl"
layout(std430, binding = 0) readonly buffer Input { vec4 x[]; };
layout(std430, binding = 1) writeonly buffer Output { vec4 y[]; };
layout(push_constant) uniform Params { int total; } p;

void main() {
  int i = vec4_index(p.total);
  if (i < 0) return;
  y[i] = max(x[i], vec4(0.0));
}
