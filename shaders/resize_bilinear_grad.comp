#version 450
// Bilinear resize backward (half_pixel, edge clamp, any scale): the forward's output cell o reads input cells
// i0 = clamp(floor(c)), i1 = clamp(floor(c) + 1) with weights 1 - a, a, where c = (o + 0.5) / scale - 0.5.
// Instead of scattering (float atomics), each input cell gathers the output cells that read it: those with
// |c - i| < 1, plus the clamped ones at the edges, all inside o in [(i - 0.5) * s - 1.5, (i + 1.5) * s + 0.5];
// the weights are recomputed exactly as resize_bilinear.comp does. Dispatched (ix, iy, n*c).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Dy { float dy[]; };
layout(std430, binding = 1) buffer Dx { float dx[]; };
layout(push_constant) uniform Params { int NC, H, W, OH, OW; float scale_h, scale_w; int accumulate; } p;

// Weight with which output cell o (of n_out) reads input cell i (of n_in) along one axis.
float tap_weight(int o, int i, float scale, int n_in) {
  float c = (float(o) + 0.5) / scale - 0.5;
  float f = floor(c), a = c - f;
  int i0 = clamp(int(f), 0, n_in - 1), i1 = clamp(int(f) + 1, 0, n_in - 1);
  return (i0 == i ? 1.0 - a : 0.0) + (i1 == i ? a : 0.0);
}

void main() {
  int ix = int(gl_GlobalInvocationID.x), iy = int(gl_GlobalInvocationID.y), nc = int(gl_GlobalInvocationID.z);
  if (ix >= p.W || iy >= p.H || nc >= p.NC) return;
  int oy0 = max(0, int(floor((float(iy) - 0.5) * p.scale_h - 1.5)));
  int oy1 = min(p.OH - 1, int(ceil((float(iy) + 1.5) * p.scale_h + 0.5)));
  int ox0 = max(0, int(floor((float(ix) - 0.5) * p.scale_w - 1.5)));
  int ox1 = min(p.OW - 1, int(ceil((float(ix) + 1.5) * p.scale_w + 0.5)));
  // At the edges the clamped cells extend to the border of the output.
  if (iy == 0) oy0 = 0;
  if (iy == p.H - 1) oy1 = p.OH - 1;
  if (ix == 0) ox0 = 0;
  if (ix == p.W - 1) ox1 = p.OW - 1;
  float acc = 0.0;
  for (int oy = oy0; oy <= oy1; ++oy) {
    float wy = tap_weight(oy, iy, p.scale_h, p.H);
    if (wy == 0.0) continue;
    int row = (nc * p.OH + oy) * p.OW;
    float r = 0.0;
    for (int ox = ox0; ox <= ox1; ++ox) {
      float wx = tap_weight(ox, ix, p.scale_w, p.W);
      if (wx != 0.0) r += wx * dy[row + ox];
    }
    acc += wy * r;
  }
  int i = (nc * p.H + iy) * p.W + ix;
  dx[i] = p.accumulate != 0 ? dx[i] + acc : acc;
}
