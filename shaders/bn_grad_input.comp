#version 450
// Batch normalization backward, input gradient (batch statistics, so the mean and variance depend on x):
//   dx = gamma * invstd * (dy - sum(dy) / M - xhat * sum(dy * xhat) / M),  M = N * HW.
// Dispatched (p, c, n): no integer division per lane.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) readonly buffer Dy { float dy[]; };
layout(std430, binding = 2) readonly buffer Mean { float mean[]; };
layout(std430, binding = 3) readonly buffer Var { float var_[]; };
layout(std430, binding = 4) readonly buffer Gamma { float gamma[]; };
layout(std430, binding = 5) readonly buffer Sums { float sums[]; };
layout(std430, binding = 6) buffer Dx { float dx[]; };
layout(push_constant) uniform Params { int N, C, HW, accumulate; float eps; } p;

void main() {
  int i = int(gl_GlobalInvocationID.x), c = int(gl_GlobalInvocationID.y), n = int(gl_GlobalInvocationID.z);
  if (i >= p.HW || c >= p.C || n >= p.N) return;
  float inv_m = 1.0 / float(p.N * p.HW);
  float invstd = inversesqrt(var_[c] + p.eps);
  int k = (n * p.C + c) * p.HW + i;
  float xhat = (x[k] - mean[c]) * invstd;
  float g = gamma[c] * invstd * (dy[k] - sums[c] * inv_m - xhat * sums[p.C + c] * inv_m);
  dx[k] = p.accumulate != 0 ? dx[k] + g : g;
}
