#version 450
// Batch normalization, training forward, statistics: per channel the batch mean and the biased variance over
// N and the spatial axes (two passes: the variance of (x - mean) does not cancel catastrophically as
// E[x^2] - mean^2 does), and the running statistics update as PyTorch's BatchNorm2d:
//   running = (1 - momentum) * running + momentum * batch, with the unbiased variance (M / (M - 1)).
// One workgroup per channel, dispatched (1, C, 1). VEC4 = 1 (planes of a multiple of 4 floats): the loops
// read vec4s, a quarter of the loads (lavapipe executes each load lane by lane, whatever its width).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(constant_id = 3) const int VEC4 = 0;
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 0) readonly buffer Input4 { vec4 x4[]; };
layout(std430, binding = 1) writeonly buffer Mean { float mean[]; };
layout(std430, binding = 2) writeonly buffer Var { float var_[]; };
layout(std430, binding = 3) buffer RunMean { float run_mean[]; };
layout(std430, binding = 4) buffer RunVar { float run_var[]; };
layout(push_constant) uniform Params { int N, C, HW, update_running; float momentum; } p;

const int kMaxLocal = 256;
shared float partial[kMaxLocal];

float reduce_sum(float s, int lane, int L) {
  partial[lane] = s;
  barrier();
  for (int step = L / 2; step > 0; step /= 2) {
    if (lane < step) partial[lane] += partial[lane + step];
    barrier();
  }
  float r = partial[0];
  barrier();  // partial is reused by the next reduction
  return r;
}

void main() {
  int lane = int(gl_LocalInvocationID.x), c = int(gl_WorkGroupID.y);
  int L = int(gl_WorkGroupSize.x);
  if (c >= p.C) return;  // uniform per workgroup: every lane of the group returns together
  float M = float(p.N * p.HW);
  float s = 0.0;
  const int plane = VEC4 != 0 ? p.HW / 4 : p.HW;
  for (int n = 0; n < p.N; ++n) {
    int base = (n * p.C + c) * plane;
    if (VEC4 != 0) {
      vec4 a = vec4(0.0);
      for (int i = lane; i < plane; i += L) a += x4[base + i];
      s += (a.x + a.y) + (a.z + a.w);
    } else {
      for (int i = lane; i < plane; i += L) s += x[base + i];
    }
  }
  float m = reduce_sum(s, lane, L) / M;
  float q = 0.0;
  for (int n = 0; n < p.N; ++n) {
    int base = (n * p.C + c) * plane;
    if (VEC4 != 0) {
      for (int i = lane; i < plane; i += L) {
        vec4 d = x4[base + i] - m;
        q += dot(d, d);
      }
    } else {
      for (int i = lane; i < plane; i += L) {
        float d = x[base + i] - m;
        q += d * d;
      }
    }
  }
  float v = reduce_sum(q, lane, L) / M;
  if (lane == 0) {
    mean[c] = m;
    var_[c] = v;
    if (p.update_running != 0) {
      float unbiased = M > 1.0 ? v * M / (M - 1.0) : v;
      run_mean[c] = (1.0 - p.momentum) * run_mean[c] + p.momentum * m;
      run_var[c] = (1.0 - p.momentum) * run_var[c] + p.momentum * unbiased;
    }
  }
}
