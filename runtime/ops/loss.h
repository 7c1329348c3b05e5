// Losses for training DPOD's heads: per-pixel softmax cross-entropy over channels, as ONNX's
// SoftmaxCrossEntropyLoss (logits [N, C, d1, ...] or [N, C], integer labels [N, d1, ...], optional class
// weights [C], optional ignore_index, reduction none / sum / mean where mean is the weighted mean
// sum(w[y_i] l_i) / sum(w[y_i])), with the gradient w.r.t. the logits.
//   - mask head: class weights with the background (class 0) down-weighted: mask_class_weights();
//   - U and V heads: 256 classes counted only on object pixels: labels outside the object set to
//     ignore_index with record_mask_labels().
// Labels are int32 held in a Tensor's buffer (upload with upload_labels()). Labels outside [0, C) that are
// not ignore_index are treated as ignored (ONNX leaves them undefined) so that no shader reads out of bounds.
#pragma once
#include <cstdint>
#include <memory>
#include <optional>
#include <vector>

#include "runtime/ops/op_common.h"

namespace dpod::vk::ops {

enum class Reduction { kNone, kSum, kMean };

struct CrossEntropyParams {
  Reduction reduction = Reduction::kMean;
  std::optional<int32_t> ignore_index;  // pixels with this label do not count
  std::vector<float> class_weights;     // empty: every class weighs 1
  // Smoothed targets (shaders/soft_target.glsl): a discrete Gaussian of this sigma (in classes) around the
  // label instead of the one-hot label; `circular` wraps it around (class C-1 next to class 0). 0 = ONNX.
  float label_sigma = 0;
  bool circular = false;
};

// {background_weight, 1, 1, ...}: DPOD's mask loss down-weights the (dominant) background class.
std::vector<float> mask_class_weights(int num_classes, float background_weight);

void upload_labels(Tensor& labels, const std::vector<int32_t>& values);
std::vector<int32_t> download_labels(const Tensor& labels);

// out = mask != 0 ? labels : ignore_index, elementwise over int32 tensors of one size
// (shaders/mask_labels.comp).
void record_mask_labels(Sequence& seq, const Tensor& labels, const Tensor& mask, int32_t ignore_index,
                        Tensor& out);

class SoftmaxCrossEntropy {
 public:
  SoftmaxCrossEntropy(Device& device, int num_classes, CrossEntropyParams params = {});
  // The loss tensor's shape: [N, d1, ...] for kNone, a single value otherwise.
  Shape loss_shape(const Shape& logits) const;

  // loss: the reduced loss (one value) or the per-pixel weighted loss (kNone). log_prob, when not null, gets
  // log_softmax(logits) with the logits' shape (ONNX's second output).
  void record_forward(Sequence& seq, const Tensor& logits, const Tensor& labels, Tensor& loss,
                      Tensor* log_prob = nullptr);
  // dlogits (+)= grad_scale * d(loss)/d(logits), for the loss of the last recorded forward (it needs the
  // forward's sum of weights for kMean). For kNone it is the gradient of sum(loss). grad_scale weighs this
  // loss in a sum of losses.
  void record_backward(Sequence& seq, const Tensor& logits, const Tensor& labels, Tensor& dlogits,
                       float grad_scale = 1.0f, bool accumulate = false);
  const CrossEntropyParams& params() const { return p_; }

 private:
  struct Dims {
    int32_t N, C, P;
  };
  Dims dims(const Tensor& logits, const Tensor& labels) const;
  void ensure_scratch(int64_t pixels);

  Device& device_;
  int classes_;
  CrossEntropyParams p_;
  Buffer weights_;
  Buffer stats_;  // sum(w l), sum(w), gradient factor
  std::unique_ptr<Buffer> pixel_loss_, pixel_weight_, dummy_;
  std::vector<std::unique_ptr<Buffer>> retired_;  // outgrown scratch that recorded sequences may still use
  bool forward_recorded_ = false;
  const ComputePipeline* pixel_;
  const ComputePipeline* reduce_;
  const ComputePipeline* grad_;
};

}  // namespace dpod::vk::ops
