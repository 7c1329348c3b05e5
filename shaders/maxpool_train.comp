#version 450
// 2-D max pooling for training: as maxpool.comp, and also stores the winning input cell (iy * W + ix within
// the plane, -1 for an all-padding window) for maxpool_scatter.comp. The first maximum in window order wins.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
// The window (kernel, stride, top/left pads, dilation): specialization constants, so that loops unroll and
// divisions by the stride fold (by a push constant they are scalar divisions per lane on lavapipe).
layout(constant_id = 3) const int KH = 3;
layout(constant_id = 4) const int KW = 3;
layout(constant_id = 5) const int SH = 2;
layout(constant_id = 6) const int SW = 2;
layout(constant_id = 7) const int PH = 1;
layout(constant_id = 8) const int PW = 1;
layout(constant_id = 9) const int DH = 1;
layout(constant_id = 10) const int DW = 1;
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) writeonly buffer Output { float y[]; };
layout(std430, binding = 2) writeonly buffer Index { int idx[]; };
layout(push_constant) uniform Params { int NC, H, W, OH, OW; } p;

void main() {
  int ox = int(gl_GlobalInvocationID.x), oy = int(gl_GlobalInvocationID.y), nc = int(gl_GlobalInvocationID.z);
  if (ox >= p.OW || oy >= p.OH || nc >= p.NC) return;
  int i = (nc * p.OH + oy) * p.OW + ox;
  int base = nc * p.H * p.W;
  float m = 0.0;
  int best = -1;
  for (int ky = 0; ky < KH; ++ky) {
    int iy = oy * SH - PH + ky * DH;
    if (iy < 0 || iy >= p.H) continue;
    for (int kx = 0; kx < KW; ++kx) {
      int ix = ox * SW - PW + kx * DW;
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
