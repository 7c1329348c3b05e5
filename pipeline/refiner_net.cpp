#include "pipeline/refiner_net.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <stdexcept>

#include "pipeline/architectures.h"
#include "pipeline/encoder_net.h"
#include "runtime/onnx_import.h"
#include "runtime/graph_layers.h"
#include "runtime/layer_params.h"
#include "runtime/ops/backward.h"
#include "runtime/ops/batchnorm_train.h"
#include "runtime/ops/conv2d_backward.h"
#include "runtime/ops/elementwise.h"
#include "runtime/ops/pooling.h"
#include "runtime/ops/tensor_ops.h"

namespace dpod::net {

nlohmann::json RefinerNetConfig::to_json() const {
  return {{"crop", crop},
          {"width_base", width_base},
          {"hidden", hidden},
          {"rotation", rotation},
          {"rotation_input", rotation_input}};
}

RefinerNetConfig RefinerNetConfig::from_json(const nlohmann::json& j) {
  RefinerNetConfig c;
  c.crop = j.value("crop", c.crop);
  c.width_base = j.value("width_base", c.width_base);
  c.hidden = j.value("hidden", c.hidden);
  // Files from before these keys existed had the absolute correction from pooled features.
  c.rotation = j.value("rotation", std::string("absolute"));
  c.rotation_input = j.value("rotation_input", std::string("pooled"));
  return c;
}

namespace {

void check_config(const RefinerNetConfig& c) {
  if (c.crop < 32 || c.crop % 16 || c.width_base < 4 || c.hidden < 4)
    throw std::runtime_error(
        "refiner network: crop must be a multiple of 16 and >= 32, width >= 4, hidden >= 4");
  if (c.rotation != "delta" && c.rotation != "absolute")
    throw std::runtime_error("refiner network: rotation must be delta or absolute, not '" + c.rotation + "'");
  const bool spatial = c.rotation_input == "spatial";
  if (!spatial && c.rotation_input != "pooled")
    throw std::runtime_error("refiner network: rotation_input must be spatial or pooled, not '" +
                             c.rotation_input + "'");
  if (spatial && c.crop % 32)
    throw std::runtime_error(
        "refiner network: the spatial rotation input needs a crop that is a multiple of 32 (or the pooled "
        "input)");
}

// The trunk and the heads on the branches' feature maps (`channels` x crop/4 x crop/4 each): their
// difference "diff", the residual block "trunk_l2_0" to stride 8, the three heads and the outputs. The
// graph inputs "q0" and "p0" must exist.
void refiner_trunk_and_heads(Builder& b, const RefinerNetConfig& c, const std::string& image_features,
                             const std::string& render_features, int channels, uint32_t seed);

// The graph's four inputs.
void refiner_inputs(Builder& b, int crop) {
  b.input("image", {-1, 3, crop, crop});
  b.input("render", {-1, 3, crop, crop});
  b.input("q0", {-1, 4});
  b.input("p0", {-1, 2});
}

}  // namespace

Description refiner_network(const RefinerNetConfig& c, uint32_t seed) {
  check_config(c);
  const int w = c.width_base;
  Builder b("dpod-refiner");
  b.description().metadata = {{"architecture", "dpod-refiner"}, {"config", c.to_json()}};
  refiner_inputs(b, c.crop);
  // The first layers of the ResNet-like backbone, one copy per input (they see different images: a
  // photo with background and lighting, and a clean rendering).
  auto branch = [&](const std::string& x, const std::string& p) {
    auto y = conv_bn(b, x, 3, w, 7, 2, 3, true, seed, p + "_conv1");
    y = b.maxpool(y, 3, 2, 1, p + "_pool");
    y = basic_block(b, y, w, w, 1, seed, p + "_l1_0");
    return basic_block(b, y, w, w, 1, seed, p + "_l1_1");
  };
  auto fi = branch("image", "img"), fr = branch("render", "ren");
  refiner_trunk_and_heads(b, c, fi, fr, w, seed);
  return b.description();
}

Description refiner_network_on_encoder(const Description& encoder, const RefinerNetConfig& c,
                                       const std::string& tap_name, uint32_t seed) {
  check_config(c);
  if (encoder.layers.empty() || encoder.layers[0].type != "input")
    throw std::runtime_error("the encoder has no input layer");
  const std::string tap = tap_name.empty() ? find_taps(encoder, c.crop, c.crop, false)[1] : tap_name;
  if (tap.empty())
    throw std::runtime_error("the encoder has no feature map at stride 4 for a " + std::to_string(c.crop) +
                             "-pixel crop (name it)");
  const auto shapes = layer_shapes(encoder, c.crop, c.crop);
  const auto it = shapes.find(tap);
  if (it == shapes.end()) throw std::runtime_error("the encoder has no layer '" + tap + "'");
  if (it->second.size() != 4 || it->second[2] * 4 != c.crop || it->second[3] * 4 != c.crop)
    throw std::runtime_error("layer '" + tap + "' is not at stride 4");
  const std::vector<std::string> needed = layers_needed(encoder, {tap});
  frozen_through(encoder, needed, tap);  // all of them; refuses a batch norm, as for the detector
  Builder b("dpod-refiner");
  refiner_inputs(b, c.crop);
  // Both branches are copies of the encoder, frozen: ImageNet features for the photo and the rendering
  // alike (the paper's refiner starts both from one pretrained encoder).
  std::vector<std::string> frozen;
  using Branch = std::pair<std::string, std::string>;  // graph input, layer name prefix
  for (const auto& [input, prefix] : {Branch{"image", "img/"}, Branch{"render", "ren/"}}) {
    append_encoder(b, encoder, needed, input, prefix);
    for (const auto& n : needed) frozen.push_back(prefix + n);
  }
  b.description().metadata = {{"architecture", "dpod-refiner"},
                              {"config", c.to_json()},
                              {"encoder_tap", tap},
                              {"encoder_input", InputConvention::of(encoder).to_json()},
                              {"frozen", frozen}};
  refiner_trunk_and_heads(b, c, "img/" + tap, "ren/" + tap, int(it->second[1]), seed);
  return b.description();
}

namespace {

void refiner_trunk_and_heads(Builder& b, const RefinerNetConfig& c, const std::string& image_features,
                             const std::string& render_features, int channels, uint32_t seed) {
  const bool spatial = c.rotation_input == "spatial";
  const int H = c.hidden, F = 2 * c.width_base;
  Layer sub{"diff", "sub", {image_features, render_features}, nlohmann::json::object(), {}};
  b.description().layers.push_back(sub);
  const auto map = basic_block(b, "diff", channels, F, 2, seed, "trunk_l2_0");  // F x crop/8 x crop/8
  const auto q0 = std::string("q0"), p0 = std::string("p0");
  const auto f = b.global_avgpool(map, "gap");

  std::mt19937 rng(seed);
  // The spatial rotation input: the map max-pooled to 4 x 4 (kernel and stride crop / 32) and a 1x1
  // convolution to F/2 channels, the layout of the misalignment kept. No weight depends on the crop size,
  // so --init still moves a refiner between crop sizes. Made after rng, so that the pooled variant's
  // weights stay as they were.
  const int k = c.crop / 32, spatial_n = F / 2 * 16;
  std::string rot_map;
  if (spatial) {
    rot_map = k > 1 ? b.maxpool(map, k, k, 0, "rot_pool") : map;
    rot_map = conv_bn(b, rot_map, F, F / 2, 1, 1, 0, true, seed, "rot_map");
  }
  auto he = [&](int in, int out) {
    std::normal_distribution<float> d(0.0f, std::sqrt(2.0f / static_cast<float>(in)));
    std::vector<float> v(static_cast<size_t>(in) * out);
    for (auto& x : v) x = d(rng);
    return v;
  };
  // Two fully connected layers; the pass-through inputs are concatenated to both. The last layer starts
  // at zero, so every correction is exactly 0 before training.
  auto head = [&](const std::string& name, const std::string& features, int features_n,
                  const std::vector<std::string>& extra, int extra_n, int out) {
    std::vector<std::string> in1{features};
    in1.insert(in1.end(), extra.begin(), extra.end());
    auto x = extra.empty() ? features : b.concat(in1, name + "_in1");
    const int n1 = features_n + extra_n;
    x = b.relu(b.fc(x, n1, H, he(n1, H), std::vector<float>(H, 0.0f), name + "_fc1"), name + "_relu");
    std::vector<std::string> in2{x};
    in2.insert(in2.end(), extra.begin(), extra.end());
    if (!extra.empty()) x = b.concat(in2, name + "_in2");
    return b.fc(x, H + extra_n, out, std::vector<float>(static_cast<size_t>(H + extra_n) * out, 0.0f),
                std::vector<float>(out, 0.0f), name);
  };
  auto rot = spatial ? head("rot", rot_map, spatial_n, {q0}, 4, 4) : head("rot", f, F, {q0}, 4, 4);
  auto z = head("z", f, F, {}, 0, 1);
  auto xy = head("xy", f, F, {p0, z}, 3, 2);
  b.output(rot);
  b.output(z);
  b.output(xy);
}

}  // namespace

}  // namespace dpod::net

