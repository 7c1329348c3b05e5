#version 450
// Depthwise convolution backward, input gradient (groups == input == output channels): dx[n,c,iy,ix] (+)= sum
// over the taps (ky, kx) with iy = oy*sh - ph + ky*dh (likewise x) of dy[n,c,oy,ox] * w[c,ky,kx]. Each input
// cell gathers the output cells that read it (no atomics). conv2d_grad_input.comp blocks 4 channels of a
// group, and a depthwise group has one: here an invocation computes PB neighbouring input pixels of one row
// of one channel with that channel's weights in registers. Dispatched (ceil(W / PB) * H, C, N).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(constant_id = 3) const int KH = 3;
layout(constant_id = 4) const int KW = 3;
// Strides and dilations as constants: the divisions by the stride below are then shifts or nothing, where a
// division by a push constant costs a scalar integer division per lane on a CPU device.
layout(constant_id = 5) const int SH = 1;
layout(constant_id = 6) const int SW = 1;
layout(constant_id = 7) const int DH = 1;
layout(constant_id = 8) const int DW = 1;
layout(std430, binding = 0) readonly buffer Dy { float dy[]; };
layout(std430, binding = 1) readonly buffer Weight { float w[]; };
layout(std430, binding = 2) buffer Dx { float dx[]; };
layout(push_constant) uniform Params {
  int N, C, H, W, K, OH, OW, kh, kw, sh, sw, ph, pw, dh, dw, groups, accumulate;
} p;

const int PB = 4;

void main() {
  int xblocks = (p.W + PB - 1) / PB;
  int pix = int(gl_GlobalInvocationID.x);  // workgroups sized to the map, as depthwise_conv.comp
  int iy = pix / xblocks, ix0 = (pix - iy * xblocks) * PB;
  int c = int(gl_GlobalInvocationID.y), n = int(gl_GlobalInvocationID.z);
  if (iy >= p.H || c >= p.C || n >= p.N) return;
  float wk[KH * KW];
  for (int i = 0; i < KH * KW; ++i) wk[i] = w[c * KH * KW + i];
  float acc[PB];
  for (int q = 0; q < PB; ++q) acc[q] = 0.0;
  int ybase = (n * p.C + c) * p.OH * p.OW;
  for (int ky = 0; ky < KH; ++ky) {
    int ty = iy + p.ph - ky * DH;  // = oy * sh
    if (ty < 0) break;             // ty only decreases with ky
    int oy = ty / SH;
    if (oy * SH != ty || oy >= p.OH) continue;
    for (int kx = 0; kx < KW; ++kx) {
      float wv = wk[ky * KW + kx];
      for (int q = 0; q < PB; ++q) {
        int tx = ix0 + q + p.pw - kx * DW;  // = ox * sw
        int ox = tx >= 0 ? tx / SW : -1;
        if (ox >= 0 && ox * SW == tx && ox < p.OW) acc[q] += wv * dy[ybase + oy * p.OW + ox];
      }
    }
  }
  int xrow = ((n * p.C + c) * p.H + iy) * p.W;
  for (int q = 0; q < PB; ++q) {
    int ix = ix0 + q;
    if (ix >= p.W) continue;
    dx[xrow + ix] = p.accumulate != 0 ? dx[xrow + ix] + acc[q] : acc[q];
  }
}
