// 2-D convolution (shaders/conv2d.comp): ONNX Conv semantics with groups, stride, dilation and asymmetric
// padding, optional bias, optional fused ReLU or ReLU6; depthwise layers (groups == channels) use
// shaders/depthwise_conv.comp. Holds its weights on the device, packed for the shader.
#pragma once
#include <vector>

#include "runtime/ops/op_common.h"

namespace dpod::vk::ops {

struct Conv2dParams {
  int in_channels = 0, out_channels = 0;
  int kernel_h = 3, kernel_w = 3;
  int stride_h = 1, stride_w = 1;
  int pad_top = 0, pad_left = 0, pad_bottom = 0, pad_right = 0;
  int dilation_h = 1, dilation_w = 1;
  int groups = 1;
  bool relu = false;
  bool relu6 = false;  // fused Clip(0, 6) (MobileNet's ReLU6); takes precedence over relu
  // groups == in_channels == out_channels: shaders/depthwise_conv.comp (DPOD_CONV=plain: conv2d.comp)
  bool depthwise() const { return groups > 1 && groups == in_channels && groups == out_channels; }
};

// Throws naming `layer` when the parameters cannot describe a convolution (channels, groups, sizes).
void check_conv2d_params(const Conv2dParams& p, const char* layer);
// N x out x OH x OW of a convolution over `input` (NCHW); errors name `layer` and the shapes.
Shape conv2d_output_shape(const Conv2dParams& p, const Shape& input, const char* layer);

class Conv2d {
 public:
  // weight: OIHW (out, in/groups, kh, kw) as ONNX and PyTorch; bias: out_channels values or empty.
  Conv2d(Device& device, const Conv2dParams& params, const std::vector<float>& weight,
         const std::vector<float>& bias);
  // Weights supplied on the device later (training): record_pack() before record() in the same sequence.
  Conv2d(Device& device, const Conv2dParams& params, bool has_bias);
  Shape output_shape(const Shape& input) const;
  void record(Sequence& seq, const Tensor& input, Tensor& output) const;
  // Packs OIHW weights (and copies the bias) from device tensors into this layer (shaders/conv2d_pack.comp).
  // transpose_flip: `weight` belongs to the convolution this one is the input gradient of (stride 1, one
  // group): out x in of this layer = its in x out, kernels flipped.
  void record_pack(Sequence& seq, const Tensor& weight, const Tensor* bias, bool transpose_flip = false) const;
  const Conv2dParams& params() const { return p_; }
  bool uses_subgroup_variant() const { return subgroup_; }
  double flops(const Shape& input) const;  // 2 * multiply-adds

 private:
  Conv2dParams p_;
  int ocb_ = 16;
  int pxb_ = 4;
  uint32_t local_ = 64;  // invocations per workgroup
  bool subgroup_ = false;  // shaders/conv2d_sg.comp instead of conv2d.comp
  bool depthwise_ = false;  // shaders/depthwise_conv.comp (one channel per block, OCB = 1)
  bool wvec_ = false;      // conv2d_sg: weights loaded as vec4
  bool xvec_ = false;      // conv2d_sg: input rows loaded as vec4 (needs W % 4 == 0, checked per input)
  bool has_bias_ = false;
  Buffer weight_;
  Buffer bias_;
  const ComputePipeline* pipeline_ = nullptr;
  const ComputePipeline* pipeline_xvec_ = nullptr;  // for inputs with W % 4 == 0 when xvec_
  const ComputePipeline* pack_ = nullptr;
};

}  // namespace dpod::vk::ops
