#version 450
// Synthetic data: procedural cluttered backgrounds, one per batch image (z = image). A low-frequency
// two-colour value-noise field, then `shapes` rectangles, ellipses and lines painted in order, each with a
// random colour, opacity, edge softness (a cheap stand-in for blur) and sometimes a stripe texture, then
// fine grain. Every parameter comes from a counter-based hash of (seed, image, shape), so a seed fixes the
// picture; the shape parameters are computed once per workgroup into shared memory, not once per pixel.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) writeonly buffer Out { float bg[]; };  // Bx3xHxW
layout(push_constant) uniform Params {
  int width;
  int height;
  uint seed;
  int shapes;  // <= 64
} p;

const int kMaxShapes = 64;
shared vec4 s_geom[kMaxShapes];   // centre x, centre y, half size a, half size b (px)
shared vec4 s_rot[kMaxShapes];    // cos, sin, edge softness (px), opacity
shared vec4 s_col[kMaxShapes];    // rgb, type (0 rectangle, 1 ellipse, 2 line)
shared vec4 s_tex[kMaxShapes];    // stripe frequency (rad/px), phase, amplitude, unused
shared vec4 s_base[3];            // two base colours, (noise scale, grain amplitude, -, -)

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
  const uint image = gl_GlobalInvocationID.z;
  const uint key = pcg(p.seed ^ pcg(image + 0x9e3779b9u));
  const uint local = gl_LocalInvocationIndex;
  const float W = float(p.width), H = float(p.height), S = max(W, H);
  const int n = min(p.shapes, kMaxShapes);
  if (local < uint(n)) {
    uint h = pcg(key + 0x632be5abu * (local + 1u));
    // Small shapes more often than large ones (u^2), as clutter looks.
    float cx = (unit(h) * 1.2 - 0.1) * W, cy = (unit(h) * 1.2 - 0.1) * H;
    float a = 3.0 + 0.35 * S * unit(h) * unit(h), b = 3.0 + 0.35 * S * unit(h) * unit(h);
    float ang = 6.2831853 * unit(h);
    float type = float(pcg(h) & 3u);
    h = pcg(h);
    if (type > 2.5) type = 0.0;  // 3 of 4 draws land on 0..2; fold the fourth onto rectangles
    if (type == 2.0) b = 0.5 + 2.5 * unit(h), a = 10.0 + 0.5 * S * unit(h);  // lines: long and thin
    s_geom[local] = vec4(cx, cy, a, b);
    s_rot[local] = vec4(cos(ang), sin(ang), 0.5 + 2.5 * unit(h), 0.6 + 0.4 * unit(h));
    s_col[local] = vec4(colour(h), type);
    bool striped = unit(h) < 0.3;
    s_tex[local] = vec4(0.2 + 1.2 * unit(h), 6.2831853 * unit(h), striped ? 0.15 + 0.3 * unit(h) : 0.0, 0.0);
  }
  if (local == uint(kMaxShapes)) {
    uint h = pcg(key ^ 0x85ebca6bu);
    s_base[0] = vec4(colour(h), 0.0);
    s_base[1] = vec4(colour(h), 0.0);
    s_base[2] = vec4(30.0 + 90.0 * unit(h), 0.02 + 0.06 * unit(h), 0.0, 0.0);
  }
  barrier();
  const int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y);
  if (x >= p.width || y >= p.height) return;

  const vec2 px = vec2(x, y);
  vec3 col = mix(s_base[0].rgb, s_base[1].rgb, value_noise(px / s_base[2].x, key));
  for (int i = 0; i < n; ++i) {
    const vec4 g = s_geom[i], r = s_rot[i];
    const vec2 d = px - g.xy;
    const vec2 q = vec2(r.x * d.x + r.y * d.y, -r.y * d.x + r.x * d.y);  // shape frame
    float dist;
    if (s_col[i].a == 1.0) {
      dist = (length(q / g.zw) - 1.0) * min(g.z, g.w);  // ellipse, approximately signed distance
    } else {
      dist = max(abs(q.x) - g.z, abs(q.y) - g.w);  // rectangle or line
    }
    const float cover = 1.0 - smoothstep(-r.z, r.z, dist);
    if (cover <= 0.0) continue;
    const vec4 t = s_tex[i];
    const float stripe = 1.0 - t.z * (0.5 + 0.5 * sin(q.x * t.x + t.y));
    col = mix(col, s_col[i].rgb * stripe, cover * r.w);
  }
  col += s_base[2].y * (value_noise(px * 0.5, key ^ 0x27d4eb2fu) - 0.5);  // grain
  col = clamp(col, 0.0, 1.0);
  const int plane = p.width * p.height;
  const int base = int(image) * 3 * plane + y * p.width + x;
  bg[base] = col.r;
  bg[base + plane] = col.g;
  bg[base + 2 * plane] = col.b;
}
