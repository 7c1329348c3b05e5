// Training a network Description on the device: every layer with its trainable form (runtime/ops *Train and
// *Backward classes), parameters and their gradients as device tensors, DPOD's three losses on the heads and
// Adam. The whole step (forward, losses, backward, update) is recorded once per batch shape and resubmitted;
// a step costs one submit plus three scalar readbacks.
#pragma once
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "runtime/network_file.h"
#include "runtime/ops/adam.h"
#include "runtime/sequence.h"
#include "runtime/tensor.h"

namespace dpod::train {

struct LossWeights {
  float mask = 1.0f, u = 1.0f, v = 1.0f;  // total = a L_mask + b L_u + c L_v
  float background = 0.1f;                // class weight of the background in L_mask
  // Smoothed U and V targets (ops::CrossEntropyParams::label_sigma, in classes; u wraps around): 0 = the
  // one-hot labels of the paper. The reported U and V losses are then the cross-entropy to the smoothed
  // targets, which is not 0 even for a perfect network.
  float uv_sigma = 0.0f;
  // 0: the U and V heads and losses run at every head pixel. M > 0: on at most M object pixels of the
  // batch (ops::record_select_pixels: all of them when there are at most M, else M spread evenly), which
  // gives the same losses and gradients as dense heads when the batch has at most M object pixels, in a
  // fraction of the time (the dense heads were 40% of a 160x128 step). The heads must be 1x1 convolutions.
  int uv_pixels = 0;
};

struct LossTerms {
  float mask = 0, u = 0, v = 0, total = 0;
};

class GraphTrainer {
 public:
  // The description's outputs must be the three heads (mask, u, v logits, as net::dpod_network makes).
  // Layers named in `frozen` (exact names or prefixes ending in '*') are not updated; layers named in
  // `lr_scales` (the same patterns) learn at that multiple of the learning rate.
  GraphTrainer(vk::Device& device, const net::Description& description, LossWeights weights = {},
               vk::ops::AdamParams adam = {}, std::vector<std::string> frozen = {},
               std::map<std::string, float> lr_scales = {});
  ~GraphTrainer();

  // Binds the batch tensors (image N x 3 x H x W in [0, 1]; mask, u, v N x 1 x H x W class values as floats,
  // at the image's resolution: they are sampled at the heads' resolution) and records the training step.
  // Bind again only when the tensors or their shapes change.
  void bind(const vk::Tensor& image, const vk::Tensor& mask, const vk::Tensor& u, const vk::Tensor& v);
  // One optimizer step on the bound tensors' current contents.
  LossTerms step();
  // Forward and losses only (no update), e.g. for validation.
  LossTerms evaluate();

  // The gradient of the total loss with respect to every parameter, as the last step() computed it (before
  // Adam's update): layer name -> parameter name ("weight", "bias", ...) -> values. For gradient checks.
  std::map<std::string, std::map<std::string, std::vector<float>>> gradients() const;

  int steps_done() const;
  // The current weights (batch-norm running statistics included) as a Description for inference or saving;
  // with optimizer = true also Adam's moments and step count (for resuming).
  net::Description export_description(bool optimizer = false) const;
  // Restores Adam's moments and step from a description exported with optimizer = true.
  void restore_optimizer(const net::Description& d);
  size_t parameter_count() const;
  size_t trained_parameter_count() const;  // those not in frozen layers
  // Device time of the last step per shader (requires profiling = true at bind), largest first.
  std::vector<std::pair<std::string, double>> profile() const;
  // The same per dispatch, with the bytes each bound (Sequence::timing_details).
  std::vector<vk::Sequence::Timing> profile_details() const;
  // 2 x the multiply-adds of each convolution's forward at the bound batch (its input and weight
  // gradients each do as many), by layer name: for GFLOP/s.
  std::map<std::string, double> conv_flops() const;
  void set_profiling(bool on) { profiling_ = on; }

 private:
  struct Node;
  struct Impl;
  std::unique_ptr<Impl> impl_;
  bool profiling_ = false;
};

}  // namespace dpod::train
