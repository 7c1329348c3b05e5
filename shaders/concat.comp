#version 450
// Concatenation along one axis: copies one input, seen as [outer][axis_in][inner], into the output
// [outer][axis_out][inner] at offset `offset` on the axis. One dispatch per input.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) writeonly buffer Output { float y[]; };
layout(push_constant) uniform Params { int outer, axis_in, axis_out, offset, inner; } p;

// Dispatched as (inner, axis_in, outer): no integer division per lane.
void main() {
  int r = int(gl_GlobalInvocationID.x), a = int(gl_GlobalInvocationID.y), o = int(gl_GlobalInvocationID.z);
  if (r >= p.inner || a >= p.axis_in || o >= p.outer) return;
  y[(o * p.axis_out + p.offset + a) * p.inner + r] = x[(o * p.axis_in + a) * p.inner + r];
}
