#version 450
#extension GL_GOOGLE_include_directive : require
// Argmax along one axis of a tensor seen as [outer][axis][inner]; writes int32 indices, one per
// (outer, inner). Ties go to the first index, or to the last with select_last != 0 (ONNX attribute).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
#include "linear_index.glsl"
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) writeonly buffer Output { int y[]; };
layout(push_constant) uniform Params { int outer, axis, inner, select_last; } p;

void main() {
  int i = linear_index();
  if (i >= p.outer * p.inner) return;
  int o = i / p.inner;
  int r = i - o * p.inner;
  int b = o * p.axis * p.inner + r;
  float m = x[b];
  int best = 0;
  for (int k = 1; k < p.axis; ++k) {
    float v = x[b + k * p.inner];
    if (v > m || (p.select_last != 0 && v == m)) {
      m = v;
      best = k;
    }
  }
  y[i] = best;
}
