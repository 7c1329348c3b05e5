#version 450
// The backward of gather_pixels.comp: dx[n, c, p] += g[0, c, 0, j] for idx[j] = n * P + p >= 0. The indices
// are distinct, so no two invocations touch one element (deterministic without atomics); pixels not
// selected keep dx (zeroed first by the caller when this is the first gradient written there).
#extension GL_GOOGLE_include_directive : require
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
#include "linear_index.glsl"
layout(std430, binding = 0) readonly buffer G { float g[]; };
layout(std430, binding = 1) readonly buffer Index { int idx[]; };
layout(std430, binding = 2) buffer Dx { float dx[]; };
layout(push_constant) uniform Params { int C, P, M; } p;

void main() {
  int i = linear_index();
  if (i >= p.C * p.M) return;
  int c = i / p.M, j = i - c * p.M;
  int src = idx[j];
  if (src < 0) return;
  int n = src / p.P, px = src - n * p.P;
  int k = (n * p.C + c) * p.P + px;
  dx[k] += g[i];
}
