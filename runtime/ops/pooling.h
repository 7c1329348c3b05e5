// Pooling layers: 2-D max pooling (shaders/maxpool.comp), 2-D average pooling (shaders/avgpool.comp) and
// global average pooling
// (shaders/global_avgpool.comp).
#pragma once
#include "runtime/ops/op_common.h"

namespace dpod::vk::ops {

struct MaxPoolParams {
  int kernel_h = 2, kernel_w = 2;
  int stride_h = 2, stride_w = 2;
  int pad_top = 0, pad_left = 0, pad_bottom = 0, pad_right = 0;
  int dilation_h = 1, dilation_w = 1;
  bool ceil_mode = false;
};

class MaxPool2d {
 public:
  MaxPool2d(Device& device, const MaxPoolParams& params);
  Shape output_shape(const Shape& input) const;
  void record(Sequence& seq, const Tensor& input, Tensor& output) const;
  const MaxPoolParams& params() const { return p_; }

 private:
  MaxPoolParams p_;
  const ComputePipeline* pipeline_;
};

struct AvgPoolParams {
  MaxPoolParams pool;              // window, stride, padding, ceil mode (dilation must be 1)
  bool count_include_pad = false;  // ONNX AveragePool's count_include_pad
};

class AvgPool2d {
 public:
  AvgPool2d(Device& device, const AvgPoolParams& params);
  Shape output_shape(const Shape& input) const;
  void record(Sequence& seq, const Tensor& input, Tensor& output) const;

 private:
  AvgPoolParams p_;
  const ComputePipeline* pipeline_;
};

class GlobalAvgPool {
 public:
  explicit GlobalAvgPool(Device& device);
  static Shape output_shape(const Shape& input);  // N x C x 1 x 1
  void record(Sequence& seq, const Tensor& input, Tensor& output) const;

 private:
  const ComputePipeline* pipeline_;
};

}  // namespace dpod::vk::ops
