// Elementwise layers: ReLU (shaders/relu.comp), Clip (shaders/clip.comp), broadcasting Add with optional ReLU (shaders/add.comp),
// and inference batch normalization (shaders/batchnorm.comp).
#pragma once
#include <vector>

#include "runtime/ops/op_common.h"

namespace dpod::vk::ops {

class Relu {
 public:
  explicit Relu(Device& device);
  void record(Sequence& seq, const Tensor& input, Tensor& output) const;  // output may alias input

 private:
  const ComputePipeline* pipeline_;
};

// Clip (ONNX): y = min(max(x, lo), hi); lo = -inf or hi = +inf leave that side open.
class Clip {
 public:
  Clip(Device& device, float lo, float hi);
  void record(Sequence& seq, const Tensor& input, Tensor& output) const;  // output may alias input
  float lo() const { return lo_; }
  float hi() const { return hi_; }

 private:
  float lo_, hi_;
  const ComputePipeline* pipeline_;
};

class Add {
 public:
  explicit Add(Device& device, bool relu = false);
  // NumPy broadcasting of a and b (up to 6 axes).
  static Shape output_shape(const Shape& a, const Shape& b);
  void record(Sequence& seq, const Tensor& a, const Tensor& b, Tensor& output) const;

 private:
  bool relu_;
  const ComputePipeline* pipeline_;    // shaders/add.comp (broadcasting)
  const ComputePipeline* same_shape_;  // shaders/add_vec4.comp
};

class BatchNorm {
 public:
  BatchNorm(Device& device, const std::vector<float>& scale, const std::vector<float>& bias,
            const std::vector<float>& mean, const std::vector<float>& var, float epsilon);
  void record(Sequence& seq, const Tensor& input, Tensor& output) const;
  int channels() const { return channels_; }

 private:
  int channels_;
  float epsilon_;
  Buffer scale_, bias_, mean_, var_;
  const ComputePipeline* pipeline_;
};

}  // namespace dpod::vk::ops
