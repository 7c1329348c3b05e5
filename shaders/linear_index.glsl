// Flat invocation index of a 1-D dispatch that Sequence::dispatch_linear may have folded into two dimensions
// (more workgroups than the device allows along x): row-major over (y, x).
int linear_index() {
  return int(gl_GlobalInvocationID.y * (gl_NumWorkGroups.x * gl_WorkGroupSize.x) + gl_GlobalInvocationID.x);
}
