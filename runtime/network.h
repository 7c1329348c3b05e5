// A network on the device: built from a Description (runtime/network_file.h), with batch normalization folded
// into the preceding convolution and ReLU fused into convolution, add and fully connected layers where they
// are the only consumer. forward() plans the graph for the input's shape (intermediate tensors allocated once
// per shape and reused), records every layer into one Sequence and submits it once.
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "runtime/network_file.h"
#include "runtime/sequence.h"
#include "runtime/tensor.h"

namespace dpod::net {

class Network {
 public:
  Network(vk::Device& device, const Description& description);
  ~Network();
  static Network load(vk::Device& device, const std::string& path) { return Network(device, net::load(path)); }
  Network(Network&&) noexcept;
  Network& operator=(Network&&) = delete;

  // Runs a batch; returns the outputs in the description's order (owned by the network, overwritten by the
  // next forward). Throws with the layer name and shapes when the input does not fit.
  const std::vector<vk::Tensor*>& forward(const vk::Tensor& input);
  // Shape of every output for an input shape, without running anything.
  std::vector<vk::Shape> output_shapes(const vk::Shape& input);
  // Multiply-adds x 2 of the convolution and fully connected layers for an input shape.
  double flops(const vk::Shape& input);
  size_t layer_count() const;  // after folding and fusion

  // Per-layer device time for one forward pass (timestamps around every dispatch).
  struct LayerTime {
    std::string name, type, output_shape;
    double ms = 0, flops = 0;
  };
  std::vector<LayerTime> profile(const vk::Tensor& input);
  size_t folded_count() const { return folded_; }
  const Description& description() const { return desc_; }

  struct Step;  // one executable layer (defined in network.cpp)

 private:
  struct Plan;
  void build();
  Plan& plan_for(const vk::Shape& input);

  vk::Device& device_;
  Description desc_;
  std::vector<std::unique_ptr<Step>> steps_;
  std::vector<int> output_steps_;
  std::unique_ptr<Plan> plan_;
  size_t folded_ = 0;
};

// The layer types a Network runs besides its "input" layer, each registered once in network.cpp.
std::vector<std::string> inference_layer_types();

}  // namespace dpod::net
