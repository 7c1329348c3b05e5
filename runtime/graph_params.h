// Internal to pipeline/trainer.cpp and pipeline/refiner_net.cpp: what train::GraphTrainer and
// train::PoseGraph share about a layer's trainable state. A node holds the layer's parameters with their
// gradients, batch-norm running statistics and the trainable ops of conv2d, batchnorm, maxpool and fc layers;
// the functions below set these up from a Description's layer, count the parameters, and write the state into
// a Description (weights, running statistics, Adam's moments as "adam/<layer>/<param>/m|v" blobs and
// "adam_step") or restore Adam from one.
#pragma once
#include <iterator>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "runtime/network_file.h"
#include "runtime/ops/adam.h"
#include "runtime/ops/backward.h"
#include "runtime/ops/batchnorm_train.h"
#include "runtime/ops/conv2d_backward.h"
#include "runtime/ops/elementwise.h"
#include "runtime/tensor.h"

namespace dpod::train::graph {

struct Param {
  std::string name;  // the weight's name in the Description
  std::unique_ptr<vk::Tensor> value, grad;
};

// One layer of a training graph: its trainable ops, parameters (with gradients), activation and activation
// gradient. The graphs derive their nodes from it with what only they need.
struct Node {
  const net::Layer* layer = nullptr;
  std::vector<int> inputs;  // node indices
  std::unique_ptr<vk::Tensor> out, grad;
  std::unique_ptr<vk::Tensor> scratch;  // a gradient that must be added to one already written
  std::vector<Param> params;            // in the order of the optimizer's slots
  std::unique_ptr<vk::Tensor> running_mean, running_var;
  std::unique_ptr<vk::ops::Conv2dTrain> conv;
  std::unique_ptr<vk::ops::BatchNormTrain> bn;
  std::unique_ptr<vk::ops::MaxPool2dTrain> pool;
  std::unique_ptr<vk::ops::FullyConnectedTrain> fc;
  std::unique_ptr<vk::ops::BatchNorm> scale_shift;  // scale_shift: y = x * scale + shift
  float scale = 2.0f;                               // upsample
  int axis = 1;                                     // concat
  float lo = 0, hi = 0;                             // clip
  bool grad_written = false;
  vk::Tensor* param(const std::string& n) {
    for (auto& p : params)
      if (p.name == n) return p.value.get();
    return nullptr;
  }
};

// Appends a node to `nodes` for each of layers[first], layers[first + 1], ...: its inputs looked up in
// `index` (node indices by layer name; the new nodes are added to it), then init(layer, node) sets up the
// rest. Errors name the layer, after `what` ("trainer", "pose graph").
template <typename N, typename Init>
void add_nodes(const std::vector<net::Layer>& layers, size_t first, std::map<std::string, int>& index,
               std::vector<N>& nodes, const std::string& what, Init&& init) {
  for (size_t i = first; i < layers.size(); ++i) {
    const net::Layer& l = layers[i];
    try {
      N n;
      n.layer = &l;
      for (const auto& in : l.inputs) {
        auto it = index.find(in);
        if (it == index.end()) throw std::runtime_error("input '" + in + "' is not an earlier layer");
        n.inputs.push_back(it->second);
      }
      init(l, n);
      index[l.name] = static_cast<int>(nodes.size());
      nodes.push_back(std::move(n));
    } catch (const std::exception& e) {
      throw std::runtime_error(what + ": layer '" + l.name + "' (" + l.type + "): " + e.what());
    }
  }
}

// Sets up node `n` for layer `l` when it is a conv2d (no fused ReLU), batchnorm, maxpool or fc layer: its op,
// its parameters uploaded from the layer's weights (checked against the op's shapes), the running statistics.
// Returns false, doing nothing, for any other type.
bool init_trainable(vk::Device& dev, const net::Layer& l, Node& n);

template <typename N>
size_t count_parameters(const std::vector<N>& nodes) {
  size_t n = 0;
  for (const auto& node : nodes)
    for (const auto& p : node.params) n += static_cast<size_t>(p.value->numel());
  return n;
}

// The parameters of the nodes that train: all but those of frozen nodes (N::frozen).
template <typename N>
size_t count_trained_parameters(const std::vector<N>& nodes) {
  size_t n = 0;
  for (const auto& node : nodes)
    if (!node.frozen)
      for (const auto& p : node.params) n += static_cast<size_t>(p.value->numel());
  return n;
}

// `desc` with the nodes' current weights and running statistics; with optimizer = true also Adam's moments
// (slot k is the k-th parameter of the nodes in order) and step. nodes[i] is desc.layers[first_layer + i].
// Optimizer state `desc` was restored from is replaced (or dropped).
template <typename N>
net::Description export_weights_and_adam(const std::vector<N>& nodes, size_t first_layer,
                                         const net::Description& desc, const vk::ops::Adam& adam,
                                         bool optimizer) {
  net::Description d = desc;
  for (auto it = d.blobs.begin(); it != d.blobs.end();)
    it = it->first.rfind("adam/", 0) == 0 ? d.blobs.erase(it) : std::next(it);
  d.metadata.erase("adam_step");
  int slot = 0;
  for (size_t i = 0; i < nodes.size(); ++i) {
    const Node& n = nodes[i];
    net::Layer& l = d.layers[first_layer + i];
    for (const auto& p : n.params) {
      l.weights[p.name] = p.value->download();
      if (optimizer) {
        d.blobs["adam/" + l.name + "/" + p.name + "/m"] = adam.first_moment(slot).download();
        d.blobs["adam/" + l.name + "/" + p.name + "/v"] = adam.second_moment(slot).download();
      }
      ++slot;
    }
    if (n.running_mean) {
      l.weights["mean"] = n.running_mean->download();
      l.weights["var"] = n.running_var->download();
    }
  }
  if (optimizer) d.metadata["adam_step"] = adam.step();
  return d;
}

// Restores Adam's moments and step from `checkpoint`, a description exported with optimizer = true. nodes[i]
// is desc.layers[first_layer + i], as for export_weights_and_adam().
template <typename N>
void restore_adam(const std::vector<N>& nodes, size_t first_layer, const net::Description& desc,
                  const net::Description& checkpoint, vk::ops::Adam& adam) {
  int slot = 0;
  for (size_t i = 0; i < nodes.size(); ++i) {
    const std::string& name = desc.layers[first_layer + i].name;
    for (const auto& p : static_cast<const Node&>(nodes[i]).params) {
      auto mi = checkpoint.blobs.find("adam/" + name + "/" + p.name + "/m");
      auto vi = checkpoint.blobs.find("adam/" + name + "/" + p.name + "/v");
      if (mi == checkpoint.blobs.end() || vi == checkpoint.blobs.end())
        throw std::runtime_error("checkpoint has no optimizer state for " + name + "/" + p.name);
      // The moments are the optimizer's own tensors; it exposes them read-only, and restoring is the one
      // place that writes them from outside.
      const_cast<vk::Tensor&>(adam.first_moment(slot)).upload(mi->second);
      const_cast<vk::Tensor&>(adam.second_moment(slot)).upload(vi->second);
      ++slot;
    }
  }
  const int step = checkpoint.metadata.value("adam_step", 0);
  while (adam.step() < step) adam.next_step();
}

}  // namespace dpod::train::graph
