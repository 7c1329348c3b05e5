#version 450
#extension GL_GOOGLE_include_directive : require
// Packs OIHW weights from a tensor into the layout conv2d.comp and conv2d_sg.comp read,
// [group][oc_block][ic][ky][kx][OCB], zeros past each group's last channel. Used in training, where the
// optimizer updates the OIHW weights every step (one small dispatch per layer and step).
// transpose = 1 packs the weights of the transposed convolution instead (the input gradient of a stride-1,
// one-group convolution): W'[c][k][ky][kx] = W[k][c][KH-1-ky][KW-1-kx], the source W being Kg' x Cg'
// (the packed convolution's in x out).
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
#include "linear_index.glsl"
layout(std430, binding = 0) readonly buffer Source { float src[]; };
layout(std430, binding = 1) writeonly buffer Packed { float dst[]; };
layout(push_constant) uniform Params { int total, Cg, Kg, KHW, OCB, nblocks, transpose; } p;

void main() {
  int i = linear_index();
  if (i >= p.total) return;
  int lane = i % p.OCB;
  int rest = i / p.OCB;
  int s = rest % p.KHW;
  rest /= p.KHW;
  int ic = rest % p.Cg;
  rest /= p.Cg;
  int blk = rest % p.nblocks;
  int g = rest / p.nblocks;
  int kl = blk * p.OCB + lane;
  float v = 0.0;
  if (kl < p.Kg) {
    int k = g * p.Kg + kl;
    v = p.transpose != 0 ? src[(ic * p.Kg + k) * p.KHW + (p.KHW - 1 - s)] : src[(k * p.Cg + ic) * p.KHW + s];
  }
  dst[i] = v;
}
