#version 450
// Batch normalization, inference: y = (x - mean) / sqrt(var + eps) * scale + bias, per channel of NCHW.
// Dispatched (p, c, n) as bn_grad_input.comp: no integer division per lane (a division by a push constant is
// a scalar division per lane on lavapipe; the flat index's (i / HW) % C made this 10x slower than a copy).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) readonly buffer Scale { float scale[]; };
layout(std430, binding = 2) readonly buffer BiasB { float bias[]; };
layout(std430, binding = 3) readonly buffer Mean { float mean[]; };
layout(std430, binding = 4) readonly buffer Var { float var_[]; };
layout(std430, binding = 5) writeonly buffer Output { float y[]; };
layout(push_constant) uniform Params { int N, C, HW; float eps; } p;

void main() {
  int i = int(gl_GlobalInvocationID.x), c = int(gl_GlobalInvocationID.y), n = int(gl_GlobalInvocationID.z);
  if (i >= p.HW || c >= p.C || n >= p.N) return;
  float a = inversesqrt(var_[c] + p.eps) * scale[c];
  int k = (n * p.C + c) * p.HW + i;
  y[k] = (x[k] - mean[c]) * a + bias[c];
}
