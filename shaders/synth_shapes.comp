#version 450
// Synthetic data: the parameters of the procedural backgrounds (synth_background.comp), one invocation
// per (entry, image): entry 0 draws the base colours and noise scales, entries 1..n one shape each. All
// from a counter-based hash of (seed, image, shape), so the picture depends on the seed alone.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
// Per image kStride vec4: base colour 0, base colour 1, (noise scale px, grain amplitude, -, -), then per
// shape: (centre x, centre y, half size a, half size b), (cos, sin, edge softness px, opacity),
// (rgb, squared bounding radius px^2), (stripe frequency 1/px, stripe phase, stripe amplitude, type:
// 0 rectangle, 1 ellipse, 2 line).
layout(std430, binding = 0) writeonly buffer Shapes { vec4 shape[]; };
layout(push_constant) uniform Params {
  int width;
  int height;
  uint seed;
  int shapes;  // <= 64
  int batch;
} p;

const int kMaxShapes = 64, kStride = 3 + 4 * kMaxShapes;

uint pcg(uint v) {
  uint state = v * 747796405u + 2891336453u;
  uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
  return (word >> 22u) ^ word;
}
float unit(inout uint h) {  // next uniform in [0, 1) of a hash chain
  h = pcg(h);
  return float(h >> 8) * (1.0 / 16777216.0);
}
vec3 colour(inout uint h) {
  // Half the colours saturated, half greyish, as in indoor clutter.
  vec3 c = vec3(unit(h), unit(h), unit(h));
  float g = dot(c, vec3(0.333));
  return unit(h) < 0.5 ? c : mix(vec3(g), c, 0.3);
}

void main() {
  const int entry = int(gl_GlobalInvocationID.x), image = int(gl_GlobalInvocationID.y);
  const int n = min(p.shapes, kMaxShapes);
  if (entry > n || image >= p.batch) return;
  const uint key = pcg(p.seed ^ pcg(uint(image) + 0x9e3779b9u));
  const int base = image * kStride;
  const float W = float(p.width), H = float(p.height), S = max(W, H);
  if (entry == 0) {
    uint h = pcg(key ^ 0x85ebca6bu);
    shape[base] = vec4(colour(h), 0.0);
    shape[base + 1] = vec4(colour(h), 0.0);
    shape[base + 2] = vec4(30.0 + 90.0 * unit(h), 0.02 + 0.06 * unit(h), 0.0, 0.0);
    return;
  }
  uint h = pcg(key + 0x632be5abu * uint(entry));
  // Small shapes more often than large ones (u^2), as clutter looks.
  float cx = (unit(h) * 1.2 - 0.1) * W, cy = (unit(h) * 1.2 - 0.1) * H;
  float a = 3.0 + 0.35 * S * unit(h) * unit(h), b = 3.0 + 0.35 * S * unit(h) * unit(h);
  float ang = 6.2831853 * unit(h);
  float type = float(pcg(h) & 3u);
  h = pcg(h);
  if (type > 2.5) type = 0.0;  // fold the fourth draw onto rectangles
  if (type == 2.0) b = 0.5 + 2.5 * unit(h), a = 10.0 + 0.5 * S * unit(h);  // lines: long and thin
  const float soft = 0.5 + 2.5 * unit(h);
  const float reach = length(vec2(a, b)) + 2.0 * soft;  // covers the rectangle's corners and the blur
  const int s = base + 3 + 4 * (entry - 1);
  shape[s] = vec4(cx, cy, a, b);
  shape[s + 1] = vec4(cos(ang), sin(ang), soft, 0.6 + 0.4 * unit(h));
  shape[s + 2] = vec4(colour(h), reach * reach);
  const bool striped = unit(h) < 0.3;
  shape[s + 3] = vec4(0.03 + 0.2 * unit(h), unit(h), striped ? 0.15 + 0.3 * unit(h) : 0.0, type);
}
