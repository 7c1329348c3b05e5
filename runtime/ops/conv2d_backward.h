// Convolution for training: a forward that reads plain OIHW weights from a Tensor (updated in place by the
// optimizer, so they cannot be packed once as Conv2d's are) and the three gradients, each one shader in
// the plain path (DPOD_TRAIN_PLAIN=1; the fast paths are below):
// input (shaders/conv2d_grad_input.comp), weight (shaders/conv2d_grad_weight.comp) and bias
// (shaders/channel_sum.comp). Any kernel, stride, padding, dilation and groups; no fused ReLU (use Relu and
// ReluBackward, whose backward needs the activation). All gradients gather (no atomics) and are
// deterministic.
#pragma once
#include "runtime/ops/conv2d.h"
#include "runtime/ops/op_common.h"

#include <memory>
#include <vector>

namespace dpod::vk::ops {

class Conv2dTrain {
 public:
  // params.relu must be false; weight tensors are OIHW (out, in/groups, kh, kw), bias [out].
  Conv2dTrain(Device& device, const Conv2dParams& params);
  Shape output_shape(const Shape& input) const;
  Shape weight_shape() const;
  const Conv2dParams& params() const { return p_; }

  // y = conv(x, w) + b; bias may be null.
  void record_forward(Sequence& seq, const Tensor& x, const Tensor& w, const Tensor* bias, Tensor& y) const;
  // Each gradient overwrites its output, or adds to it when accumulate is true (a tensor that feeds
  // several layers sums their gradients).
  void record_input_grad(Sequence& seq, const Tensor& dy, const Tensor& w, Tensor& dx,
                         bool accumulate = false) const;
  void record_weight_grad(Sequence& seq, const Tensor& x, const Tensor& dy, Tensor& dw,
                          bool accumulate = false) const;
  void record_bias_grad(Sequence& seq, const Tensor& dy, Tensor& db, bool accumulate = false) const;
  // Scratch tensors held, in use and retired (for tests: one per slot and input shape seen, however often
  // the shapes alternate).
  size_t scratch_tensors() const;

 private:
  struct Push {
    int32_t N, C, H, W, K, OH, OW, kh, kw, sh, sw, ph, pw, dh, dw, groups, flag;
  };
  struct ZeroInsertPush {
    int32_t NC, H, W, OH, OW;
  };
  Push push(const Shape& x, int32_t flag) const;
  void check_x(const Tensor& x) const;
  const Tensor& record_zero_insert(Sequence& seq, const Tensor& dy, const Shape& x) const;
  void replace_if_other_shape(std::unique_ptr<Tensor>& t, Device& device, const Shape& shape) const;

  Conv2dParams p_;
  // Fast paths through the inference convolution (weights repacked from the tensor each step): the forward,
  // and the input gradient of one-group layers as the stride-1 convolution with transposed, flipped weights
  // (of dy with zeros inserted, shaders/zero_insert.comp, where the layer is strided).
  std::unique_ptr<Conv2d> fast_forward_, fast_input_grad_;
  const ComputePipeline* zero_insert_ = nullptr;
  mutable std::unique_ptr<Tensor> scratch_;               // input gradient to be added to an existing one
  mutable std::unique_ptr<Tensor> spread_;                // dy with zeros inserted
  // Replaced scratch tensors with the slot they came from (replace_if_other_shape).
  struct Retired {
    const std::unique_ptr<Tensor>* slot;
    std::unique_ptr<Tensor> tensor;
  };
  mutable std::vector<Retired> retired_;
  Buffer dummy_bias_;
  const ComputePipeline* forward_;
  const ComputePipeline* grad_input_;
  const ComputePipeline* grad_weight_;
  const ComputePipeline* grad_weight_sg_ = nullptr;         // shaders/conv2d_grad_weight_sg.comp (one group)
  bool depthwise_grad_input_ = false;                       // shaders/depthwise_grad_input.comp
  const ComputePipeline* depthwise_grad_weight_ = nullptr;  // shaders/depthwise_grad_weight.comp
  const ComputePipeline* depthwise_grad_weight_small_ = nullptr;  // ... in workgroups of 16-32
};

// Records out[c] (+)= alpha * sum over n and the spatial axes of x[n, c, ...] (shaders/channel_sum.comp): the
// bias gradient of a convolution (x = dy, N x K x OH x OW) or a fully connected layer (N x out).
void record_channel_sum(Sequence& seq, const Tensor& x, Tensor& out, bool accumulate, float alpha = 1.0f);

}  // namespace dpod::vk::ops
