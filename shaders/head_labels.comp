#version 450
// Training targets at the heads' resolution: samples the N x 1 x H x W float targets (class values from the
// renderer) every `stride` pixels and writes int32 labels: mask, and u / v only where the mask is an object
// (elsewhere `ignore`, so the 256-class losses count object pixels only). Dispatched as (x, y, n).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Mask { float mask[]; };
layout(std430, binding = 1) readonly buffer U { float u[]; };
layout(std430, binding = 2) readonly buffer V { float v[]; };
layout(std430, binding = 3) writeonly buffer MaskLabels { int mask_labels[]; };
layout(std430, binding = 4) writeonly buffer ULabels { int u_labels[]; };
layout(std430, binding = 5) writeonly buffer VLabels { int v_labels[]; };
layout(push_constant) uniform Params { int N, H, W, h, w, stride, ignore; } p;

void main() {
  int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y), n = int(gl_GlobalInvocationID.z);
  if (x >= p.w || y >= p.h || n >= p.N) return;
  int src = (n * p.H + min(y * p.stride, p.H - 1)) * p.W + min(x * p.stride, p.W - 1);
  int dst = (n * p.h + y) * p.w + x;
  int m = int(mask[src] + 0.5);
  mask_labels[dst] = m;
  u_labels[dst] = m != 0 ? clamp(int(u[src] + 0.5), 0, 255) : p.ignore;
  v_labels[dst] = m != 0 ? clamp(int(v[src] + 0.5), 0, 255) : p.ignore;
}
