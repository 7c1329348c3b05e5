#version 450
// Zero insertion, for the input gradient of a strided convolution as a stride-1 one (Conv2dTrain): y[nc, j, i]
// = x[nc, j / sh, i / sw] where j and i are multiples of the stride inside x, else 0. y may be larger than
// (H - 1) * sh + 1 rows and (W - 1) * sw + 1 columns: the rows and columns past x are zeros too (they make the
// transposed convolution's output exactly the forward's input size). Dispatched (i, j, nc). The strides are
// specialization constants: a division by a push constant is a scalar division per lane on lavapipe.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(constant_id = 3) const int SH = 2;
layout(constant_id = 4) const int SW = 2;
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) writeonly buffer Output { float y[]; };
layout(push_constant) uniform Params { int NC, H, W, OH, OW; } p;  // x: NC x H x W, y: NC x OH x OW

void main() {
  int i = int(gl_GlobalInvocationID.x), j = int(gl_GlobalInvocationID.y), nc = int(gl_GlobalInvocationID.z);
  if (i >= p.OW || j >= p.OH || nc >= p.NC) return;
  int a = j / SH, b = i / SW;
  float v = 0.0;
  if (a * SH == j && b * SW == i && a < p.H && b < p.W) v = x[(nc * p.H + a) * p.W + b];
  y[(nc * p.OH + j) * p.OW + i] = v;
}
