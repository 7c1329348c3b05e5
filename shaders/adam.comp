#version 450
#extension GL_GOOGLE_include_directive : require
// Adam update of one parameter tensor, as torch.optim.Adam (weight decay as L2: added to the gradient):
//   g = grad + wd * param;  m = b1 m + (1 - b1) g;  v = b2 v + (1 - b2) g^2;
//   param -= (lr / (1 - b1^t)) * m / (sqrt(v) / sqrt(1 - b2^t) + eps).
// The step-dependent factors live in a small buffer the host rewrites before each submit, so a training
// step can be recorded once and submitted every step.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
#include "linear_index.glsl"
layout(std430, binding = 0) buffer Param { float w[]; };
layout(std430, binding = 1) readonly buffer Grad { float grad[]; };
layout(std430, binding = 2) buffer M1 { float m1[]; };
layout(std430, binding = 3) buffer M2 { float m2[]; };
layout(std430, binding = 4) readonly buffer Step { float step[]; };  // [0] lr / (1 - b1^t), [1] 1 / sqrt(1 - b2^t)
// lr_scale: this tensor's learning rate as a multiple of the optimizer's (1 for all but a few layers).
layout(push_constant) uniform Params { int total; float beta1, beta2, eps, weight_decay, lr_scale; } p;

void main() {
  int i = linear_index();
  if (i >= p.total) return;
  float g = grad[i] + p.weight_decay * w[i];
  float m = p.beta1 * m1[i] + (1.0 - p.beta1) * g;
  float v = p.beta2 * m2[i] + (1.0 - p.beta2) * g * g;
  m1[i] = m;
  m2[i] = v;
  w[i] -= p.lr_scale * step[0] * m / (sqrt(v) * step[1] + p.eps);
}
