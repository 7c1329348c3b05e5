#version 450
#extension GL_GOOGLE_include_directive : require
// Batch normalization, inference: y = (x - mean) / sqrt(var + eps) * scale + bias, per channel of NCHW.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
#include "linear_index.glsl"
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) readonly buffer Scale { float scale[]; };
layout(std430, binding = 2) readonly buffer BiasB { float bias[]; };
layout(std430, binding = 3) readonly buffer Mean { float mean[]; };
layout(std430, binding = 4) readonly buffer Var { float var_[]; };
layout(std430, binding = 5) writeonly buffer Output { float y[]; };
layout(push_constant) uniform Params { int total, C, HW; float eps; } p;

void main() {
  int i = linear_index();
  if (i >= p.total) return;
  int c = (i / p.HW) % p.C;
  float inv = inversesqrt(var_[c] + p.eps);
  y[i] = (x[i] - mean[c]) * inv * scale[c] + bias[c];
}
