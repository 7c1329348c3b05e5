#version 450
// Weight gradient of a one-group convolution, the fast variant for devices with expensive per-lane loads
// (see conv2d_sg.comp): dW[k][j] = sum over n, oy, ox of dy[n][k][oy][ox] * x[n][c][iy][ix] with
// j = (c, ky, kx), iy = oy*sh - pt + ky*dh, ix = ox*sw - pl + kx*dw: a GEMM of dy (K x P) with the implicit
// im2col of x (P x C*KH*KW), never materialised. Lanes own TN neighbouring columns j; the TM rows k of dy
// needed at each pixel are loaded once per subgroup and shared with subgroupShuffle. The pixel loops are
// nested (n, oy, ox) so no lane divides integers inside them.
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_shuffle : require
#extension GL_KHR_shader_subgroup_vote : require
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(constant_id = 3) const int TM = 16;  // output channels per invocation, a multiple of SG or below it
layout(constant_id = 4) const int TN = 4;   // (c, ky, kx) columns per invocation
layout(constant_id = 5) const int SG = 8;
layout(std430, binding = 0) readonly buffer X { float x[]; };
layout(std430, binding = 1) readonly buffer DY { float dy[]; };
layout(std430, binding = 2) buffer DW { float dw[]; };
layout(push_constant) uniform Params {
  int N, C, H, W, K, OH, OW, kh, kw, sh, sw, ph, pw, dh, dw_, groups, accumulate;
} p;

// Rows each lane loads per step; on subgroups wider than TM (32 or 64 lanes) one, and the lanes past TM
// load a clamped row nobody reads.
const int RPL = TM / SG > 0 ? TM / SG : 1;

void main() {
  const int KHW = p.kh * p.kw, J = p.C * KHW;
  int j0 = int(gl_GlobalInvocationID.x) * TN;
  int k0 = int(gl_WorkGroupID.y) * TM;
  bool live = j0 < J;
  if (subgroupAll(!live)) return;
  uint lane = gl_SubgroupInvocationID;
  // Per column: the input plane offset and the tap's offsets (one division each, outside the loops).
  int cbase[TN], offy[TN], offx[TN];
  for (int t = 0; t < TN; ++t) {
    int j = min(j0 + t, J - 1);
    int c = j / KHW, s = j - c * KHW;
    int ky = s / p.kw, kx = s - ky * p.kw;
    cbase[t] = c * p.H * p.W;
    offy[t] = ky * p.dh - p.ph;
    offx[t] = kx * p.dw_ - p.pw;
  }
  int krow[RPL];
  for (int r = 0; r < RPL; ++r) krow[r] = min(k0 + r * SG + int(lane), p.K - 1);
  float acc[TM][TN];
  for (int i = 0; i < TM; ++i)
    for (int t = 0; t < TN; ++t) acc[i][t] = 0.0;
  const int plane = p.OH * p.OW;
  for (int n = 0; n < p.N; ++n) {
    int xn = n * p.C * p.H * p.W;
    int dyn = n * p.K * plane;
    for (int oy = 0; oy < p.OH; ++oy) {
      int iyb = oy * p.sh;
      for (int ox = 0; ox < p.OW; ++ox) {
        int ixb = ox * p.sw;
        float xv[TN];
        for (int t = 0; t < TN; ++t) {
          int iy = iyb + offy[t], ix = ixb + offx[t];
          bool inside = iy >= 0 && iy < p.H && ix >= 0 && ix < p.W;
          xv[t] = inside ? x[xn + cbase[t] + clamp(iy, 0, p.H - 1) * p.W + clamp(ix, 0, p.W - 1)] : 0.0;
        }
        int pix = oy * p.OW + ox;
        float dl[RPL];
        for (int r = 0; r < RPL; ++r) dl[r] = dy[dyn + krow[r] * plane + pix];
        for (int i = 0; i < TM; ++i) {
          float d = subgroupShuffle(dl[i / SG], uint(i % SG));
          for (int t = 0; t < TN; ++t) acc[i][t] += d * xv[t];
        }
      }
    }
  }
  if (!live) return;
  for (int i = 0; i < TM; ++i) {
    int k = k0 + i;
    if (k >= p.K) break;
    for (int t = 0; t < TN; ++t) {
      int j = j0 + t;
      if (j >= J) continue;
      int o = k * J + j;
      dw[o] = p.accumulate != 0 ? dw[o] + acc[i][t] : acc[i][t];
    }
  }
}
