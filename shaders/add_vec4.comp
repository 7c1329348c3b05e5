#version 450
#extension GL_GOOGLE_include_directive : require
// Add of two tensors of one shape, with optional fused ReLU, over vec4s (shaders/vec4_elementwise.glsl);
// broadcasting adds go through add.comp.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
#include "vec4_elementwise.glsl"
layout(std430, binding = 0) readonly buffer A { vec4 a[]; };
layout(std430, binding = 1) readonly buffer B { vec4 b[]; };
layout(std430, binding = 2) writeonly buffer Output { vec4 y[]; };
layout(push_constant) uniform Params { int total, relu; } p;

void main() {
  int i = vec4_index(p.total);
  if (i < 0) return;
  vec4 r = a[i] + b[i];
  y[i] = p.relu != 0 ? max(r, vec4(0.0)) : r;
}
