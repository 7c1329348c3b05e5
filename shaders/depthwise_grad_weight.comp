#version 450
// Depthwise convolution backward, weight gradient (groups == input == output channels): dw[c,ky,kx] (+)= sum
// over n, oy, ox of dy[n,c,oy,ox] * x[n,c,oy*sh - ph + ky*dh, ox*SW - pw + kx*DW]. conv2d_grad_weight.comp
// gives each weight one invocation and, with one input channel per group, leaves 55 of its 64 lanes idle;
// here one workgroup sums one channel's KH x KW weights: each invocation walks blocks of PB output pixels of
// one row (strided over the workgroup), loads the input row segment they read once per kernel row, and
// keeps the KH x KW partial sums in registers; a tree in shared memory then adds the workgroup's partials
// in a fixed order (deterministic). Dispatched (1, C, 1) with LOCAL invocations per workgroup.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(constant_id = 3) const int KH = 3;
layout(constant_id = 4) const int KW = 3;
layout(constant_id = 5) const int SW = 1;  // stride along x
layout(constant_id = 6) const int DW = 1;  // dilation along x
const int PB = 4;
const int SEG = (PB - 1) * SW + (KW - 1) * DW + 1;
// The workgroup size (local_size_x, a power of two for the tree, at least KH x KW): 64, or 16-32 for small
// maps, where a channel has few blocks and the tree would be most of the work.
layout(constant_id = 7) const int LOCAL = 64;

layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) readonly buffer Dy { float dy[]; };
layout(std430, binding = 2) buffer Dw { float dw[]; };
layout(push_constant) uniform Params {
  int N, C, H, W, K, OH, OW, kh, kw, sh, sw, ph, pw, dh, dw, groups, accumulate;
} p;

shared float partial[KH * KW * LOCAL];

void main() {
  int c = int(gl_WorkGroupID.y);
  int lid = int(gl_LocalInvocationID.x);
  if (c >= p.C) return;  // uniform across the workgroup: no barrier is skipped by part of it
  float acc[KH * KW];
  for (int t = 0; t < KH * KW; ++t) acc[t] = 0.0;
  int xblocks = (p.OW + PB - 1) / PB;
  int blocks = p.N * p.OH * xblocks;
  // Block b = (n * OH + oy) * xblocks + xb, stepped by LOCAL with carries rather than divided out each time
  // (a division by a push constant is a scalar division per lane on a CPU device).
  int row_step = LOCAL / xblocks, xb_step = LOCAL - row_step * xblocks;
  int xb = lid % xblocks, oy = lid / xblocks, n = 0;
  while (oy >= p.OH) oy -= p.OH, ++n;
  for (int b = lid; b < blocks; b += LOCAL) {
    int ox0 = xb * PB;
    int ybase = ((n * p.C + c) * p.OH + oy) * p.OW + ox0;
    float g[PB];
    for (int i = 0; i < PB; ++i) g[i] = ox0 + i < p.OW ? dy[ybase + i] : 0.0;
    int ix0 = ox0 * SW - p.pw;
    bool inside = ix0 >= 0 && ix0 + SEG <= p.W;
    int xc = (n * p.C + c) * p.H * p.W;
    for (int ky = 0; ky < KH; ++ky) {
      int iy = oy * p.sh - p.ph + ky * p.dh;
      if (iy < 0 || iy >= p.H) continue;
      int xr = xc + iy * p.W + ix0;
      float seg[SEG];
      if (inside) {
        for (int s = 0; s < SEG; ++s) seg[s] = x[xr + s];
      } else {
        for (int s = 0; s < SEG; ++s) seg[s] = (ix0 + s >= 0 && ix0 + s < p.W) ? x[xr + s] : 0.0;
      }
      for (int kx = 0; kx < KW; ++kx) {
        float sum = 0.0;
        for (int i = 0; i < PB; ++i) sum += g[i] * seg[i * SW + kx * DW];
        acc[ky * KW + kx] += sum;
      }
    }
    xb += xb_step, oy += row_step;
    if (xb >= xblocks) xb -= xblocks, ++oy;
    while (oy >= p.OH) oy -= p.OH, ++n;
  }
  for (int t = 0; t < KH * KW; ++t) partial[t * LOCAL + lid] = acc[t];
  barrier();
  for (int s = LOCAL / 2; s > 0; s /= 2) {
    if (lid < s)
      for (int t = 0; t < KH * KW; ++t) partial[t * LOCAL + lid] += partial[t * LOCAL + lid + s];
    barrier();
  }
  if (lid < KH * KW) {
    int i = c * KH * KW + lid;
    float v = partial[lid * LOCAL];
    dw[i] = p.accumulate != 0 ? dw[i] + v : v;
  }
}
