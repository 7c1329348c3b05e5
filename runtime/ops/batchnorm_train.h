// Batch normalization in training mode (batch statistics) and its backward, per channel of N x C x spatial:
//   forward:  y = (x - mean_B) / sqrt(var_B + eps) * gamma + beta, with the batch mean and biased variance
//             (shaders/bn_stats.comp, then the inference shader batchnorm.comp with the batch statistics);
//             running_mean/var updated as PyTorch's BatchNorm2d: r = (1 - momentum) r + momentum * batch,
//             with the unbiased batch variance for running_var (momentum 0.1 by default; ONNX's momentum
//             attribute is the complement, 1 - momentum).
//   backward: dgamma, dbeta (shaders/bn_grad_reduce.comp) and dx through the batch statistics
//             (shaders/bn_grad_input.comp).
// The batch statistics are kept in the object between forward and backward: use one object per layer.
#pragma once
#include "runtime/ops/op_common.h"

namespace dpod::vk::ops {

class BatchNormTrain {
 public:
  BatchNormTrain(Device& device, int channels, float epsilon = 1e-5f, float momentum = 0.1f);
  int channels() const { return channels_; }

  // gamma, beta, running_mean, running_var: `channels` values each. update_running = false leaves the
  // running statistics untouched (e.g. for a gradient check that runs the forward many times).
  void record_forward(Sequence& seq, const Tensor& x, const Tensor& gamma, const Tensor& beta,
                      Tensor& running_mean, Tensor& running_var, Tensor& y, bool update_running = true) const;
  // Needs the x of the last recorded forward (its statistics are in the object). dx, dgamma and dbeta are
  // overwritten, or added to when accumulate is true.
  // Evaluation mode: y normalized by the running statistics (as the inference BatchNorm, the same shader).
  void record_inference(Sequence& seq, const Tensor& x, const Tensor& gamma, const Tensor& beta,
                        const Tensor& running_mean, const Tensor& running_var, Tensor& y, float eps) const;
  void record_backward(Sequence& seq, const Tensor& x, const Tensor& dy, const Tensor& gamma, Tensor& dx,
                       Tensor& dgamma, Tensor& dbeta, bool accumulate = false) const;

  // The batch statistics of the last forward (mean, biased variance), for tests.
  const Tensor& batch_mean() const { return mean_; }
  const Tensor& batch_var() const { return var_; }

 private:
  void check_input(const Tensor& x, const char* what) const;

  int channels_;
  float eps_, momentum_;
  Tensor mean_, var_, sums_;
  const ComputePipeline* stats_;
  const ComputePipeline* stats4_;
  const ComputePipeline* normalize_;
  const ComputePipeline* normalize4_;  // planes of whole vec4s
  const ComputePipeline* grad_reduce_;
  const ComputePipeline* grad_reduce4_;
  const ComputePipeline* grad_input_;
  const ComputePipeline* grad_input4_;
};

}  // namespace dpod::vk::ops
