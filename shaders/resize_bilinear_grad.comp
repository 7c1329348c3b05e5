#version 450
// Bilinear resize backward (half_pixel, edge clamp, any scale): the forward's output cell o reads input cells
// i0 = clamp(floor(c)), i1 = clamp(floor(c) + 1) with weights 1 - a, a, where c = (o + 0.5) / scale - 0.5.
// Instead of scattering (float atomics), each input cell gathers the output cells that read it: those with
// |c - i| < 1, plus the clamped ones at the edges, all inside o in [(i - 0.5) * s - 1.5, (i + 1.5) * s + 0.5];
// the weights are recomputed exactly as resize_bilinear.comp does. Dispatched (ix, iy, n*c); at scale 2 (ix / 4, iy, n*c).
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

// Scale 2 (the decoders' upsampling): along an axis, output cell 2k reads inputs k - 1, k with weights 1/4,
// 3/4 and cell 2k + 1 reads k, k + 1 with 3/4, 1/4, so input cell i is read by output cells 2i - 1 .. 2i + 2
// with weights (1/4, 3/4, 3/4, 1/4); at the first and the last cell the clamped taps add theirs (the cells
// off the edge get 0): fixed weights instead of the general loop's 7 x 7 recomputed ones.
vec4 weights2(int i, int n_in) {
  vec4 w = vec4(0.25, 0.75, 0.75, 0.25);
  if (i == 0) w.xy = vec2(0.0, 1.0);
  if (i == n_in - 1) w.zw = vec2(w.z + 0.25, 0.0);
  return w;
}

// Four input cells ix0 .. ix0 + 3 of a row at once (neighbouring cells share 6 of their 10 columns: on lavapipe
// 2.2x faster than a cell per invocation), from output columns 2 ix0 - 1 .. 2 ix0 + 8 of the four rows read.
void gather2x4(int ix0, int iy, int nc) {
  vec4 wy = weights2(iy, p.H);
  vec4 wx[4];
  for (int j = 0; j < 4; ++j) wx[j] = weights2(ix0 + j, p.W);
  int oy0 = 2 * iy - 1, ox0 = 2 * ix0 - 1;
  vec4 acc = vec4(0.0);
  for (int a = 0; a < 4; ++a) {
    int oy = oy0 + a;
    if (wy[a] == 0.0 || oy < 0 || oy >= p.OH) continue;
    int row = (nc * p.OH + oy) * p.OW;
    float v[10];
    for (int b = 0; b < 10; ++b) {
      int ox = ox0 + b;
      v[b] = ox >= 0 && ox < p.OW ? dy[row + ox] : 0.0;
    }
    vec4 r;
    for (int j = 0; j < 4; ++j)
      r[j] = wx[j].x * v[2 * j] + wx[j].y * v[2 * j + 1] + wx[j].z * v[2 * j + 2] + wx[j].w * v[2 * j + 3];
    acc += wy[a] * r;
  }
  for (int j = 0; j < 4 && ix0 + j < p.W; ++j) {
    int i = (nc * p.H + iy) * p.W + ix0 + j;
    dx[i] = p.accumulate != 0 ? dx[i] + acc[j] : acc[j];
  }
}

void main() {
  int ix = int(gl_GlobalInvocationID.x), iy = int(gl_GlobalInvocationID.y), nc = int(gl_GlobalInvocationID.z);
  if (p.scale_h == 2.0 && p.scale_w == 2.0) {  // dispatched with x over groups of four cells
    if (4 * ix < p.W && iy < p.H && nc < p.NC) gather2x4(4 * ix, iy, nc);
    return;
  }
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
