#version 450
// Max pooling backward by scatter, one class of output cells per dispatch: dx[idx[o]] += dy[o] for the
// outputs with oy % RY == cy and ox % RX == cx. With RY * SH and RX * SW at least the window's extent, the
// windows of one class do not overlap, so no two of its outputs write one input cell: no atomics, and the
// RY x RX dispatches in sequence sum every output (MaxPool2dTrain zeroes dx first unless it accumulates).
// Three loads per output instead of the former gather (maxpool_grad.comp) of every output that could reach an input
// cell (on lavapipe the gather's data-dependent loads ran at 0.2 GB/s). Dispatched (ox / RX, oy / RY, n*c).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(constant_id = 3) const int RY = 2;
layout(constant_id = 4) const int RX = 2;
layout(std430, binding = 0) readonly buffer Dy { float dy[]; };
layout(std430, binding = 1) readonly buffer Index { int idx[]; };
layout(std430, binding = 2) buffer Dx { float dx[]; };
layout(push_constant) uniform Params { int NC, H, W, OH, OW, cy, cx; } p;

void main() {
  int ox = int(gl_GlobalInvocationID.x) * RX + p.cx, oy = int(gl_GlobalInvocationID.y) * RY + p.cy;
  int nc = int(gl_GlobalInvocationID.z);
  if (ox >= p.OW || oy >= p.OH || nc >= p.NC) return;
  int o = (nc * p.OH + oy) * p.OW + ox;
  int winner = idx[o];
  if (winner < 0) return;  // an all-padding window
  int i = nc * p.H * p.W + winner;
  dx[i] += dy[o];
}
