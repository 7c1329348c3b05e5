#version 450
// 2-D max pooling (ONNX MaxPool: kernel, stride, dilation, padding; padded cells never win).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) writeonly buffer Output { float y[]; };
layout(push_constant) uniform Params {
  int NC, H, W, OH, OW;
  int kh, kw, sh, sw, ph, pw, dh, dw;
} p;

// Dispatched as (x, y, n*c) so that no lane divides integers (slow on SIMD CPUs such as lavapipe).
void main() {
  int ox = int(gl_GlobalInvocationID.x), oy = int(gl_GlobalInvocationID.y), nc = int(gl_GlobalInvocationID.z);
  if (ox >= p.OW || oy >= p.OH || nc >= p.NC) return;
  int i = (nc * p.OH + oy) * p.OW + ox;
  int base = nc * p.H * p.W;
  float m = -3.402823466e38;
  bool any = false;
  for (int ky = 0; ky < p.kh; ++ky) {
    int iy = oy * p.sh - p.ph + ky * p.dh;
    if (iy < 0 || iy >= p.H) continue;
    for (int kx = 0; kx < p.kw; ++kx) {
      int ix = ox * p.sw - p.pw + kx * p.dw;
      if (ix < 0 || ix >= p.W) continue;
      m = max(m, x[base + iy * p.W + ix]);
      any = true;
    }
  }
  y[i] = any ? m : 0.0;
}
