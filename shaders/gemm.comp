#version 450
// General matrix multiply, ONNX Gemm: Y = alpha * op(A) * op(B) + beta * C. op() transposition and C's
// broadcasting are expressed as strides (0 on a broadcast axis). Register-blocked: each invocation computes
// a TM x TN tile so that every load feeds TM or TN multiply-adds.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(constant_id = 3) const int TM = 4;
layout(constant_id = 4) const int TN = 4;
layout(std430, binding = 0) readonly buffer A { float a[]; };
layout(std430, binding = 1) readonly buffer B { float b[]; };
layout(std430, binding = 2) readonly buffer C { float c[]; };
layout(std430, binding = 3) writeonly buffer Y { float y[]; };
layout(push_constant) uniform Params {
  int M, N, K;
  int sam, sak;  // A element (m, k) at m * sam + k * sak
  int sbk, sbn;  // B element (k, n) at k * sbk + n * sbn
  int scm, scn;  // C element (m, n) at m * scm + n * scn
  float alpha, beta;
  int has_c, relu;
} p;

void main() {
  int n0 = int(gl_GlobalInvocationID.x) * TN;
  int m0 = int(gl_GlobalInvocationID.y) * TM;
  if (m0 >= p.M || n0 >= p.N) return;
  float acc[TM][TN];
  for (int i = 0; i < TM; ++i)
    for (int j = 0; j < TN; ++j) acc[i][j] = 0.0;
  int mi[TM];
  int nj[TN];
  for (int i = 0; i < TM; ++i) mi[i] = min(m0 + i, p.M - 1);  // clamp loads; stores are bounds-checked
  for (int j = 0; j < TN; ++j) nj[j] = min(n0 + j, p.N - 1);
  for (int k = 0; k < p.K; ++k) {
    float av[TM];
    float bv[TN];
    for (int i = 0; i < TM; ++i) av[i] = a[mi[i] * p.sam + k * p.sak];
    for (int j = 0; j < TN; ++j) bv[j] = b[k * p.sbk + nj[j] * p.sbn];
    for (int i = 0; i < TM; ++i)
      for (int j = 0; j < TN; ++j) acc[i][j] += av[i] * bv[j];
  }
  for (int i = 0; i < TM; ++i) {
    int m = m0 + i;
    if (m >= p.M) continue;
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
