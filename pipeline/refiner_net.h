// The DPOD refiner's network (Zakharov et al. 2019, sec. 3.3) and the device graph that trains and runs it.
//
// refiner_network() builds the architecture as a Description from the ResNet building blocks of
// pipeline/architectures: two parallel branches (stem conv 7x7/2 + max pool + the first residual stage), one
// for the image crop around the current estimate and one for the rendering at that estimate; their feature
// difference goes through the next residual block and global pooling into three heads of two fully
// connected layers each (the rotation head, by default, reads the block's map before pooling instead). The
// heads output corrections, and the last layer of each starts at zero, so the untrained network returns its
// input pose exactly (pipeline/refiner.h turns the outputs into a pose).
//
// PoseGraph runs such a Description on the device. Unlike train::GraphTrainer (one image input, the
// correspondence losses fixed in it) it has several inputs, the caller supplies the gradients of the
// outputs (the refiner's loss is computed on the host in double precision from a handful of floats per
// sample), and it also runs in inference mode (batch normalization with the running statistics).
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "runtime/network_file.h"
#include "runtime/ops/adam.h"
#include "runtime/tensor.h"

namespace dpod::net {

struct RefinerNetConfig {
  int crop = 64;        // input side (pixels) of the image crop and the rendering
  int width_base = 32;  // channels of the first stage (the next residual block has twice as many)
  int hidden = 256;     // units of each head's first fully connected layer
  // How the "rot" outputs correct the rotation (pose/refine_pose.h): "delta" (a turn about the object's
  // centre, camera axes; new refiners) or "absolute" (added to q0; files written before "delta" existed
  // have no such key and load as this).
  std::string rotation = "delta";
  // What the rotation head reads: "spatial" (the trunk's map max-pooled to 4 x 4, a 1x1 convolution, and
  // flattened; new refiners, crop a multiple of 32) or "pooled" (the globally pooled features, as the other
  // heads; older files).
  // Global pooling keeps a shift of the whole object (the x-y and z heads) but sums away a turn, whose
  // local shifts change direction around the centre.
  std::string rotation_input = "spatial";
  nlohmann::json to_json() const;
  static RefinerNetConfig from_json(const nlohmann::json& j);
};

// Inputs: "image" and "render" N x 3 x crop x crop in [0, 1]; "q0" N x 4, the initial rotation as a unit
// quaternion (w, x, y, z); "p0" N x 2, the initial object centre's ray (X/Z, Y/Z).
// Outputs, in order: "rot" N x 4 (a quaternion correction, as config.rotation says), "z" N x 1 (log of the
// depth ratio), "xy" N x 2 (shift of the projected centre in crop sides). The rotation head sees q0 in both
// layers, the x-y head p0 and the refined z in both layers.
Description refiner_network(const RefinerNetConfig& config, uint32_t seed = 1);

// The same refiner with both branches copies of an imported encoder (runtime/onnx_import.h), frozen, up to
// its stride-4 feature map (`tap`; "" = found by stride as find_taps does), each behind the encoder's input
// convention: the photo and the rendering seen through ImageNet features, as in the paper. The trunk reads
// their difference. metadata: "encoder_tap", "encoder_input", "frozen" (the copies' layers).
Description refiner_network_on_encoder(const Description& encoder, const RefinerNetConfig& config,
                                       const std::string& tap = "", uint32_t seed = 1);

}  // namespace dpod::net

namespace dpod::train {

class PoseGraph {
 public:
  // Layer types: input, conv2d (no fused ReLU), batchnorm, relu, maxpool, add, sub, global_avgpool,
  // concat (axis 1), fc. Inputs have a batch dimension of -1 in their "shape" parameter.
  PoseGraph(vk::Device& device, const net::Description& description, vk::ops::AdamParams adam = {});
  ~PoseGraph();

  // Allocates every tensor for batch size `batch` and records the sequences (again only when it changes).
  void bind(int batch);
  int batch() const { return batch_; }
  // The input tensors (fill them with upload()), the outputs and the outputs' gradients (upload them
  // between forward(true) and backward_update()), in the description's order.
  vk::Tensor& input(const std::string& name);
  const vk::Tensor& output(size_t k) const;
  vk::Tensor& output_grad(size_t k);
  size_t output_count() const;

  // training = true: batch statistics, running statistics updated; false: the running statistics.
  void forward(bool training);
  // Back-propagates the output gradients through the graph of the last forward(true) and takes an Adam
  // step.
  void backward_update();

  int steps_done() const;
  size_t parameter_count() const;
  size_t trained_parameter_count() const;  // those not in frozen layers
  // A parameter of a layer ("weight", "bias", "scale") and its gradient after backward_update(), for
  // tests; nullptr when absent.
  vk::Tensor* parameter(const std::string& layer, const std::string& name);
  const vk::Tensor* gradient(const std::string& layer, const std::string& name) const;
  // The current weights (and with optimizer = true Adam's moments and step) as a Description.
  net::Description export_description(bool optimizer = false) const;
  void restore_optimizer(const net::Description& d);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  int batch_ = 0;
};

}  // namespace dpod::train
