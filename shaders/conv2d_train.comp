#version 450
// Convolution forward for training (ONNX Conv semantics, groups, no fused activation). Unlike conv2d.comp the
// weights are read from a plain OIHW tensor: the optimizer updates them in place every step, so they cannot be
// packed once at construction. One output pixel of one (n, k) plane per invocation, dispatched (x, y, n*k).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) readonly buffer Weight { float w[]; };
layout(std430, binding = 2) readonly buffer Bias { float bias[]; };
layout(std430, binding = 3) writeonly buffer Output { float y[]; };
layout(push_constant) uniform Params {
  int N, C, H, W, K, OH, OW, kh, kw, sh, sw, ph, pw, dh, dw, groups, has_bias;
} p;

void main() {
  int ox = int(gl_GlobalInvocationID.x), oy = int(gl_GlobalInvocationID.y), nk = int(gl_GlobalInvocationID.z);
  if (ox >= p.OW || oy >= p.OH || nk >= p.N * p.K) return;
  int n = nk / p.K, k = nk - n * p.K;  // one division per invocation, not per tap
  int Cg = p.C / p.groups, Kg = p.K / p.groups, g = k / Kg;
  float acc = p.has_bias != 0 ? bias[k] : 0.0;
  for (int c = 0; c < Cg; ++c) {
    int xc = (n * p.C + g * Cg + c) * p.H * p.W;
    int wc = (k * Cg + c) * p.kh * p.kw;
    for (int ky = 0; ky < p.kh; ++ky) {
      int iy = oy * p.sh - p.ph + ky * p.dh;
      if (iy < 0 || iy >= p.H) continue;
      for (int kx = 0; kx < p.kw; ++kx) {
        int ix = ox * p.sw - p.pw + kx * p.dw;
        if (ix < 0 || ix >= p.W) continue;
        acc += x[xc + iy * p.W + ix] * w[wc + ky * p.kw + kx];
      }
    }
  }
  y[(nk * p.OH + oy) * p.OW + ox] = acc;
}
