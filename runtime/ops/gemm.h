// General matrix multiply (shaders/gemm.comp), ONNX Gemm: Y = alpha * op(A) * op(B) + beta * C with
// optional transposes and C broadcast to M x N. A fully connected layer is Gemm with transB = 1
// (weights stored [out, in] as PyTorch's Linear).
#pragma once
#include <vector>

#include "runtime/ops/op_common.h"

namespace dpod::vk::ops {

struct GemmParams {
  bool trans_a = false, trans_b = false;
  float alpha = 1.0f, beta = 1.0f;
  bool relu = false;
};

class Gemm {
 public:
  Gemm(Device& device, const GemmParams& params = {});
  // A: 2-D, B: 2-D, C: null or any shape broadcastable to M x N (scalar, [N], [1,N], [M,1], [M,N]).
  Shape output_shape(const Shape& a, const Shape& b) const;
  void record(Sequence& seq, const Tensor& a, const Tensor& b, const Tensor* c, Tensor& y) const;
  static double flops(int64_t m, int64_t n, int64_t k) { return 2.0 * m * n * k; }

 private:
  GemmParams p_;
  bool subgroup_ = false;  // shaders/gemm_sg.comp instead of gemm.comp
  const ComputePipeline* pipeline_ = nullptr;
};

// Fully connected layer over N x in (or N x in x 1 x 1): y = x W^T + b, weights [out, in] held on the device.
class FullyConnected {
 public:
  FullyConnected(Device& device, int in_features, int out_features, const std::vector<float>& weight,
                 const std::vector<float>& bias, bool relu = false);
  Shape output_shape(const Shape& input) const;
  void record(Sequence& seq, const Tensor& input, Tensor& output) const;
  int in_features() const { return in_; }
  int out_features() const { return out_; }

 private:
  int in_, out_;
  Tensor weight_;
  Tensor bias_;
  bool has_bias_;
  Gemm gemm_;
};

}  // namespace dpod::vk::ops
