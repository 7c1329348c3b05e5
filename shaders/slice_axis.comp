#version 450
// Concatenation backward (split): the gradient of one input, seen as [outer][axis_in][inner], is the slice
// [offset, offset + axis_in) of the output gradient [outer][axis_out][inner]. Dispatched (inner, axis_in, outer).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Dy { float dy[]; };
layout(std430, binding = 1) buffer Dx { float dx[]; };
layout(push_constant) uniform Params { int outer, axis_in, axis_out, offset, inner, accumulate; } p;

void main() {
  int r = int(gl_GlobalInvocationID.x), a = int(gl_GlobalInvocationID.y), o = int(gl_GlobalInvocationID.z);
  if (r >= p.inner || a >= p.axis_in || o >= p.outer) return;
  int i = (o * p.axis_in + a) * p.inner + r;
  float g = dy[(o * p.axis_out + p.offset + a) * p.inner + r];
  dx[i] = p.accumulate != 0 ? dx[i] + g : g;
}
