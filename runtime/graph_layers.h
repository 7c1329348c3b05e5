// The layer types of the training graphs (train::GraphTrainer for the correspondence network,
// train::PoseGraph for the refiner), each registered once with how it is set up from a Description's layer,
// how its forward is recorded and how its backward is. A graph owns its nodes and decides what only it knows,
// through GraphView: where a node's inputs come from (an image, a graph input, gathered pixels), which inputs
// need a gradient and where it goes, and which layers are frozen. The graphs then differ only in their
// inputs, their losses and their own fusions.
#pragma once
#include <functional>
#include <string>
#include <vector>

#include "runtime/graph_params.h"
#include "runtime/sequence.h"

namespace dpod::train::graph {

// Where a gradient goes: the target, whether it adds to what is there, whether the input needs it at all.
struct InputGrad {
  vk::Tensor target;  // a view of the input's gradient tensor
  bool accumulate = false;
  bool needed = true;
};

class GraphView {
 public:
  virtual ~GraphView() = default;
  virtual vk::Device& device() const = 0;
  // Input k of node n: an earlier node's activation or a graph input.
  virtual const vk::Tensor& input(const Node& n, size_t k) const = 0;
  // Records input k's gradient through record(dx, accumulate), when that input needs one.
  virtual void into_input(vk::Sequence& s, Node& n, size_t k,
                          const std::function<void(vk::Tensor& dx, bool accumulate)>& record) = 0;
  // Every input's gradient target at once (concatenation writes its slices in one pass); each needed one
  // counts as written from now on.
  virtual std::vector<InputGrad> input_grads(Node& n) = 0;
  // Whether the node's own parameters get gradients (false: frozen).
  virtual bool trains(const Node& n) const = 0;
};

struct ForwardMode {
  bool batch_statistics = true;  // batch norm normalizes by the batch (training), else by the running ones
  bool update_running = true;    // ... and updates the running statistics
};

struct LayerKind {
  // Sets up the node's ops and parameters from its layer (the node's inputs are already resolved).
  std::function<void(vk::Device&, const net::Layer&, Node&)> init;
  // The output's shape for the inputs' (throws, saying why, when they do not fit the layer).
  std::function<vk::Shape(vk::Device&, const Node&, const std::vector<vk::Shape>&)> output_shape;
  std::function<void(GraphView&, vk::Sequence&, Node&, const ForwardMode&)> forward;
  // Records the gradients of the node's parameters (unless frozen) and of its inputs from n.grad.
  std::function<void(GraphView&, vk::Sequence&, Node&)> backward;
};

// The kind registered for a layer type; throws "layer type 'T' cannot be trained" for others.
const LayerKind& layer_kind(const std::string& type);
// The registered types, for messages and tests.
std::vector<std::string> layer_types();

}  // namespace dpod::train::graph
