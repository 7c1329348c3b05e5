#version 450
// Batch normalization backward, per-channel part: with xhat = (x - mean) * invstd over the batch statistics,
//   dbeta = sum dy,  dgamma = sum dy * xhat = invstd * sum dy * (x - mean).
// Writes (or adds to) dgamma and dbeta, and keeps both raw sums for bn_grad_input.comp.
// One workgroup per channel, dispatched (1, C, 1). VEC4 = 1 (planes of a multiple of 4 floats): the loop
// reads vec4s (bn_stats.comp says why).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(constant_id = 3) const int VEC4 = 0;
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 0) readonly buffer Input4 { vec4 x4[]; };
layout(std430, binding = 1) readonly buffer Dy { float dy[]; };
layout(std430, binding = 1) readonly buffer Dy4 { vec4 dy4[]; };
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
  const int plane = VEC4 != 0 ? p.HW / 4 : p.HW;
  for (int n = 0; n < p.N; ++n) {
    int base = (n * p.C + c) * plane;
    if (VEC4 != 0) {
      vec4 a4 = vec4(0.0), b4 = vec4(0.0);
      for (int i = lane; i < plane; i += L) {
        vec4 g = dy4[base + i];
        a4 += g;
        b4 += g * (x4[base + i] - m);
      }
      a += (a4.x + a4.y) + (a4.z + a4.w);
      b += (b4.x + b4.y) + (b4.z + b4.w);
    } else {
      for (int i = lane; i < plane; i += L) {
        float g = dy[base + i];
        a += g;
        b += g * (x[base + i] - m);
      }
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
