#version 450
// Square crops of images for the refiner: crop n reads image idx[n] at x = x0 + i * step, y = y0 + j * step
// for output pixel (i, j) (pixel centres at integer coordinates, as the renderer and OpenCV), bilinear, 0
// outside the image. When a crop pixel covers more than one image pixel (step > 1) it averages a
// ceil(step) x ceil(step) grid of bilinear samples over its footprint (at most 8 x 8), so a downscaled crop
// is not aliased.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Images { float img[]; };
layout(std430, binding = 1) readonly buffer Crops { vec4 crop[]; };  // image index, x0, y0, step
layout(std430, binding = 2) writeonly buffer Output { float y[]; };
layout(push_constant) uniform Params { int N, B, H, W, S; } p;

float texel(int base, int xi, int yi) {
  return (xi < 0 || yi < 0 || xi >= p.W || yi >= p.H) ? 0.0 : img[base + yi * p.W + xi];
}

float bilinear(int base, float fx, float fy) {
  float x0 = floor(fx), y0 = floor(fy);
  float ax = fx - x0, ay = fy - y0;
  int xi = int(x0), yi = int(y0);
  float top = mix(texel(base, xi, yi), texel(base, xi + 1, yi), ax);
  float bot = mix(texel(base, xi, yi + 1), texel(base, xi + 1, yi + 1), ax);
  return mix(top, bot, ay);
}

// Dispatched as (x, y, n * 3 + channel).
void main() {
  int ox = int(gl_GlobalInvocationID.x), oy = int(gl_GlobalInvocationID.y), nc = int(gl_GlobalInvocationID.z);
  if (ox >= p.S || oy >= p.S || nc >= p.N * 3) return;
  int n = nc / 3, c = nc - 3 * n;
  vec4 q = crop[n];
  int b = int(q.x);
  float v = 0.0;
  if (b >= 0 && b < p.B) {
    int base = (b * 3 + c) * p.H * p.W;
    float step = q.w;
    int taps = clamp(int(ceil(step - 1e-3)), 1, 8);
    float cx = q.y + float(ox) * step, cy = q.z + float(oy) * step;
    for (int j = 0; j < taps; ++j)
      for (int i = 0; i < taps; ++i)
        v += bilinear(base, cx + ((float(i) + 0.5) / float(taps) - 0.5) * step,
                      cy + ((float(j) + 0.5) / float(taps) - 0.5) * step);
    v /= float(taps * taps);
  }
  y[(nc * p.S + oy) * p.S + ox] = v;
}
