#version 450
// Convolution backward, weight gradient: dw[k,c,ky,kx] = sum over n, oy, ox of dy[n,k,oy,ox] *
// x[n, g*Cg + c, oy*sh - ph + ky*dh, ox*sw - pw + kx*dw]. One weight per invocation, dispatched
// (ky*kw + kx, c, k); each sums over the whole batch in a fixed order, so the result is deterministic.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) readonly buffer Dy { float dy[]; };
layout(std430, binding = 2) buffer Dw { float dw[]; };
layout(push_constant) uniform Params {
  int N, C, H, W, K, OH, OW, kh, kw, sh, sw, ph, pw, dh, dw, groups, accumulate;
} p;

void main() {
  int tap = int(gl_GlobalInvocationID.x), cl = int(gl_GlobalInvocationID.y), k = int(gl_GlobalInvocationID.z);
  int Cg = p.C / p.groups, Kg = p.K / p.groups;
  if (tap >= p.kh * p.kw || cl >= Cg || k >= p.K) return;
  int ky = tap / p.kw, kx = tap - ky * p.kw;
  int c = (k / Kg) * Cg + cl;
  // Output rows/columns whose tap lands inside the input (the rest read padding).
  float acc = 0.0;
  for (int n = 0; n < p.N; ++n) {
    int xc = (n * p.C + c) * p.H * p.W;
    int yc = (n * p.K + k) * p.OH * p.OW;
    for (int oy = 0; oy < p.OH; ++oy) {
      int iy = oy * p.sh - p.ph + ky * p.dh;
      if (iy < 0 || iy >= p.H) continue;
      for (int ox = 0; ox < p.OW; ++ox) {
        int ix = ox * p.sw - p.pw + kx * p.dw;
        if (ix < 0 || ix >= p.W) continue;
        acc += dy[yc + oy * p.OW + ox] * x[xc + iy * p.W + ix];
      }
    }
  }
  int i = (k * Cg + cl) * p.kh * p.kw + tap;
  dw[i] = p.accumulate != 0 ? dw[i] + acc : acc;
}
