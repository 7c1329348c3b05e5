#version 450
// Softmax cross-entropy over channels, per pixel (ONNX SoftmaxCrossEntropyLoss on [N, C, d...] seen as
// [N, C, P]): l = -w[y] * log_softmax(z)[y], counted weight w[y] (1 without class weights), both 0 where
// y == ignore_index or y is outside [0, C). Optionally writes the log-probabilities. With sigma > 0 the
// target is the smoothed label of soft_target.glsl: l = -w[y] * sum_c q(c) log_softmax(z)[c]. Dispatched (p, n).
#extension GL_GOOGLE_include_directive : require
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Logits { float z[]; };
layout(std430, binding = 1) readonly buffer Labels { int label[]; };
layout(std430, binding = 2) readonly buffer Weights { float cw[]; };
layout(std430, binding = 3) writeonly buffer Loss { float loss[]; };     // [N * P]: w[y] * l
layout(std430, binding = 4) writeonly buffer Wsum { float wpix[]; };     // [N * P]: w[y] or 0
layout(std430, binding = 5) writeonly buffer LogProb { float logp[]; };  // [N, C, P], when write_log_prob
layout(push_constant) uniform Params { int N, C, P, ignore_index, has_weights, write_log_prob, circular; float sigma; } p;
#include "soft_target.glsl"

void main() {
  int px = int(gl_GlobalInvocationID.x), n = int(gl_GlobalInvocationID.y);
  if (px >= p.P || n >= p.N) return;
  int base = n * p.C * p.P + px;
  int y = label[n * p.P + px];
  bool counted = y != p.ignore_index && y >= 0 && y < p.C;
  // Pixels that do not count need no softmax (in training most U/V pixels are background): skipping it
  // cut this shader's time in a 160x128 training step to a third.
  if (!counted && p.write_log_prob == 0) {
    loss[n * p.P + px] = 0.0;
    wpix[n * p.P + px] = 0.0;
    return;
  }
  float m = z[base];
  for (int c = 1; c < p.C; ++c) m = max(m, z[base + c * p.P]);
  float s = 0.0;
  for (int c = 0; c < p.C; ++c) s += exp(z[base + c * p.P] - m);
  float lse = m + log(s);
  if (p.write_log_prob != 0)
    for (int c = 0; c < p.C; ++c) logp[base + c * p.P] = z[base + c * p.P] - lse;
  float w = counted ? (p.has_weights != 0 ? cw[y] : 1.0) : 0.0;
  float l = 0.0;
  if (counted) {
    int R = min(soft_radius(p.sigma), (p.C - 1) / 2);
    float inv_norm = 1.0 / soft_norm(y, p.C, p.sigma, p.circular);
    for (int d = -R; d <= R; ++d) {
      int c = soft_class(y, d, p.C, p.circular);
      if (c >= 0) l += soft_weight(d, p.sigma) * inv_norm * (lse - z[base + c * p.P]);
    }
  }
  loss[n * p.P + px] = w * l;
  wpix[n * p.P + px] = w;
}
