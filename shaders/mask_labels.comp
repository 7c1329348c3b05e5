#version 450
#extension GL_GOOGLE_include_directive : require
// U/V labels counted only on object pixels: out = labels where mask != 0, else ignore_index (the mask is
// the ground-truth object id per pixel, 0 = background). Elementwise over int32 buffers.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
#include "linear_index.glsl"
layout(std430, binding = 0) readonly buffer Labels { int label[]; };
layout(std430, binding = 1) readonly buffer Mask { int mask[]; };
layout(std430, binding = 2) writeonly buffer Out { int out_label[]; };
layout(push_constant) uniform Params { int total, ignore_index; } p;

void main() {
  int i = linear_index();
  if (i >= p.total) return;
  out_label[i] = mask[i] != 0 ? label[i] : p.ignore_index;
}
