// Adam optimizer on the device (shaders/adam.comp), as torch.optim.Adam with its defaults for DPOD:
// lr 3e-4, betas (0.9, 0.999), eps 1e-8, weight_decay 3e-5 applied as L2 regularization (wd * param added
// to the gradient before the moments, torch.optim.Adam's weight_decay; not AdamW's decoupled decay), bias
// correction with a step counter. Each parameter tensor has its own first and second moments on the device.
//
// Usage: add() every parameter with its gradient, record() the update into the training step's sequence
// once, then call next_step() before every submit: the step-dependent factors (lr / (1 - b1^t) and
// 1 / sqrt(1 - b2^t)) live in a small device buffer that next_step() rewrites, so the recorded sequence is
// reused unchanged. Frozen parameters are skipped by record() (change freezing before recording).
#pragma once
#include <vector>

#include "runtime/ops/op_common.h"

namespace dpod::vk::ops {

struct AdamParams {
  float lr = 3e-4f;
  float beta1 = 0.9f, beta2 = 0.999f;
  float eps = 1e-8f;
  float weight_decay = 3e-5f;
};

class Adam {
 public:
  Adam(Device& device, AdamParams params = {});
  // Registers a parameter and its gradient (same element count); both must outlive the optimizer's use.
  // Returns its index. Moments start at zero. lr_scale multiplies the learning rate for this parameter alone
  // (dpod train --head-lr-scale: Adam moves each weight by about lr per step at most, which may hold back
  // weights that must grow far from a small initialisation; on the demo model it did not help, see
  // docs/ARCHITECTURE.md).
  int add(Tensor& param, const Tensor& grad, bool frozen = false, float lr_scale = 1.0f);
  void set_frozen(int index, bool frozen);
  bool frozen(int index) const { return slots_.at(static_cast<size_t>(index)).frozen; }
  size_t size() const { return slots_.size(); }

  // Records the update of every parameter that is not frozen.
  void record(Sequence& seq) const;
  // Advances the step counter t (starting at 1) and writes its bias-correction factors; call once before
  // each submit of a sequence holding record().
  void next_step();
  int step() const { return step_; }
  void set_lr(float lr) { p_.lr = lr; }
  const AdamParams& params() const { return p_; }
  // The moments of parameter `index` (for tests and checkpoints).
  const Tensor& first_moment(int index) const { return slots_.at(static_cast<size_t>(index)).m; }
  const Tensor& second_moment(int index) const { return slots_.at(static_cast<size_t>(index)).v; }

 private:
  struct Slot {
    Tensor* param;
    const Tensor* grad;
    Tensor m, v;
    bool frozen;
    float lr_scale;
  };
  Device& device_;
  AdamParams p_;
  std::vector<Slot> slots_;
  Buffer factors_;
  int step_ = 0;
  const ComputePipeline* pipeline_;
};

}  // namespace dpod::vk::ops
