#version 450
// Convolution backward, input gradient: dx[n,c,iy,ix] = sum over the group's output channels k and taps (ky,kx)
// with iy = oy*sh - ph + ky*dh (likewise x) of dy[n,k,oy,ox] * w[k,c,ky,kx]. Each input cell gathers the output
// cells that read it, so no two invocations write the same cell (no atomics). The strided layers' path (the
// stride-1 ones go through the packed fast convolution).
// Register blocking, because lavapipe executes each buffer load lane by lane: an invocation computes CB
// channels of one group at PB pixels ix0 + sw*q of one row. Those pixels share one stride phase, so they
// read the same taps, and each (tap, k) costs CB weight loads and PB dy loads for CB*PB multiply-adds (the
// unblocked shader did two loads per multiply-add and was 11% of a 160x128 training step).
// Dispatched (sw * ceil(W / (sw*PB)), H, N * groups * ceil(Cg / CB)).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Dy { float dy[]; };
layout(std430, binding = 1) readonly buffer Weight { float w[]; };
layout(std430, binding = 2) buffer Dx { float dx[]; };
layout(push_constant) uniform Params {
  int N, C, H, W, K, OH, OW, kh, kw, sh, sw, ph, pw, dh, dw, groups, accumulate;
} p;

const int CB = 4, PB = 4;

void main() {
  int gx = int(gl_GlobalInvocationID.x), iy = int(gl_GlobalInvocationID.y), z = int(gl_GlobalInvocationID.z);
  int Cg = p.C / p.groups, Kg = p.K / p.groups, nb = (Cg + CB - 1) / CB;
  int phase = gx % p.sw, ix0 = (gx / p.sw) * p.sw * PB + phase;
  if (ix0 >= p.W || iy >= p.H || z >= p.N * p.groups * nb) return;
  int n = z / (p.groups * nb), rest = z - n * p.groups * nb, g = rest / nb, cl0 = (rest - g * nb) * CB;
  float acc[CB][PB];
  for (int j = 0; j < CB; ++j)
    for (int q = 0; q < PB; ++q) acc[j][q] = 0.0;
  for (int ky = 0; ky < p.kh; ++ky) {
    int ty = iy + p.ph - ky * p.dh;  // = oy * sh
    if (ty < 0) break;               // ty only decreases with ky
    int oy = ty / p.sh;
    if (oy * p.sh != ty || oy >= p.OH) continue;
    for (int kx = 0; kx < p.kw; ++kx) {
      int tx0 = ix0 + p.pw - kx * p.dw;  // = ox * sw for pixel q = 0; + sw per q
      // tx0 >= -(kw - 1) dw; GLSL's % is undefined for negative operands, so shift by a multiple of sw.
      if ((tx0 + p.sw * (p.kw * p.dw + 1)) % p.sw != 0) continue;
      int ox0 = tx0 / p.sw;  // exact
      bool valid[PB];
      for (int q = 0; q < PB; ++q) {
        int ox = ox0 + q;
        valid[q] = ox >= 0 && ox < p.OW && ix0 + p.sw * q < p.W;
      }
      for (int kl = 0; kl < Kg; ++kl) {
        int k = g * Kg + kl;
        float wv[CB];
        for (int j = 0; j < CB; ++j)
          wv[j] = cl0 + j < Cg ? w[((k * Cg + cl0 + j) * p.kh + ky) * p.kw + kx] : 0.0;
        int row = ((n * p.K + k) * p.OH + oy) * p.OW;
        for (int q = 0; q < PB; ++q) {
          if (!valid[q]) continue;
          float d = dy[row + ox0 + q];
          for (int j = 0; j < CB; ++j) acc[j][q] += d * wv[j];
        }
      }
    }
  }
  for (int j = 0; j < CB; ++j) {
    if (cl0 + j >= Cg) break;
    for (int q = 0; q < PB; ++q) {
      int ix = ix0 + p.sw * q;
      if (ix >= p.W) break;
      int i = ((n * p.C + g * Cg + cl0 + j) * p.H + iy) * p.W + ix;
      dx[i] = p.accumulate != 0 ? dx[i] + acc[j][q] : acc[j][q];
    }
  }
}
