#version 450
#extension GL_GOOGLE_include_directive : require
// Elementwise a + b with NumPy broadcasting over up to 6 axes (strides of 0 on broadcast axes), optional
// fused ReLU (the residual connection of a ResNet block). Equal shapes go through add_vec4.comp.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
#include "linear_index.glsl"
layout(std430, binding = 0) readonly buffer A { float a[]; };
layout(std430, binding = 1) readonly buffer B { float b[]; };
layout(std430, binding = 2) writeonly buffer Output { float y[]; };
layout(push_constant) uniform Params {
  int total, rank, relu;
  int dims[6];
  int astride[6];
  int bstride[6];
} p;

void main() {
  int i = linear_index();
  if (i >= p.total) return;
  int rem = i, ia = 0, ib = 0;
  for (int d = p.rank - 1; d >= 0; --d) {
    int c = rem % p.dims[d];
    rem /= p.dims[d];
    ia += c * p.astride[d];
    ib += c * p.bstride[d];
  }
  float r = a[ia] + b[ib];
  y[i] = p.relu != 0 ? max(r, 0.0) : r;
}
