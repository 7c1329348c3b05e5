// Elementwise shaders over vec4s: invocation i handles floats 4i .. 4i + 3, of ceil(total / 4) invocations.
// Every device buffer is allocated in whole 16-byte vec4s (runtime/buffer.cpp), so the last vec4 lies inside
// its buffer even where the tensor ends part-way through it; the floats past the tensor's end are padding
// no one reads, so the shaders compute and write whole vec4s there too. On lavapipe one vec4 per invocation
// moves 1.7x the bytes per second of one float per invocation (dpod bench ops, memory-bound row).
int vec4_index(int total) {
  int i = int(gl_GlobalInvocationID.y * (gl_NumWorkGroups.x * gl_WorkGroupSize.x) + gl_GlobalInvocationID.x);
  return i < (total + 3) / 4 ? i : -1;
}
