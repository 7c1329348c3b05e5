#version 450
// Depthwise 2-D convolution (ONNX Conv with groups == input channels == output channels): stride, dilation,
// asymmetric padding, optional bias, optional fused ReLU / ReLU6. conv2d.comp computes OCB output channels
// per invocation, so with one channel per group it would spend 3 of every 4 multiply-adds on zero weights;
// here each invocation computes PXB neighbouring output pixels of one row of one channel, with that channel's
// KH x KW weights in registers. Per kernel row it loads the input row segment the PXB outputs read once
// (SEG values) and takes every tap from registers: for 3x3, stride 1 and PXB 8 that is 10 loads instead of
// 24; segments wholly inside the row skip the per-value bounds test. Weights are OIHW (C x 1 x KH x KW), as
// Conv2d packs them with one channel per block.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(constant_id = 3) const int PXB = 8;  // output pixels per invocation (along x)
layout(constant_id = 4) const int KH = 3;
layout(constant_id = 5) const int KW = 3;
layout(constant_id = 6) const int RELU = 0;  // 0 none, 1 ReLU, 2 ReLU6
layout(constant_id = 7) const int SW = 1;    // stride along x
layout(constant_id = 8) const int DW = 1;    // dilation along x
const int SEG = (PXB - 1) * SW + (KW - 1) * DW + 1;

layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) readonly buffer Weight { float w[]; };
layout(std430, binding = 2) readonly buffer Bias { float bias[]; };
layout(std430, binding = 3) writeonly buffer Output { float y[]; };

layout(push_constant) uniform Params {
  int N, C, H, W;      // input
  int K, OH, OW;       // output channels (= C) and size
  int sh, sw, ph, pw;  // stride, top/left padding (sw is SW)
  int dh, dw;          // dilation (dw is DW)
  int groups, has_bias;
} p;

void main() {
  // Dispatched (pixel blocks, C, N) with a workgroup of LX x LY invocations sized to the map (LX covers the
  // pixel blocks of small maps, LY channels), so MobileNet's 20x15 maps fill whole workgroups; one integer
  // division per invocation (a scalar division per lane on a CPU device).
  int xblocks = (p.OW + PXB - 1) / PXB;
  int pix = int(gl_GlobalInvocationID.x);
  int oy = pix / xblocks;
  int ox0 = (pix - oy * xblocks) * PXB;
  int c = int(gl_GlobalInvocationID.y);
  int n = int(gl_GlobalInvocationID.z);
  if (oy >= p.OH || c >= p.C || n >= p.N) return;

  float wk[KH * KW];
  for (int i = 0; i < KH * KW; ++i) wk[i] = w[c * KH * KW + i];
  float acc[PXB];
  for (int i = 0; i < PXB; ++i) acc[i] = 0.0;

  int ix0 = ox0 * SW - p.pw;
  int iy0 = oy * p.sh - p.ph;
  int xc = (n * p.C + c) * p.H * p.W;
  bool inside = ix0 >= 0 && ix0 + SEG <= p.W;
  float seg[SEG];
  for (int ky = 0; ky < KH; ++ky) {
    int iy = iy0 + ky * p.dh;
    if (iy < 0 || iy >= p.H) continue;
    int xr = xc + iy * p.W + ix0;
    if (inside) {
      for (int s = 0; s < SEG; ++s) seg[s] = x[xr + s];
    } else {
      for (int s = 0; s < SEG; ++s) seg[s] = (ix0 + s >= 0 && ix0 + s < p.W) ? x[xr + s] : 0.0;
    }
    for (int kx = 0; kx < KW; ++kx) {
      float wv = wk[ky * KW + kx];
      for (int i = 0; i < PXB; ++i) acc[i] += seg[i * SW + kx * DW] * wv;
    }
  }
  float b = p.has_bias != 0 ? bias[c] : 0.0;
  int ybase = ((n * p.C + c) * p.OH + oy) * p.OW;
  for (int i = 0; i < PXB; ++i) {
    int ox = ox0 + i;
    if (ox >= p.OW) continue;
    float r = acc[i] + b;
    if (RELU == 1) r = max(r, 0.0);
    if (RELU == 2) r = clamp(r, 0.0, 6.0);
    y[ybase + ox] = r;
  }
}
