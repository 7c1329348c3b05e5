#version 450
// Backward of a broadcast (Add's input that was broadcast to the output shape): each element j of the small
// tensor sums the output gradient over the cells that read it. Axes are aligned to the output's rank; the
// broadcast axes (small size 1, output size > 1) are walked by a counter decoded with / and %, slow per lane
// on lavapipe but only for the small tensor's elements.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Dy { float dy[]; };
layout(std430, binding = 1) buffer Dx { float dx[]; };
layout(push_constant) uniform Params {
  int total, rank, count, accumulate;
  int odims[6];    // output dims
  int sdims[6];    // small tensor dims (1 on broadcast and missing axes)
  int ostride[6];  // output strides
} p;

void main() {
  int j = int(gl_GlobalInvocationID.x);
  if (j >= p.total) return;
  int base = 0, rest = j;
  for (int a = p.rank - 1; a >= 0; --a) {
    int d = rest % p.sdims[a];
    rest /= p.sdims[a];
    base += d * p.ostride[a];
  }
  float acc = 0.0;
  for (int r = 0; r < p.count; ++r) {
    int off = base, q = r;
    for (int a = p.rank - 1; a >= 0; --a) {
      if (p.sdims[a] != 1 || p.odims[a] == 1) continue;
      off += (q % p.odims[a]) * p.ostride[a];
      q /= p.odims[a];
    }
    acc += dy[off];
  }
  dx[j] = p.accumulate != 0 ? dx[j] + acc : acc;
}