namespace dpod::train {
using vk::Sequence;
using vk::Shape;
using vk::Tensor;
namespace ops = vk::ops;

struct PoseGraph::Impl : graph::GraphView {
  struct Node : graph::Node {  // inputs: node indices, input layers included
    Shape input_shape;         // input layers: the shape without the batch
    bool frozen = false;       // listed in the description's metadata "frozen" (an imported encoder)
    // Some parameter at or before this node trains: its output needs a gradient. Frozen branches (and the
    // graph inputs) get none, so their layers run forward only.
    bool requires_grad = false;
  };

  vk::Device& dev;
  net::Description desc;
  std::vector<Node> nodes;
  std::vector<int> outputs;
  ops::Adam adam;
  std::unique_ptr<Sequence> train_fwd, infer_fwd, backward;

  Impl(vk::Device& d, const net::Description& description, ops::AdamParams ap)
      : dev(d), desc(description), adam(d, ap) {}

  // graph::GraphView: every input is a node (graph inputs too); graph inputs and frozen branches need no
  // gradient.
  vk::Device& device() const override { return dev; }
  const Tensor& input(const graph::Node& n, size_t k) const override { return *nodes[n.inputs[k]].out; }
  void into_input(Sequence&, graph::Node& n, size_t k,
                  const std::function<void(Tensor&, bool)>& record) override {
    Node& m = nodes[n.inputs[k]];
    if (!m.requires_grad) return;
    record(*m.grad, m.grad_written);
    m.grad_written = true;
  }
  std::vector<graph::InputGrad> input_grads(graph::Node& n) override {
    std::vector<graph::InputGrad> out;
    for (int src : n.inputs) {
      Node& m = nodes[src];
      out.push_back({m.grad->view(m.grad->shape()), m.grad_written, m.requires_grad});
      if (m.requires_grad) m.grad_written = true;
    }
    return out;
  }
  bool trains(const graph::Node& n) const override { return !static_cast<const Node&>(n).frozen; }

