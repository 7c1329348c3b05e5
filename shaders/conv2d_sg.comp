#version 450
// 2-D convolution, the fast variant for devices whose storage-buffer loads are expensive per lane (lavapipe:
// every load is executed lane by lane). Same semantics and weight packing as conv2d.comp, with three savings:
//  - weights: the SG lanes of a subgroup load SG different weights at once and share them with
//    subgroupShuffle, so a tap's OCB weights cost OCB / SG loads instead of OCB;
//  - inputs: each lane computes PXB neighbouring pixels and loads the row segment under all KW taps once;
//  - stride and dilation along x are specialization constants, so the tap loops unroll completely.
// Every lane runs every shuffle (no divergent early exit); out-of-range pixels compute on zeros and skip the
// store.
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_shuffle : require
#extension GL_KHR_shader_subgroup_vote : require
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(constant_id = 3) const int OCB = 16;  // output channels per invocation, a multiple of SG or below it
layout(constant_id = 4) const int PXB = 4;   // output pixels per invocation (along x)
layout(constant_id = 5) const int KH = 3;
layout(constant_id = 6) const int KW = 3;
layout(constant_id = 7) const int RELU = 0;  // 0 none, 1 ReLU, 2 ReLU6
layout(constant_id = 8) const int SW = 1;   // stride along x
layout(constant_id = 9) const int DW = 1;   // dilation along x
layout(constant_id = 10) const int SG = 8;  // subgroup size
layout(constant_id = 11) const int WVEC = 0;  // 1: weights as vec4 (OCB a multiple of 4 * SG)
layout(constant_id = 12) const int XVEC = 0;  // 1: input rows as vec4 (1x1, stride 1, no padding, W % 4 == 0)

layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 0) readonly buffer Input4 { vec4 x4[]; };  // the same buffer, read 4 floats at a time
layout(std430, binding = 1) readonly buffer Weight { float w[]; };
layout(std430, binding = 1) readonly buffer Weight4 { vec4 w4[]; };
layout(std430, binding = 2) readonly buffer Bias { float bias[]; };
layout(std430, binding = 3) writeonly buffer Output { float y[]; };

layout(push_constant) uniform Params {
  int N, C, H, W;
  int K, OH, OW;
  int sh, sw_unused, ph, pw;
  int dh, dw_unused;
  int groups, has_bias;
} p;

const int SEG = (PXB - 1) * SW + (KW - 1) * DW + 1;
// Weights each lane loads per tap; on subgroups wider than OCB (32 or 64 lanes) one, by the first OCB lanes.
const int WPL = OCB / SG > 0 ? OCB / SG : 1;
// vec4 weight loads per lane per tap (WVEC). At least 1 even where WVEC is off: an array of length 0 is
// invalid SPIR-V once the constants are fixed, although the branch that uses it never runs.
const int WV = OCB / (4 * SG) > 0 ? OCB / (4 * SG) : 1;

void main() {
  int xblocks = (p.OW + PXB - 1) / PXB;
  int pix = int(gl_GlobalInvocationID.x);
  int oy = pix / xblocks;
  int ox0 = (pix - oy * xblocks) * PXB;
  bool live = oy < p.OH;
  int oyc = min(oy, p.OH - 1);
  int Cg = p.C / p.groups, Kg = p.K / p.groups;
  int ocblocks = (Kg + OCB - 1) / OCB;
  int gb = int(gl_GlobalInvocationID.y);
  int n = int(gl_GlobalInvocationID.z);
  int g = gb / ocblocks;
  int ocb = gb - g * ocblocks;
  uint lane = gl_SubgroupInvocationID;
  // Whole subgroups past the image leave together (uniform exit keeps the shuffles well defined).
  if (subgroupAll(!live)) return;

  float acc[PXB][OCB];
  for (int i = 0; i < PXB; ++i)
    for (int j = 0; j < OCB; ++j) acc[i][j] = 0.0;

  int ix0 = ox0 * SW - p.pw;
  int iy0 = oyc * p.sh - p.ph;
  int xbase = (n * p.C + g * Cg) * p.H * p.W;
  int wbase = gb * Cg * KH * KW * OCB;
  for (int ic = 0; ic < Cg; ++ic) {
    int xc = xbase + ic * p.H * p.W;
    for (int ky = 0; ky < KH; ++ky) {
      int iy = iy0 + ky * p.dh;
      bool row = iy >= 0 && iy < p.H;
      int xr = xc + clamp(iy, 0, p.H - 1) * p.W;
      float seg[SEG];
      if (XVEC != 0) {
        // Rows and channel planes start 16-byte aligned and ix0 is a multiple of PXB (a multiple of 4).
        for (int s = 0; s < SEG / 4; ++s) {
          int ix = ix0 + 4 * s;
          vec4 v = (row && ix < p.W) ? x4[(xr + min(ix, p.W - 4)) / 4] : vec4(0.0);
          for (int e = 0; e < 4; ++e) seg[4 * s + e] = v[e];
        }
      } else {
        for (int s = 0; s < SEG; ++s) {
          int ix = ix0 + s;
          seg[s] = (row && ix >= 0 && ix < p.W) ? x[xr + clamp(ix, 0, p.W - 1)] : 0.0;
        }
      }
      for (int kx = 0; kx < KW; ++kx) {
        int tap = wbase + ((ic * KH + ky) * KW + kx) * OCB;
        if (WVEC != 0) {
          // Lane l holds channels 4l..4l+3 (+ 4 SG m): one vec4 load per lane covers 4 SG channels.
          vec4 wl[WV];
          for (int m = 0; m < WV; ++m) wl[m] = w4[tap / 4 + m * SG + int(lane)];
          for (int j = 0; j < OCB; ++j) {
            float wj = subgroupShuffle(wl[j / (4 * SG)][j % 4], uint((j / 4) % SG));
            for (int i = 0; i < PXB; ++i) acc[i][j] += seg[i * SW + kx * DW] * wj;
          }
        } else {
          float wl[WPL];
          for (int m = 0; m < WPL; ++m) {
            int o = int(lane) + m * SG;
            wl[m] = o < OCB ? w[tap + o] : 0.0;
          }
          for (int j = 0; j < OCB; ++j) {
            float wj = subgroupShuffle(wl[j / SG], uint(j % SG));
            for (int i = 0; i < PXB; ++i) acc[i][j] += seg[i * SW + kx * DW] * wj;
          }
        }
      }
    }
  }

  if (!live || gb >= p.groups * ocblocks || n >= p.N) return;
  int k0 = g * Kg + ocb * OCB;
  for (int j = 0; j < OCB; ++j) {
    int kl = ocb * OCB + j;
    if (kl >= Kg) break;
    int k = k0 + j;
    float b = p.has_bias != 0 ? bias[k] : 0.0;
    int ybase = ((n * p.K + k) * p.OH + oy) * p.OW;
    for (int i = 0; i < PXB; ++i) {
      int ox = ox0 + i;
      if (ox >= p.OW) continue;
      float r = acc[i][j] + b;
      if (RELU == 1) r = max(r, 0.0);
      if (RELU == 2) r = clamp(r, 0.0, 6.0);  // ReLU6
      y[ybase + ox] = r;
    }
  }
}
