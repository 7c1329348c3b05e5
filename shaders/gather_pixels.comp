#version 450
// out[0, c, 0, j] = x[n, c, p] for the flat pixel index idx[j] = n * P + p of an N x C x P tensor; 0 where
// idx[j] < 0. The U/V heads in training run on these columns only (shaders/select_pixels.comp).
#extension GL_GOOGLE_include_directive : require
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
#include "linear_index.glsl"
layout(std430, binding = 0) readonly buffer X { float x[]; };
layout(std430, binding = 1) readonly buffer Index { int idx[]; };
layout(std430, binding = 2) writeonly buffer Out { float y[]; };
layout(push_constant) uniform Params { int C, P, M; } p;

void main() {
  int i = linear_index();
  if (i >= p.C * p.M) return;
  int c = i / p.M, j = i - c * p.M;
  int src = idx[j];
  float v = 0.0;
  if (src >= 0) {
    int n = src / p.P, px = src - n * p.P;
    v = x[(n * p.C + c) * p.P + px];
  }
  y[i] = v;
}
