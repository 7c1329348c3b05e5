#version 450
// 2-D average pooling (ONNX AveragePool: kernel, stride, padding; count_include_pad chooses whether padded
// cells count in the divisor).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) writeonly buffer Output { float y[]; };
layout(push_constant) uniform Params {
  int NC, H, W, OH, OW;
  int kh, kw, sh, sw, ph, pw, pb, pr, include_pad;
} p;

// Dispatched as (x, y, n*c), as maxpool.comp.
void main() {
  int ox = int(gl_GlobalInvocationID.x), oy = int(gl_GlobalInvocationID.y), nc = int(gl_GlobalInvocationID.z);
  if (ox >= p.OW || oy >= p.OH || nc >= p.NC) return;
  int base = nc * p.H * p.W;
  float s = 0.0;
  int inside = 0, padded = 0;
  for (int ky = 0; ky < p.kh; ++ky) {
    int iy = oy * p.sh - p.ph + ky;
    if (iy >= p.H + p.pb) break;  // beyond the trailing padding: not part of the window (ceil mode)
    for (int kx = 0; kx < p.kw; ++kx) {
      int ix = ox * p.sw - p.pw + kx;
      if (ix >= p.W + p.pr) break;
      if (iy < 0 || iy >= p.H || ix < 0 || ix >= p.W) {
        ++padded;
        continue;
      }
      s += x[base + iy * p.W + ix];
      ++inside;
    }
  }
  int count = p.include_pad != 0 ? inside + padded : inside;
  y[(nc * p.OH + oy) * p.OW + ox] = count > 0 ? s / float(count) : 0.0;
}
