#include "runtime/ops/loss.h"

#include <algorithm>
#include <climits>
#include <string>

namespace dpod::vk::ops {
namespace {
constexpr uint32_t kReduceLocal = 256;  // one workgroup sums every pixel; at most the shader's kMaxLocal

struct PixelPush {
  int32_t N, C, P, ignore_index, has_weights, flag, circular;
  float sigma;
};
struct GradPush {
  int32_t N, C, P, ignore_index, has_weights, accumulate;
  float grad_scale;
  int32_t circular;
  float sigma;
};
// No label is INT_MIN by accident: the "no ignore_index" sentinel (labels outside [0, C) never count anyway).
int32_t ignore_value(const CrossEntropyParams& p) {
  return p.ignore_index.value_or(INT32_MIN);
}
}  // namespace

std::vector<float> mask_class_weights(int num_classes, float background_weight) {
  check_shape(num_classes >= 1, "mask_class_weights", "needs at least one class");
  std::vector<float> w(static_cast<size_t>(num_classes), 1.0f);
  w[0] = background_weight;
  return w;
}

void upload_labels(Tensor& labels, const std::vector<int32_t>& values) {
  check_shape(static_cast<int64_t>(values.size()) == labels.numel(), "upload_labels",
              std::to_string(values.size()) + " labels for a tensor " + labels.shape().str());
  labels.buffer().write(values.data(), values.size() * 4);
}

std::vector<int32_t> download_labels(const Tensor& labels) {
  std::vector<int32_t> v(static_cast<size_t>(labels.numel()));
  labels.buffer().read(v.data(), v.size() * 4);
  return v;
}

void record_mask_labels(Sequence& seq, const Tensor& labels, const Tensor& mask, int32_t ignore_index,
                        Tensor& out) {
  check_shape(labels.numel() == mask.numel() && labels.numel() == out.numel(), "MaskLabels",
              "labels " + labels.shape().str() + ", mask " + mask.shape().str() + " and output " +
                  out.shape().str() + " differ in size");
  int32_t p[2] = {to_i32(labels.numel(), "MaskLabels size"), ignore_index};
  const auto& pl = labels.device().pipeline("mask_labels.comp", 3, sizeof(p), {kLocal1D, 1, 1});
  seq.dispatch_linear(pl, {&labels.buffer(), &mask.buffer(), &out.buffer()}, p, sizeof(p), p[0]);
}

SoftmaxCrossEntropy::SoftmaxCrossEntropy(Device& device, int num_classes, CrossEntropyParams params)
    : device_(device),
      classes_(num_classes),
      p_(std::move(params)),
      weights_(device, std::max<size_t>(p_.class_weights.size(), 1) * 4),
      stats_(device, 16),
      dummy_(std::make_unique<Buffer>(device, 4)),
      pixel_(&device.pipeline("sce_pixel.comp", 6, sizeof(PixelPush), {8, 8, 1})),
      reduce_(&device.pipeline("sce_reduce.comp", 4, 8, {kReduceLocal, 1, 1})),
      grad_(&device.pipeline("sce_grad.comp", 5, sizeof(GradPush), {8, 8, 1})) {
  check_shape(num_classes >= 1, "SoftmaxCrossEntropy", "needs at least one class");
  check_shape(p_.class_weights.empty() || static_cast<int>(p_.class_weights.size()) == num_classes,
              "SoftmaxCrossEntropy",
              std::to_string(p_.class_weights.size()) + " class weights for " + std::to_string(num_classes) +
                  " classes");
  check_shape(p_.label_sigma >= 0 && p_.label_sigma <= 64, "SoftmaxCrossEntropy",
              "label_sigma must be in [0, 64], got " + std::to_string(p_.label_sigma));
  if (!p_.class_weights.empty()) weights_.write(p_.class_weights.data(), p_.class_weights.size() * 4);
}

Shape SoftmaxCrossEntropy::loss_shape(const Shape& logits) const {
  if (p_.reduction != Reduction::kNone) return Shape{1};
  std::vector<int64_t> d = logits.dims;
  d.erase(d.begin() + 1);
  return Shape(d);
}

SoftmaxCrossEntropy::Dims SoftmaxCrossEntropy::dims(const Tensor& logits, const Tensor& labels) const {
  const Shape& s = logits.shape();
  check_shape(s.rank() >= 2 && s.dims[1] == classes_, "SoftmaxCrossEntropy",
              "logits " + s.str() + " do not have " + std::to_string(classes_) + " classes on axis 1");
  int64_t pixels = 1;
  for (size_t i = 2; i < s.rank(); ++i) pixels *= s.dims[i];
  check_shape(labels.numel() == s.dims[0] * pixels, "SoftmaxCrossEntropy",
              "labels " + labels.shape().str() + " do not match logits " + s.str());
  // The per-pixel loops are over (pixel, n) workgroups of 8 x 8.
  check_shape(s.dims[0] <= 65535 * 8, "SoftmaxCrossEntropy", "batch too large");
  return Dims{to_i32(s.dims[0], "N"), classes_, to_i32(pixels, "pixels")};
}

void SoftmaxCrossEntropy::ensure_scratch(int64_t pixels) {
  const uint64_t bytes = static_cast<uint64_t>(std::max<int64_t>(pixels, 1)) * 4;
  if (pixel_loss_ && pixel_loss_->size() >= bytes) return;
  if (pixel_loss_) retired_.push_back(std::move(pixel_loss_));
  if (pixel_weight_) retired_.push_back(std::move(pixel_weight_));
  pixel_loss_ = std::make_unique<Buffer>(device_, bytes);
  pixel_weight_ = std::make_unique<Buffer>(device_, bytes);
}

void SoftmaxCrossEntropy::record_forward(Sequence& seq, const Tensor& logits, const Tensor& labels,
                                         Tensor& loss, Tensor* log_prob) {
  Dims d = dims(logits, labels);
  to_i32(logits.numel(), "SoftmaxCrossEntropy size");
  check_output(loss, loss_shape(logits.shape()), "SoftmaxCrossEntropy (loss)");
  if (log_prob) check_output(*log_prob, logits.shape(), "SoftmaxCrossEntropy (log_prob)");
  const int64_t pixels = static_cast<int64_t>(d.N) * d.P;
  ensure_scratch(pixels);
  const bool none = p_.reduction == Reduction::kNone;
  // For kNone the per-pixel losses go straight to the output; the reduction still runs for the gradient
  // factor.
  const Buffer& per_pixel = none ? loss.buffer() : *pixel_loss_;
  PixelPush pp{d.N,
               d.C,
               d.P,
               ignore_value(p_),
               p_.class_weights.empty() ? 0 : 1,
               log_prob ? 1 : 0,
               p_.circular ? 1 : 0,
               p_.label_sigma};
  seq.dispatch(*pixel_,
               {&logits.buffer(), &labels.buffer(), &weights_, &per_pixel, pixel_weight_.get(),
                log_prob ? &log_prob->buffer() : dummy_.get()},
               &pp, sizeof(pp), groups_for(d.P, 8), groups_for(d.N, 8), 1);
  int32_t rp[2] = {to_i32(pixels, "pixels"), p_.reduction == Reduction::kMean ? 1 : 0};
  seq.dispatch(*reduce_, {&per_pixel, pixel_weight_.get(), none ? dummy_.get() : &loss.buffer(), &stats_}, rp,
               sizeof(rp), 1);
  forward_recorded_ = true;
}

void SoftmaxCrossEntropy::record_backward(Sequence& seq, const Tensor& logits, const Tensor& labels,
                                          Tensor& dlogits, float grad_scale, bool accumulate) {
  check_shape(forward_recorded_, "SoftmaxCrossEntropy", "backward recorded before any forward");
  Dims d = dims(logits, labels);
  check_output(dlogits, logits.shape(), "SoftmaxCrossEntropy (dlogits)");
  GradPush gp{d.N,
              d.C,
              d.P,
              ignore_value(p_),
              p_.class_weights.empty() ? 0 : 1,
              accumulate ? 1 : 0,
              grad_scale,
              p_.circular ? 1 : 0,
              p_.label_sigma};
  seq.dispatch(*grad_, {&logits.buffer(), &labels.buffer(), &weights_, &stats_, &dlogits.buffer()}, &gp,
               sizeof(gp), groups_for(d.P, 8), groups_for(d.N, 8), 1);
}

}  // namespace dpod::vk::ops
