#version 450
// Reduction of the per-pixel cross-entropy: out = sum(w_i l_i) for "sum", sum(w_i l_i) / sum(w_i) for
// "mean" (ONNX's weighted mean; 0 when no pixel counts, where ONNX would give 0/0). Also stores the factor
// the gradient pass scales by: 1 (sum, none) or 1 / sum(w_i) (mean; 0 when no pixel counts). One workgroup.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Loss { float loss[]; };
layout(std430, binding = 1) readonly buffer Wsum { float wpix[]; };
layout(std430, binding = 2) writeonly buffer Out { float out_loss[]; };
layout(std430, binding = 3) writeonly buffer Stats { float stats[]; };  // [0] sum w l, [1] sum w, [2] factor
layout(push_constant) uniform Params { int total, mean; } p;

const int kMaxLocal = 256;
shared float part_l[kMaxLocal];
shared float part_w[kMaxLocal];

void main() {
  int lane = int(gl_LocalInvocationID.x);
  int L = int(gl_WorkGroupSize.x);
  float l = 0.0, w = 0.0;
  for (int i = lane; i < p.total; i += L) {
    l += loss[i];
    w += wpix[i];
  }
  part_l[lane] = l;
  part_w[lane] = w;
  barrier();
  for (int step = L / 2; step > 0; step /= 2) {
    if (lane < step) {
      part_l[lane] += part_l[lane + step];
      part_w[lane] += part_w[lane + step];
    }
    barrier();
  }
  if (lane == 0) {
    float sl = part_l[0], sw = part_w[0];
    bool empty = sw == 0.0;
    out_loss[0] = p.mean != 0 ? (empty ? 0.0 : sl / sw) : sl;
    stats[0] = sl;
    stats[1] = sw;
    stats[2] = p.mean != 0 ? (empty ? 0.0 : 1.0 / sw) : 1.0;
  }
}
