#version 450
// Max pooling backward: dx[iy,ix] (+)= sum of dy over the output cells whose stored winner is (iy,ix).
// Gathered per input cell over the output rows/columns whose window can reach it (oy*sh - ph <= iy <=
// oy*sh - ph + (kh-1)*dh), so overlapping windows need no atomics. Dispatched (ix, iy, n*c).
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
layout(std430, binding = 0) readonly buffer Dy { float dy[]; };
layout(std430, binding = 1) readonly buffer Index { int idx[]; };
layout(std430, binding = 2) buffer Dx { float dx[]; };
layout(push_constant) uniform Params { int NC, H, W, OH, OW, accumulate; } p;

// Smallest o >= 0 with o * s >= t.
int ceil_div_pos(int t, int s) { return t <= 0 ? 0 : (t + s - 1) / s; }

void main() {
  int ix = int(gl_GlobalInvocationID.x), iy = int(gl_GlobalInvocationID.y), nc = int(gl_GlobalInvocationID.z);
  if (ix >= p.W || iy >= p.H || nc >= p.NC) return;
  int me = iy * p.W + ix;
  int oy0 = ceil_div_pos(iy + PH - (KH - 1) * DH, SH), oy1 = min(p.OH - 1, (iy + PH) / SH);
  int ox0 = ceil_div_pos(ix + PW - (KW - 1) * DW, SW), ox1 = min(p.OW - 1, (ix + PW) / SW);
  float acc = 0.0;
  for (int oy = oy0; oy <= oy1; ++oy)
    for (int ox = ox0; ox <= ox1; ++ox) {
      int o = (nc * p.OH + oy) * p.OW + ox;
      if (idx[o] == me) acc += dy[o];
    }
  int i = nc * p.H * p.W + me;
  dx[i] = p.accumulate != 0 ? dx[i] + acc : acc;
}
