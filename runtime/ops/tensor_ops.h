// Layers that move data along axes: bilinear resize (shaders/resize_bilinear.comp, the decoders' upsampling
// by 2), concatenation (shaders/concat.comp), softmax and argmax over one axis (shaders/softmax.comp,
// shaders/argmax.comp; over channels for the network's heads).
#pragma once
#include <vector>

#include "runtime/ops/op_common.h"

namespace dpod::vk::ops {

// A tensor seen as [outer][axis][inner] around one axis.
struct AxisSplit {
  int64_t outer = 1, axis = 1, inner = 1;
};
AxisSplit split_at(const Shape& s, int axis);  // axis may be negative (from the end)
int normalize_axis(int axis, size_t rank, const char* layer);

class ResizeBilinear {
 public:
  ResizeBilinear(Device& device, float scale_h = 2.0f, float scale_w = 2.0f);
  Shape output_shape(const Shape& input) const;  // floor(H * scale), floor(W * scale)
  void record(Sequence& seq, const Tensor& input, Tensor& output) const;

 private:
  float sh_, sw_;
  const ComputePipeline* pipeline_;
};

class Concat {
 public:
  Concat(Device& device, int axis = 1);
  Shape output_shape(const std::vector<Shape>& inputs) const;
  void record(Sequence& seq, const std::vector<const Tensor*>& inputs, Tensor& output) const;

 private:
  int axis_;
  const ComputePipeline* pipeline_;
};

class Softmax {
 public:
  Softmax(Device& device, int axis = 1);
  void record(Sequence& seq, const Tensor& input, Tensor& output) const;

 private:
  int axis_;
  const ComputePipeline* pipeline_;
};

// Output holds int32 indices (read them with download_indices); keepdims only changes the shape.
class Argmax {
 public:
  Argmax(Device& device, int axis = 1, bool keepdims = true, bool select_last_index = false);
  Shape output_shape(const Shape& input) const;
  void record(Sequence& seq, const Tensor& input, Tensor& output) const;
  static std::vector<int32_t> download_indices(const Tensor& t);

 private:
  int axis_;
  bool keepdims_, select_last_;
  const ComputePipeline* pipeline_;
};

}  // namespace dpod::vk::ops
