// Backward passes of the layers without weights, and a trainable fully connected layer; each a shader in
// shaders/*_grad*.comp (or a reuse of a forward shader) and a small class. Conventions for every record_*:
// gradients are overwritten, or added to when accumulate is true (a tensor that feeds several layers sums the
// gradients of all of them: record the first with accumulate = false, the others with true). All gradients
// are gathered per output cell: no float atomics, deterministic.
#pragma once
#include <memory>
#include <utility>
#include <vector>

#include "runtime/ops/gemm.h"
#include "runtime/ops/op_common.h"
#include "runtime/ops/pooling.h"

namespace dpod::vk::ops {

// dst (+)= alpha * src, elementwise (shaders/grad_accumulate.comp).
void record_accumulate(Sequence& seq, const Tensor& src, Tensor& dst, bool accumulate = true,
                       float alpha = 1.0f);

// ReLU: dx (+)= dy * [y > 0], y the forward's output (its input gives the same mask).
class ReluBackward {
 public:
  explicit ReluBackward(Device& device);
  void record(Sequence& seq, const Tensor& y, const Tensor& dy, Tensor& dx, bool accumulate = false) const;

 private:
  const ComputePipeline* pipeline_;
};

// Clip backward (shaders/clip_grad.comp): dx (+)= dy where the forward output lies strictly inside (lo, hi).
class ClipBackward {
 public:
  ClipBackward(Device& device, float lo, float hi);
  void record(Sequence& seq, const Tensor& y, const Tensor& dy, Tensor& dx, bool accumulate = false) const;

 private:
  float lo_, hi_;
  const ComputePipeline* pipeline_;
};

// Add (NumPy broadcasting): da = dy and db = dy, each summed over the axes it was broadcast along
// (shaders/reduce_broadcast.comp), or copied when it has the output's shape. Either gradient may be null.
class AddBackward {
 public:
  explicit AddBackward(Device& device);
  void record(Sequence& seq, const Tensor& dy, Tensor* da, Tensor* db, bool accumulate = false) const;
  void record_one(Sequence& seq, const Tensor& dy, Tensor& dx, bool accumulate) const;

 private:
  const ComputePipeline* reduce_;
};

// Global average pooling: dx[n,c,...] (+)= dy[n,c] / HW.
class GlobalAvgPoolBackward {
 public:
  explicit GlobalAvgPoolBackward(Device& device);
  void record(Sequence& seq, const Tensor& dy, Tensor& dx, bool accumulate = false) const;

 private:
  const ComputePipeline* pipeline_;
};

// Max pooling for training: the forward also stores the winning cell of each window (the first maximum), and
// the backward routes dy to it. The indices are kept in the object: one object per layer, and the backward
// uses those of the last recorded forward.
class MaxPool2dTrain {
 public:
  MaxPool2dTrain(Device& device, const MaxPoolParams& params);
  Shape output_shape(const Shape& input) const { return shape_.output_shape(input); }
  void record_forward(Sequence& seq, const Tensor& x, Tensor& y);
  void record_backward(Sequence& seq, const Tensor& dy, Tensor& dx, bool accumulate = false) const;

 private:
  struct Push {
    int32_t NC, H, W, OH, OW;  // the window, stride, pads and dilation: specialization constants
  };
  struct ScatterPush {
    int32_t NC, H, W, OH, OW, cy, cx;  // shaders/maxpool_scatter.comp: the output class (oy % RY, ox % RX)
  };
  Push push(const Shape& in) const;
  Device& device_;
  MaxPoolParams p_;
  MaxPool2d shape_;  // the forward layer, for its output-shape rules (ceil mode)
  std::unique_ptr<Buffer> indices_;
  std::vector<std::unique_ptr<Buffer>>
      retired_;  // outgrown index buffers that recorded sequences may still use
  Shape indexed_input_;
  const ComputePipeline* forward_;
  const ComputePipeline* scatter_;  // the backward: one dispatch per class of non-overlapping windows
  std::pair<int, int> scatter_classes_{1, 1};
};

// Bilinear resize (half_pixel, as ResizeBilinear, any scale): each input cell gathers the output cells that
// read it with the forward's weights.
class ResizeBilinearBackward {
 public:
  ResizeBilinearBackward(Device& device, float scale_h = 2.0f, float scale_w = 2.0f);
  // dy has the forward's output shape, dx its input shape.
  void record(Sequence& seq, const Tensor& dy, Tensor& dx, bool accumulate = false) const;

 private:
  float sh_, sw_;
  const ComputePipeline* pipeline_;
};

// Concatenation: each input's gradient is its slice of dy along the axis (null entries are skipped).
class ConcatBackward {
 public:
  ConcatBackward(Device& device, int axis = 1);
  void record(Sequence& seq, const Tensor& dy, const std::vector<Tensor*>& dxs,
              bool accumulate = false) const;
  // One accumulate flag per input (an input that also feeds other layers adds; a fresh one overwrites).
  // `needed` (optional, one per input): false skips that input's slice (a frozen prefix needs none).
  void record(Sequence& seq, const Tensor& dy, const std::vector<Tensor*>& dxs,
              const std::vector<bool>& accumulate, const std::vector<bool>* needed = nullptr) const;

 private:
  int axis_;
  const ComputePipeline* pipeline_;
};

// Fully connected layer with weights [out, in] (PyTorch's Linear) and bias [out] held by the caller:
//   forward y = x W^T + b over N x in (or N x in x 1 x 1);
//   backward dx = dy W, dW = dy^T x, db = sum_n dy (through Gemm and shaders/channel_sum.comp).
class FullyConnectedTrain {
 public:
  FullyConnectedTrain(Device& device, int in_features, int out_features);
  Shape output_shape(const Shape& input) const;
  void record_forward(Sequence& seq, const Tensor& x, const Tensor& w, const Tensor* b, Tensor& y) const;
  // Any of dx, dw, db may be null. With accumulate, dx and dw go through a scratch tensor and an add.
  void record_backward(Sequence& seq, const Tensor& x, const Tensor& dy, const Tensor& w, Tensor* dx,
                       Tensor* dw, Tensor* db, bool accumulate = false);

 private:
  Tensor& scratch(const Shape& s, int which);
  Device& device_;
  int in_, out_;
  Gemm forward_;  // x W^T + b
  Gemm dx_gemm_;  // dy W
  Gemm dw_gemm_;  // dy^T x
  std::unique_ptr<Tensor> scratch_[2];
};

}  // namespace dpod::vk::ops
