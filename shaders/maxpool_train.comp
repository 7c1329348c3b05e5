#version 450
// 2-D max pooling for training: as maxpool.comp, and also stores the winning input cell (iy * W + ix within
// the plane, -1 for an all-padding window) for maxpool_grad.comp. The first maximum in window order wins.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) writeonly buffer Output { float y[]; };
layout(std430, binding = 2) writeonly buffer Index { int idx[]; };
layout(push_constant) uniform Params {
  int NC, H, W, OH, OW;
  int kh, kw, sh, sw, ph, pw, dh, dw;
} p;

void main() {
  int ox = int(gl_GlobalInvocationID.x), oy = int(gl_GlobalInvocationID.y), nc = int(gl_GlobalInvocationID.z);
  if (ox >= p.OW || oy >= p.OH || nc >= p.NC) return;
  int i = (nc * p.OH + oy) * p.OW + ox;
  int base = nc * p.H * p.W;
  float m = 0.0;
  int best = -1;
  for (int ky = 0; ky < p.kh; ++ky) {
    int iy = oy * p.sh - p.ph + ky * p.dh;
    if (iy < 0 || iy >= p.H) continue;
    for (int kx = 0; kx < p.kw; ++kx) {
      int ix = ox * p.sw - p.pw + kx * p.dw;
      if (ix < 0 || ix >= p.W) continue;
      float v = x[base + iy * p.W + ix];
      if (best < 0 || v > m) {
        m = v;
        best = iy * p.W + ix;
      }
    }
  }
  y[i] = m;
  idx[i] = best;
}
