#version 450
// Batch normalization, inference: y = (x - mean) / sqrt(var + eps) * scale + bias, per channel of NCHW.
// Dispatched (p, c, n) as bn_grad_input.comp: no integer division per lane (a division by a push constant is
// a scalar division per lane on lavapipe; the flat index's (i / HW) % C made this 10x slower than a copy).
// VEC4 = 1 (planes of a multiple of 4 floats): four floats per invocation through vec4 views of x and y.
// lavapipe executes storage-buffer loads lane by lane, the channel's four parameters included, so one
// invocation per float spent most of its loads on them.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(constant_id = 3) const int VEC4 = 0;
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 0) readonly buffer Input4 { vec4 x4[]; };
layout(std430, binding = 1) readonly buffer Scale { float scale[]; };
layout(std430, binding = 2) readonly buffer BiasB { float bias[]; };
layout(std430, binding = 3) readonly buffer Mean { float mean[]; };
layout(std430, binding = 4) readonly buffer Var { float var_[]; };
layout(std430, binding = 5) writeonly buffer Output { float y[]; };
layout(std430, binding = 5) writeonly buffer Output4 { vec4 y4[]; };
layout(push_constant) uniform Params { int N, C, HW; float eps; } p;

void main() {
  int i = int(gl_GlobalInvocationID.x), c = int(gl_GlobalInvocationID.y), n = int(gl_GlobalInvocationID.z);
  int plane = VEC4 != 0 ? p.HW / 4 : p.HW;
  if (i >= plane || c >= p.C || n >= p.N) return;
  float a = inversesqrt(var_[c] + p.eps) * scale[c];
  float m = mean[c], b = bias[c];
  int k = (n * p.C + c) * plane + i;
  if (VEC4 != 0)
    y4[k] = (x4[k] - m) * a + b;
  else
    y[k] = (x[k] - m) * a + b;
}
