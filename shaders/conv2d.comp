#version 450
// 2-D convolution (ONNX Conv semantics: groups, stride, dilation, asymmetric padding, optional bias), with an
// optional fused ReLU. Register-blocked: each invocation computes PXB neighbouring output pixels of one row for
// OCB output channels, so every input load feeds OCB multiply-adds and every weight load PXB of them (lavapipe
// executes storage-buffer loads lane by lane: arithmetic per load is what sets the speed).
// Weights are pre-packed by Conv2d as [group][oc_block][ic][ky][kx][OCB] so one oc block is OCB/4 vec4 loads.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(constant_id = 3) const int OCB = 16;  // output channels per invocation, multiple of 4
layout(constant_id = 4) const int PXB = 4;   // output pixels per invocation (along x)
layout(constant_id = 5) const int KH = 3;
layout(constant_id = 6) const int KW = 3;
layout(constant_id = 7) const int RELU = 0;  // 0 none, 1 ReLU, 2 ReLU6

layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) readonly buffer Weight { vec4 w[]; };
layout(std430, binding = 2) readonly buffer Bias { float bias[]; };
layout(std430, binding = 3) writeonly buffer Output { float y[]; };

layout(push_constant) uniform Params {
  int N, C, H, W;      // input
  int K, OH, OW;       // output channels and size
  int sh, sw, ph, pw;  // stride, top/left padding
  int dh, dw;          // dilation
  int groups, has_bias;
} p;

const int OCV = OCB / 4;

void main() {
  int xblocks = (p.OW + PXB - 1) / PXB;
  int pix = int(gl_GlobalInvocationID.x);
  int oy = pix / xblocks;
  int ox0 = (pix - oy * xblocks) * PXB;
  int Cg = p.C / p.groups, Kg = p.K / p.groups;
  int ocblocks = (Kg + OCB - 1) / OCB;
  int gb = int(gl_GlobalInvocationID.y);  // group * ocblocks + oc block
  int n = int(gl_GlobalInvocationID.z);
  if (oy >= p.OH || gb >= p.groups * ocblocks || n >= p.N) return;
  int g = gb / ocblocks;
  int ocb = gb - g * ocblocks;

  vec4 acc[PXB][OCV];
  for (int i = 0; i < PXB; ++i)
    for (int j = 0; j < OCV; ++j) acc[i][j] = vec4(0.0);

  int ix0 = ox0 * p.sw - p.pw;
  int iy0 = oy * p.sh - p.ph;
  int xbase = (n * p.C + g * Cg) * p.H * p.W;
  int wbase = gb * Cg * KH * KW * OCV;
  for (int ic = 0; ic < Cg; ++ic) {
    int xc = xbase + ic * p.H * p.W;
    for (int ky = 0; ky < KH; ++ky) {
      int iy = iy0 + ky * p.dh;
      if (iy < 0 || iy >= p.H) continue;
      int xr = xc + iy * p.W;
      for (int kx = 0; kx < KW; ++kx) {
        float v[PXB];
        for (int i = 0; i < PXB; ++i) {
          int ix = ix0 + i * p.sw + kx * p.dw;
          v[i] = (ix >= 0 && ix < p.W) ? x[xr + ix] : 0.0;
        }
        int wi = wbase + ((ic * KH + ky) * KW + kx) * OCV;
        for (int j = 0; j < OCV; ++j) {
          vec4 wv = w[wi + j];
          for (int i = 0; i < PXB; ++i) acc[i][j] += v[i] * wv;
        }
      }
    }
  }

  int k0 = g * Kg + ocb * OCB;
  for (int j = 0; j < OCV; ++j) {
    for (int e = 0; e < 4; ++e) {
      int kl = ocb * OCB + j * 4 + e;  // channel within the group
      if (kl >= Kg) continue;
      int k = k0 + j * 4 + e;
      float b = p.has_bias != 0 ? bias[k] : 0.0;
      int ybase = ((n * p.K + k) * p.OH + oy) * p.OW;
      for (int i = 0; i < PXB; ++i) {
        int ox = ox0 + i;
        if (ox >= p.OW) continue;
        float r = acc[i][j][e] + b;
        if (RELU == 1) r = max(r, 0.0);
        if (RELU == 2) r = clamp(r, 0.0, 6.0);  // ReLU6
        y[ybase + ox] = r;
      }
    }
  }
}
