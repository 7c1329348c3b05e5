#include "runtime/ops/adam.h"

#include <cmath>
#include <string>

namespace dpod::vk::ops {
namespace {
struct AdamPush {
  int32_t total;
  float beta1, beta2, eps, weight_decay, lr_scale;
};
}  // namespace

Adam::Adam(Device& device, AdamParams params)
    : device_(device),
      p_(params),
      factors_(device, 8),
      pipeline_(&device.pipeline("adam.comp", 5, sizeof(AdamPush), {kLocal1D, 1, 1})) {
  check_shape(p_.lr >= 0 && p_.beta1 >= 0 && p_.beta1 < 1 && p_.beta2 >= 0 && p_.beta2 < 1 && p_.eps > 0 &&
                  p_.weight_decay >= 0,
              "Adam", "needs lr >= 0, betas in [0, 1), eps > 0, weight_decay >= 0");
  const float zero[2] = {0.0f, 1.0f};  // a step recorded before next_step() changes nothing
  factors_.write(zero, sizeof(zero));
}

int Adam::add(Tensor& param, const Tensor& grad, bool frozen, float lr_scale) {
  check_shape(lr_scale >= 0 && std::isfinite(lr_scale), "Adam", "lr_scale must be finite and >= 0");
  check_shape(param.numel() == grad.numel(), "Adam",
              "parameter " + param.shape().str() + " and gradient " + grad.shape().str() + " differ in size");
  to_i32(param.numel(), "Adam parameter size");
  Slot s{&param, &grad, Tensor(device_, param.shape()), Tensor(device_, param.shape()), frozen, lr_scale};
  s.m.buffer().fill_zero();
  s.v.buffer().fill_zero();
  slots_.push_back(std::move(s));
  return static_cast<int>(slots_.size() - 1);
}

void Adam::set_frozen(int index, bool frozen) {
  check_shape(index >= 0 && static_cast<size_t>(index) < slots_.size(), "Adam",
              "no parameter " + std::to_string(index));
  slots_[static_cast<size_t>(index)].frozen = frozen;
}

void Adam::record(Sequence& seq) const {
  for (const Slot& s : slots_) {
    if (s.frozen) continue;
    AdamPush p{to_i32(s.param->numel(), "size"), p_.beta1, p_.beta2, p_.eps, p_.weight_decay, s.lr_scale};
    seq.dispatch_linear(*pipeline_,
                        {&s.param->buffer(), &s.grad->buffer(), &s.m.buffer(), &s.v.buffer(), &factors_}, &p,
                        sizeof(p), p.total);
  }
}

void Adam::next_step() {
  ++step_;
  // Bias corrections in double: 1 - 0.999^t is 1e-3 at t = 1 and loses digits in float.
  const double bc1 = 1.0 - std::pow(static_cast<double>(p_.beta1), step_);
  const double bc2 = 1.0 - std::pow(static_cast<double>(p_.beta2), step_);
  const float f[2] = {static_cast<float>(p_.lr / bc1), static_cast<float>(1.0 / std::sqrt(bc2))};
  factors_.write(f, sizeof(f));
}

}  // namespace dpod::vk::ops