  void record_forward(Sequence& s, bool training) {
    for (auto& n : nodes)
      if (n.layer->type != "input") graph::layer_kind(n.layer->type).forward(*this, s, n, {training, true});
  }

  void record_backward(Sequence& s) {
    for (auto& n : nodes) n.grad_written = false;
    for (int o : outputs) nodes[o].grad_written = true;  // the caller's gradients
    for (int i = static_cast<int>(nodes.size()) - 1; i >= 0; --i) {
      Node& n = nodes[i];
      if (n.grad_written && n.layer->type != "input") graph::layer_kind(n.layer->type).backward(*this, s, n);
    }
  }
};

PoseGraph::PoseGraph(vk::Device& dev, const net::Description& d, ops::AdamParams ap)
    : impl_(std::make_unique<Impl>(dev, d, ap)) {
  Impl& m = *impl_;
  std::map<std::string, int> index;  // every layer has a node, input layers too
  graph::add_nodes(m.desc.layers, 0, index, m.nodes, "pose graph", [&](const net::Layer& l, Impl::Node& n) {
    const auto& p = l.params;
    if (l.type == "input") {
      auto dims = p.at("shape").get<std::vector<int64_t>>();
      if (dims.empty() || dims[0] != -1) throw std::runtime_error("the batch dimension must be -1");
      n.input_shape = Shape(std::vector<int64_t>(dims.begin() + 1, dims.end()));
    } else {
      graph::layer_kind(l.type).init(dev, l, n);
    }
  });
  for (const auto& o : m.desc.outputs) {
    auto it = index.find(o);
    if (it == index.end()) throw std::runtime_error("pose graph: output '" + o + "' is not a layer");
    m.outputs.push_back(it->second);
  }
  const std::vector<std::string> frozen = net::frozen_layers(m.desc);
  for (auto& n : m.nodes) {
    n.frozen = std::find(frozen.begin(), frozen.end(), n.layer->name) != frozen.end();
    for (auto& prm : n.params) m.adam.add(*prm.value, *prm.grad, n.frozen);
    n.requires_grad = !n.frozen && !n.params.empty();
    for (int src : n.inputs) n.requires_grad = n.requires_grad || m.nodes[src].requires_grad;
  }
}

PoseGraph::~PoseGraph() = default;

void PoseGraph::bind(int batch) {
  if (batch < 1) throw std::runtime_error("pose graph: batch must be >= 1");
  if (batch == batch_) return;
  Impl& m = *impl_;
  const int64_t N = batch;
  for (auto& n : m.nodes) {
    auto x = [&](size_t k) { return m.nodes[n.inputs[k]].out->shape(); };
    const std::string& t = n.layer->type;
    Shape s;
    try {
      if (t == "input") {
        std::vector<int64_t> d{N};
        d.insert(d.end(), n.input_shape.dims.begin(), n.input_shape.dims.end());
        s = Shape(d);
      } else {
        std::vector<Shape> ins;
        for (size_t k = 0; k < n.inputs.size(); ++k) ins.push_back(x(k));
        s = graph::layer_kind(t).output_shape(m.dev, n, ins);
      }
    } catch (const std::exception& e) {
      throw std::runtime_error("pose graph: layer '" + n.layer->name + "': " + e.what());
    }
    n.out = std::make_unique<Tensor>(m.dev, s);
    n.grad = std::make_unique<Tensor>(m.dev, s);
    if (t == "batchnorm") n.scratch = std::make_unique<Tensor>(m.dev, x(0));
  }
  batch_ = batch;
  m.train_fwd = std::make_unique<Sequence>(m.dev);
  m.record_forward(*m.train_fwd, true);
  m.infer_fwd = std::make_unique<Sequence>(m.dev);
  m.record_forward(*m.infer_fwd, false);
  m.backward = std::make_unique<Sequence>(m.dev);
  m.record_backward(*m.backward);
  m.adam.record(*m.backward);
}

Tensor& PoseGraph::input(const std::string& name) {
  if (!batch_) throw std::runtime_error("pose graph: bind() before input()");
  for (auto& n : impl_->nodes)
    if (n.layer->type == "input" && n.layer->name == name) return *n.out;
  throw std::runtime_error("pose graph: no input '" + name + "'");
}

const Tensor& PoseGraph::output(size_t k) const {
  return *impl_->nodes[impl_->outputs.at(k)].out;
}
Tensor& PoseGraph::output_grad(size_t k) {
  return *impl_->nodes[impl_->outputs.at(k)].grad;
}
size_t PoseGraph::output_count() const {
  return impl_->outputs.size();
}

void PoseGraph::forward(bool training) {
  if (!batch_) throw std::runtime_error("pose graph: bind() before forward()");
  (training ? impl_->train_fwd : impl_->infer_fwd)->submit();
}

void PoseGraph::backward_update() {
  if (!batch_) throw std::runtime_error("pose graph: bind() before backward_update()");
  impl_->adam.next_step();
  impl_->backward->submit();
}

vk::Tensor* PoseGraph::parameter(const std::string& layer, const std::string& name) {
  for (auto& n : impl_->nodes)
    if (n.layer->name == layer)
      for (auto& p : n.params)
        if (p.name == name) return p.value.get();
  return nullptr;
}

const vk::Tensor* PoseGraph::gradient(const std::string& layer, const std::string& name) const {
  for (const auto& n : impl_->nodes)
    if (n.layer->name == layer)
      for (const auto& p : n.params)
        if (p.name == name) return p.grad.get();
  return nullptr;
}

int PoseGraph::steps_done() const {
  return impl_->adam.step();
}

size_t PoseGraph::parameter_count() const {
  return graph::count_parameters(impl_->nodes);
}

size_t PoseGraph::trained_parameter_count() const {
  return graph::count_trained_parameters(impl_->nodes);
}

// nodes[i] is layer i: input layers have nodes too.
net::Description PoseGraph::export_description(bool optimizer) const {
  return graph::export_weights_and_adam(impl_->nodes, 0, impl_->desc, impl_->adam, optimizer);
}

void PoseGraph::restore_optimizer(const net::Description& d) {
  graph::restore_adam(impl_->nodes, 0, impl_->desc, d, impl_->adam);
}

}  // namespace dpod::train
