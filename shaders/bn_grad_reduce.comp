#version 450
// Batch normalization backward, per-channel part: with xhat = (x - mean) * invstd over the batch statistics,
//   dbeta = sum dy,  dgamma = sum dy * xhat = invstd * sum dy * (x - mean).
// Writes (or adds to) dgamma and dbeta, and keeps both raw sums for bn_grad_input.comp.
// One workgroup per channel, dispatched (1, C, 1).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) readonly buffer Dy { float dy[]; };
layout(std430, binding = 2) readonly buffer Mean { float mean[]; };
layout(std430, binding = 3) readonly buffer Var { float var_[]; };
layout(std430, binding = 4) writeonly buffer Sums { float sums[]; };  // [c] = sum dy, [C + c] = sum dy*xhat
layout(std430, binding = 5) buffer DGamma { float dgamma[]; };
layout(std430, binding = 6) buffer DBeta { float dbeta[]; };
layout(push_constant) uniform Params { int N, C, HW, accumulate; float eps; } p;

const int kMaxLocal = 256;
shared float part_a[kMaxLocal];
shared float part_b[kMaxLocal];

void main() {
  int lane = int(gl_LocalInvocationID.x), c = int(gl_WorkGroupID.y);
  int L = int(gl_WorkGroupSize.x);
  if (c >= p.C) return;  // uniform per workgroup
  float m = mean[c];
  float a = 0.0, b = 0.0;
  for (int n = 0; n < p.N; ++n) {
    int base = (n * p.C + c) * p.HW;
    for (int i = lane; i < p.HW; i += L) {
      float g = dy[base + i];
      a += g;
      b += g * (x[base + i] - m);
    }
  }
  part_a[lane] = a;
  part_b[lane] = b;
  barrier();
  for (int step = L / 2; step > 0; step /= 2) {
    if (lane < step) {
      part_a[lane] += part_a[lane + step];
      part_b[lane] += part_b[lane + step];
    }
    barrier();
  }
  if (lane == 0) {
    float db = part_a[0];
    float dg = part_b[0] * inversesqrt(var_[c] + p.eps);
    sums[c] = db;
    sums[p.C + c] = dg;
    dgamma[c] = p.accumulate != 0 ? dgamma[c] + dg : dg;
    dbeta[c] = p.accumulate != 0 ? dbeta[c] + db : db;
  }
}
