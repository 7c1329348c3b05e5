#version 450
// Batch normalization backward, input gradient (batch statistics, so the mean and variance depend on x):
//   dx = gamma * invstd * (dy - sum(dy) / M - xhat * sum(dy * xhat) / M),  M = N * HW.
// Dispatched (p, c, n): no integer division per lane. VEC4 = 1 (planes of a multiple of 4 floats): four
// floats per invocation through vec4 views, the channel's constants loaded once for the four (batchnorm.comp
// says why that matters on lavapipe).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(constant_id = 3) const int VEC4 = 0;
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 0) readonly buffer Input4 { vec4 x4[]; };
layout(std430, binding = 1) readonly buffer Dy { float dy[]; };
layout(std430, binding = 1) readonly buffer Dy4 { vec4 dy4[]; };
layout(std430, binding = 2) readonly buffer Mean { float mean[]; };
layout(std430, binding = 3) readonly buffer Var { float var_[]; };
layout(std430, binding = 4) readonly buffer Gamma { float gamma[]; };
layout(std430, binding = 5) readonly buffer Sums { float sums[]; };
layout(std430, binding = 6) buffer Dx { float dx[]; };
layout(std430, binding = 6) buffer Dx4 { vec4 dx4[]; };
layout(push_constant) uniform Params { int N, C, HW, accumulate; float eps; } p;

void main() {
  int i = int(gl_GlobalInvocationID.x), c = int(gl_GlobalInvocationID.y), n = int(gl_GlobalInvocationID.z);
  int plane = VEC4 != 0 ? p.HW / 4 : p.HW;
  if (i >= plane || c >= p.C || n >= p.N) return;
  float inv_m = 1.0 / float(p.N * p.HW);
  float invstd = inversesqrt(var_[c] + p.eps);
  float s = gamma[c] * invstd, m = mean[c];
  float a = sums[c] * inv_m, b = sums[p.C + c] * inv_m;
  int k = (n * p.C + c) * plane + i;
  if (VEC4 != 0) {
    vec4 g = s * (dy4[k] - a - (x4[k] - m) * invstd * b);
    dx4[k] = p.accumulate != 0 ? dx4[k] + g : g;
  } else {
    float g = s * (dy[k] - a - (x[k] - m) * invstd * b);
    dx[k] = p.accumulate != 0 ? dx[k] + g : g;
  }
}
