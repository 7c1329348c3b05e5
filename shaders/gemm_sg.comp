#version 450
// GEMM, the fast variant for devices with expensive per-lane loads (see conv2d_sg.comp): same semantics and
// push constants as gemm.comp. Lanes of a subgroup own neighbouring TN-column strips of Y; the TM rows of A
// needed at each k are loaded once per subgroup (TM / SG loads per lane) and shared with subgroupShuffle.
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_shuffle : require
#extension GL_KHR_shader_subgroup_vote : require
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(constant_id = 3) const int TM = 16;  // rows per invocation, a multiple of SG or below it
layout(constant_id = 4) const int TN = 4;   // columns per invocation
layout(constant_id = 5) const int SG = 8;
layout(std430, binding = 0) readonly buffer A { float a[]; };
layout(std430, binding = 1) readonly buffer B { float b[]; };
layout(std430, binding = 2) readonly buffer C { float c[]; };
layout(std430, binding = 3) writeonly buffer Y { float y[]; };
layout(push_constant) uniform Params {
  int M, N, K;
  int sam, sak;
  int sbk, sbn;
  int scm, scn;
  float alpha, beta;
  int has_c, relu;
} p;

// Rows each lane loads per step; on subgroups wider than TM (32 or 64 lanes) one, and the lanes past TM
// load a clamped row nobody reads.
const int RPL = TM / SG > 0 ? TM / SG : 1;

void main() {
  int n0 = int(gl_GlobalInvocationID.x) * TN;
  int m0 = int(gl_WorkGroupID.y) * TM;  // uniform over the subgroup
  bool live = n0 < p.N;
  if (subgroupAll(!live)) return;
  uint lane = gl_SubgroupInvocationID;
  float acc[TM][TN];
  for (int i = 0; i < TM; ++i)
    for (int j = 0; j < TN; ++j) acc[i][j] = 0.0;
  int nj[TN];
  for (int j = 0; j < TN; ++j) nj[j] = min(n0 + j, p.N - 1) * p.sbn;
  int arow[RPL];
  for (int r = 0; r < RPL; ++r) arow[r] = min(m0 + r * SG + int(lane), p.M - 1) * p.sam;
  for (int k = 0; k < p.K; ++k) {
    float bv[TN];
    for (int j = 0; j < TN; ++j) bv[j] = b[k * p.sbk + nj[j]];
    float al[RPL];
    for (int r = 0; r < RPL; ++r) al[r] = a[arow[r] + k * p.sak];
    for (int i = 0; i < TM; ++i) {
      float av = subgroupShuffle(al[i / SG], uint(i % SG));
      for (int j = 0; j < TN; ++j) acc[i][j] += av * bv[j];
    }
  }
  if (!live) return;
  for (int i = 0; i < TM; ++i) {
    int m = m0 + i;
    if (m >= p.M) break;
    for (int j = 0; j < TN; ++j) {
      int n = n0 + j;
      if (n >= p.N) continue;
      float r = p.alpha * acc[i][j];
      if (p.has_c != 0) r += p.beta * c[m * p.scm + n * p.scn];
      if (p.relu != 0) r = max(r, 0.0);
      y[m * p.N + n] = r;
    }
  }
}
