#version 450
// Synthetic data: pastes the rendered objects over the backgrounds, applies per-image brightness,
// contrast and saturation jitter and Gaussian noise, and writes the training targets (mask = object id,
// u, v) from the same render. One invocation per pixel of every batch image (z = image). The noise comes
// from a counter-based hash of (per-image key, pixel, channel): deterministic and independent of the
// dispatch order.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Rgb { float rgb[]; };        // Bx3xHxW rendered shading
layout(std430, binding = 1) readonly buffer Ids { float ids[]; };        // Bx2xHxW object, instance id
layout(std430, binding = 2) readonly buffer Uv { float uv[]; };          // Bx2xHxW classes
layout(std430, binding = 3) readonly buffer Background { float bg[]; };  // Bx3xHxW
struct Jitter {
  vec4 factors;  // brightness, contrast, saturation, noise sigma
  uvec4 key;     // noise key, unused x3
};
layout(std430, binding = 4) readonly buffer Params { Jitter jitter[]; };
layout(std430, binding = 5) writeonly buffer Image { float image[]; };  // Bx3xHxW
layout(std430, binding = 6) writeonly buffer Mask { float mask[]; };    // Bx1xHxW
layout(std430, binding = 7) writeonly buffer U { float u_out[]; };      // Bx1xHxW
layout(std430, binding = 8) writeonly buffer V { float v_out[]; };      // Bx1xHxW
layout(push_constant) uniform Push {
  int width;
  int height;
  int batch;
} p;

uint pcg(uint v) {
  uint state = v * 747796405u + 2891336453u;
  uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
  return (word >> 22u) ^ word;
}
float gaussian(uint key, uint counter) {
  const uint h1 = pcg(key + pcg(counter)), h2 = pcg(h1 ^ 0x9e3779b9u);
  const float u1 = (float(h1 >> 8) + 0.5) * (1.0 / 16777216.0), u2 = float(h2 >> 8) * (1.0 / 16777216.0);
  return sqrt(-2.0 * log(u1)) * cos(6.2831853 * u2);
}

void main() {
  const int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y),
            b = int(gl_GlobalInvocationID.z);
  if (x >= p.width || y >= p.height || b >= p.batch) return;
  const int plane = p.width * p.height, pix = y * p.width + x;
  const int one = b * plane + pix, two = 2 * b * plane + pix, three = 3 * b * plane + pix;
  const bool fg = ids[two + plane] != 0.0;  // instance id: the renderer's background test
  vec3 c = fg ? vec3(rgb[three], rgb[three + plane], rgb[three + 2 * plane])
              : vec3(bg[three], bg[three + plane], bg[three + 2 * plane]);
  const Jitter j = jitter[b];
  c *= j.factors.x;
  c = (c - 0.5) * j.factors.y + 0.5;
  const float luma = dot(c, vec3(0.299, 0.587, 0.114));
  c = luma + j.factors.z * (c - luma);
  if (j.factors.w > 0.0) {
    const uint counter = uint(pix) * 3u;
    c += j.factors.w * vec3(gaussian(j.key.x, counter), gaussian(j.key.x, counter + 1u),
                            gaussian(j.key.x, counter + 2u));
  }
  c = clamp(c, 0.0, 1.0);
  image[three] = c.r;
  image[three + plane] = c.g;
  image[three + 2 * plane] = c.b;
  // Distractors are rendered (fg) with class 0: background in the targets, u = v = 0 there too.
  const float cls = fg ? ids[two] : 0.0;
  mask[one] = cls;
  u_out[one] = cls != 0.0 ? uv[two] : 0.0;
  v_out[one] = cls != 0.0 ? uv[two + plane] : 0.0;
}
