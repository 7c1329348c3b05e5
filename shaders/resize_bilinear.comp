#version 450
// Bilinear resize of the last two axes, ONNX Resize mode=linear, coordinate_transformation_mode=half_pixel:
// x_in = (x_out + 0.5) / scale - 0.5, neighbours clamped to the edge. Used for upsampling by 2 in the decoders.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer Input { float x[]; };
layout(std430, binding = 1) writeonly buffer Output { float y[]; };
layout(push_constant) uniform Params { int NC, H, W, OH, OW; float scale_h, scale_w; } p;

// Dispatched as (x, y, n*c): no integer division per lane.
void main() {
  int ox = int(gl_GlobalInvocationID.x), oy = int(gl_GlobalInvocationID.y), nc = int(gl_GlobalInvocationID.z);
  if (ox >= p.OW || oy >= p.OH || nc >= p.NC) return;
  int i = (nc * p.OH + oy) * p.OW + ox;
  float fy = (float(oy) + 0.5) / p.scale_h - 0.5;
  float fx = (float(ox) + 0.5) / p.scale_w - 0.5;
  float y0f = floor(fy), x0f = floor(fx);
  float ay = fy - y0f, ax = fx - x0f;
  int y0 = clamp(int(y0f), 0, p.H - 1), y1 = clamp(int(y0f) + 1, 0, p.H - 1);
  int x0 = clamp(int(x0f), 0, p.W - 1), x1 = clamp(int(x0f) + 1, 0, p.W - 1);
  int b = nc * p.H * p.W;
  float top = mix(x[b + y0 * p.W + x0], x[b + y0 * p.W + x1], ax);
  float bot = mix(x[b + y1 * p.W + x0], x[b + y1 * p.W + x1], ax);
  y[i] = mix(top, bot, ay);
}
