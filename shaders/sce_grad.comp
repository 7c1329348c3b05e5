#version 450
// Gradient of the reduced softmax cross-entropy w.r.t. the logits:
//   dz[c] (+)= grad_scale * factor * w[y] * (softmax(z)[c] - [c == y]),  0 (+0) on pixels that do not count,
// factor from sce_reduce.comp (1 / sum(w) for "mean", else 1); with sigma > 0, [c == y] becomes the smoothed
// target q(c) of soft_target.glsl. Dispatched (p, n).
#extension GL_GOOGLE_include_directive : require
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Logits { float z[]; };
layout(std430, binding = 1) readonly buffer Labels { int label[]; };
layout(std430, binding = 2) readonly buffer Weights { float cw[]; };
layout(std430, binding = 3) readonly buffer Stats { float stats[]; };
layout(std430, binding = 4) buffer Dz { float dz[]; };
layout(push_constant) uniform Params { int N, C, P, ignore_index, has_weights, accumulate; float grad_scale; int circular; float sigma; } p;
#include "soft_target.glsl"

void main() {
  int px = int(gl_GlobalInvocationID.x), n = int(gl_GlobalInvocationID.y);
  if (px >= p.P || n >= p.N) return;
  int base = n * p.C * p.P + px;
  int y = label[n * p.P + px];
  bool counted = y != p.ignore_index && y >= 0 && y < p.C;
  if (!counted) {  // zero gradient: no softmax needed (most U/V pixels in training)
    if (p.accumulate == 0)
      for (int c = 0; c < p.C; ++c) dz[base + c * p.P] = 0.0;
    return;
  }
  float f = p.grad_scale * stats[2] * (p.has_weights != 0 ? cw[y] : 1.0);
  float m = z[base];
  for (int c = 1; c < p.C; ++c) m = max(m, z[base + c * p.P]);
  float s = 0.0;
  for (int c = 0; c < p.C; ++c) s += exp(z[base + c * p.P] - m);
  float inv = 1.0 / s;
  for (int c = 0; c < p.C; ++c) {
    int k = base + c * p.P;
    float g = f * exp(z[k] - m) * inv;
    dz[k] = p.accumulate != 0 ? dz[k] + g : g;
  }
  int R = min(soft_radius(p.sigma), (p.C - 1) / 2);
  float inv_norm = 1.0 / soft_norm(y, p.C, p.sigma, p.circular);
  for (int d = -R; d <= R; ++d) {
    int c = soft_class(y, d, p.C, p.circular);
    if (c >= 0) dz[base + c * p.P] -= f * soft_weight(d, p.sigma) * inv_norm;
  }
}
