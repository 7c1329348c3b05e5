#version 450
// Renderer: unpacks an attachment copied into a buffer (one 32-bit word per pixel, `channels` fields of
// `bits` bits each) into a planar float tensor (channel-major, NCHW with N = 1), scaled by `scale`.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Packed { uint packed[]; };
layout(std430, binding = 1) writeonly buffer Planar { float planar[]; };
layout(push_constant) uniform Params {
  uint pixels;
  uint channels;
  uint bits;
  uint word_offset;  // first word of this attachment in `packed`
  float scale;
} p;

void main() {
  uint i = gl_GlobalInvocationID.x;
  if (i >= p.pixels) return;
  uint word = packed[p.word_offset + i];
  uint mask = p.bits >= 32u ? 0xffffffffu : ((1u << p.bits) - 1u);
  for (uint c = 0u; c < p.channels; ++c) planar[c * p.pixels + i] = float((word >> (c * p.bits)) & mask) * p.scale;
}
