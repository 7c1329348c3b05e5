#version 450
// Global average pooling backward: every cell of plane nc gets dy[nc] / HW. Dispatched (p, nc).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Dy { float dy[]; };
layout(std430, binding = 1) buffer Dx { float dx[]; };
layout(push_constant) uniform Params { int NC, HW, accumulate; } p;

void main() {
  int i = int(gl_GlobalInvocationID.x), nc = int(gl_GlobalInvocationID.y);
  if (i >= p.HW || nc >= p.NC) return;
  float g = dy[nc] / float(p.HW);
  int k = nc * p.HW + i;
  dx[k] = p.accumulate != 0 ? dx[k] + g : g;
}
