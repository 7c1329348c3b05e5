#version 450
// Convolution backward, input gradient: dx[n,c,iy,ix] = sum over the group's output channels k and taps (ky,kx)
// with iy = oy*sh - ph + ky*dh (likewise x) of dy[n,k,oy,ox] * w[k,c,ky,kx]. Each input cell gathers the output
// cells that read it, so no two invocations write the same cell (no atomics). Dispatched (ix, iy, n*c).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Dy { float dy[]; };
layout(std430, binding = 1) readonly buffer Weight { float w[]; };
layout(std430, binding = 2) buffer Dx { float dx[]; };
layout(push_constant) uniform Params {
  int N, C, H, W, K, OH, OW, kh, kw, sh, sw, ph, pw, dh, dw, groups, accumulate;
} p;

void main() {
  int ix = int(gl_GlobalInvocationID.x), iy = int(gl_GlobalInvocationID.y), nc = int(gl_GlobalInvocationID.z);
  if (ix >= p.W || iy >= p.H || nc >= p.N * p.C) return;
  int n = nc / p.C, c = nc - n * p.C;
  int Cg = p.C / p.groups, Kg = p.K / p.groups, g = c / Cg, cl = c - g * Cg;
  float acc = 0.0;
  for (int ky = 0; ky < p.kh; ++ky) {
    int ty = iy + p.ph - ky * p.dh;  // = oy * sh
    if (ty < 0) break;               // ty only decreases with ky
    int oy = ty / p.sh;
    if (oy * p.sh != ty || oy >= p.OH) continue;
    for (int kx = 0; kx < p.kw; ++kx) {
      int tx = ix + p.pw - kx * p.dw;
      if (tx < 0) break;
      int ox = tx / p.sw;
      if (ox * p.sw != tx || ox >= p.OW) continue;
      for (int kl = 0; kl < Kg; ++kl) {
        int k = g * Kg + kl;
        acc += dy[((n * p.K + k) * p.OH + oy) * p.OW + ox] * w[((k * Cg + cl) * p.kh + ky) * p.kw + kx];
      }
    }
  }
  int i = (nc * p.H + iy) * p.W + ix;
  dx[i] = p.accumulate != 0 ? dx[i] + acc : acc;
}
