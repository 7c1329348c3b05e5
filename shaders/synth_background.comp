#version 450
// Synthetic data: procedural cluttered backgrounds, one per batch image (z = image). A low-frequency
// two-colour value-noise field, then `shapes` rectangles, ellipses and lines painted in order, each with a
// random colour, opacity, edge softness (a cheap stand-in for blur) and sometimes a stripe texture, then
// fine grain. Every parameter comes from a counter-based hash of (seed, image, shape), so a seed fixes the
// picture. synth_shapes.comp draws the shape parameters once per image into a buffer: computing them per
// workgroup into shared memory needs a barrier, which lavapipe runs slowly (the pass took 5x longer).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) writeonly buffer Out { float bg[]; };  // Bx3xHxW
// Per image: kStride vec4 written by synth_shapes.comp: 3 base entries, then 4 per shape (see there).
layout(std430, binding = 1) readonly buffer Shapes { vec4 shape[]; };
layout(push_constant) uniform Params {
  int width;
  int height;
  uint seed;
  int shapes;  // <= 64
} p;

const int kMaxShapes = 64, kStride = 3 + 4 * kMaxShapes;

uint pcg(uint v) {
  uint state = v * 747796405u + 2891336453u;
  uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
  return (word >> 22u) ^ word;
}
float lattice(ivec2 q, uint key) { return float(pcg(uint(q.x) * 73856093u ^ uint(q.y) * 19349663u ^ key) >> 8) * (1.0 / 16777216.0); }
float value_noise(vec2 x, uint key) {
  vec2 f = floor(x), t = x - f;
  ivec2 i = ivec2(f);
  t = t * t * (3.0 - 2.0 * t);
  float a = lattice(i, key), b = lattice(i + ivec2(1, 0), key), c = lattice(i + ivec2(0, 1), key),
        d = lattice(i + ivec2(1, 1), key);
  return mix(mix(a, b, t.x), mix(c, d, t.x), t.y);
}

void main() {
  const int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y), image = int(gl_GlobalInvocationID.z);
  if (x >= p.width || y >= p.height) return;
  const uint key = pcg(p.seed ^ pcg(uint(image) + 0x9e3779b9u));
  const int n = min(p.shapes, kMaxShapes), base = image * kStride;
  const vec2 px = vec2(x, y);
  // The tile's centre and radius, the same for the whole workgroup: a shape that misses the tile is skipped
  // by a uniform branch, which on lavapipe really skips the work (a per-pixel test only masks lanes).
  const vec2 tile = vec2(gl_WorkGroupID.xy * gl_WorkGroupSize.xy) + 0.5 * vec2(gl_WorkGroupSize.xy - 1u);
  const float tile_r = 0.5 * length(vec2(gl_WorkGroupSize.xy));
  const vec4 scale = shape[base + 2];
  vec3 col = mix(shape[base].rgb, shape[base + 1].rgb, value_noise(px / scale.x, key));
  for (int i = 0; i < n; ++i) {
    const int s = base + 3 + 4 * i;
    const vec4 c = shape[s + 2];
    const vec4 g = shape[s];
    const float reach = sqrt(c.a) + tile_r;
    const vec2 dt = tile - g.xy;
    if (dot(dt, dt) > reach * reach) continue;
    const vec4 r = shape[s + 1];
    const vec2 d = px - g.xy;
    const vec2 q = vec2(r.x * d.x + r.y * d.y, -r.y * d.x + r.x * d.y);  // shape frame
    const vec4 t = shape[s + 3];
    float dist;
    if (t.w == 1.0) {
      dist = (length(q / g.zw) - 1.0) * min(g.z, g.w);  // ellipse, approximately signed distance
    } else {
      dist = max(abs(q.x) - g.z, abs(q.y) - g.w);  // rectangle or line
    }
    const float cover = 1.0 - smoothstep(-r.z, r.z, dist);
    // A triangle wave rather than sin(): sin() is a long polynomial per lane on lavapipe.
    const float stripe = 1.0 - t.z * abs(2.0 * fract(q.x * t.x + t.y) - 1.0);
    col = mix(col, c.rgb * stripe, cover * r.w);
  }
  col += scale.y * (value_noise(px * 0.5, key ^ 0x27d4eb2fu) - 0.5);  // grain
  col = clamp(col, 0.0, 1.0);
  const int plane = p.width * p.height;
  const int o = image * 3 * plane + y * p.width + x;
  bg[o] = col.r;
  bg[o + plane] = col.g;
  bg[o + 2 * plane] = col.b;
}
