#version 450
// Per-channel sum over batch and spatial axes: out[c] (+)= alpha * sum_{n,p} x[(n*C + c)*HW + p]. The bias
// gradient of convolution and fully connected layers. One workgroup per channel (dispatched (1, C, 1)), a
// strided loop per lane and a shared-memory tree: deterministic, no atomics.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) buffer Output { float y[]; };
layout(push_constant) uniform Params { int N, C, HW, accumulate; float alpha; } p;

const int kMaxLocal = 256;
shared float partial[kMaxLocal];

void main() {
  int lane = int(gl_LocalInvocationID.x), c = int(gl_WorkGroupID.y);
  int L = int(gl_WorkGroupSize.x);
  float s = 0.0;
  if (c < p.C)
    for (int n = 0; n < p.N; ++n) {
      int base = (n * p.C + c) * p.HW;
      for (int i = lane; i < p.HW; i += L) s += x[base + i];
    }
  partial[lane] = s;
  barrier();
  for (int step = L / 2; step > 0; step /= 2) {
    if (lane < step) partial[lane] += partial[lane + step];
    barrier();
  }
  if (lane == 0 && c < p.C) y[c] = (p.accumulate != 0 ? y[c] : 0.0) + p.alpha * partial[0];
}
