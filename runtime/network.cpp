// The inference executor: every layer type the network runs is registered once (inference_kinds()) with
// a builder that turns a Description's layer into a Step, folding batch norm into the convolution before
// it and fusing ReLU / ReLU6 into convolution, add and fully connected layers where they are the only
// consumer. build() walks the layers and looks each type up; forward() plans and records the steps.
#include "runtime/network.h"

#include "runtime/layer_params.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <map>
#include <set>
#include <stdexcept>

#include "runtime/ops/conv2d.h"
#include "runtime/ops/elementwise.h"
#include "runtime/ops/gemm.h"
#include "runtime/ops/pooling.h"
#include "runtime/ops/tensor_ops.h"

namespace dpod::net {
using vk::Sequence;
using vk::Shape;
using vk::Tensor;

// One executable layer: computes its output shape from its inputs' and records its dispatches.
struct Network::Step {
  std::string name, type;
  std::vector<int> inputs;  // step indices; -1 is the network input
  double flops_per_output = 0;
  virtual ~Step() = default;
  virtual Shape shape(const std::vector<Shape>& in) = 0;
  virtual void record(Sequence& s, const std::vector<const Tensor*>& in, Tensor& out) = 0;
};

struct Network::Plan {
  Shape input;
  std::vector<Tensor> tensors;  // one per step
  std::unique_ptr<Sequence> seq;
  // The input the sequence was recorded with, held (it shares the tensor's buffer) so that its storage
  // cannot be freed and its address reused by another tensor while the recording refers to it.
  std::unique_ptr<Tensor> bound_input;
  std::vector<Tensor*> outputs;
};

namespace {

using StepPtr = std::unique_ptr<Network::Step>;
using Shapes = std::vector<Shape>;
using Inputs = std::vector<const Tensor*>;

const std::vector<float>& weight(const Layer& l, const char* key) {
  auto it = l.weights.find(key);
  if (it == l.weights.end())
    throw std::runtime_error("layer '" + l.name + "' (" + l.type + ") has no '" + key + "' weights");
  return it->second;
}

// A weight array the layer may leave out (a bias): empty when it does.
std::vector<float> optional_weight(const Layer& l, const char* key) {
  auto it = l.weights.find(key);
  return it == l.weights.end() ? std::vector<float>{} : it->second;
}

template <typename Op, typename RecordFn, typename ShapeFn>
struct LambdaStep : Network::Step {
  Op op;
  ShapeFn shape_fn;
  RecordFn record_fn;
  LambdaStep(Op o, ShapeFn s, RecordFn r) : op(std::move(o)), shape_fn(s), record_fn(r) {}
  Shape shape(const std::vector<Shape>& in) override { return shape_fn(op, in); }
  void record(Sequence& s, const std::vector<const Tensor*>& in, Tensor& out) override { record_fn(op, s, in, out); }
};

template <typename Op, typename S, typename R>
StepPtr make_step(Op&& op, S s, R r) {
  return std::make_unique<LambdaStep<std::decay_t<Op>, R, S>>(std::forward<Op>(op), s, r);
}

// Unary layer whose op has output_shape(Shape) and record(seq, in, out).
template <typename Op>
StepPtr unary(Op&& op) {
  return make_step(
      std::forward<Op>(op), [](auto& o, const Shapes& in) { return o.output_shape(in[0]); },
      [](auto& o, Sequence& s, const Inputs& in, Tensor& out) { o.record(s, *in[0], out); });
}

// Unary layer whose output has its input's shape and whose op has record(seq, in, out).
template <typename Op>
StepPtr same_shape(Op&& op) {
  return make_step(
      std::forward<Op>(op), [](auto&, const Shapes& s) { return s[0]; },
      [](auto& o, Sequence& s, const Inputs& x, Tensor& y) { o.record(s, *x[0], y); });
}

// What the layer builders see of the network being built: the device, the layers, who reads which layer,
// and the map from layer names to steps through which later layers find their inputs.
struct BuildContext {
  BuildContext(vk::Device& dev, const Description& d);
  vk::Device& device;
  const std::vector<Layer>& layers;
  std::map<std::string, int> step_of;  // layer name -> step index (-1: network input)
  int building = 0;                    // the index of the step being built
  size_t folded = 0;                   // layers absorbed into another layer's step

  // The layer of that type that reads layer i, when it is i's only reader (and i is no network output).
  const Layer* sole_consumer(size_t i, const char* type) const;
  // Marks a layer folded or fused into the step being built: it gets no step of its own, and later layers
  // that read it (and the network's outputs) read that step's output instead.
  void absorb(const Layer& l);
  bool absorbed(const std::string& name) const { return absorbed_.count(name) > 0; }
  size_t index_of(const Layer& l) const { return layer_index_.at(l.name); }
  // The steps a layer reads; throws for a name that is no earlier layer.
  std::vector<int> resolve_inputs(const Layer& l) const;

 private:
  std::map<std::string, int> consumers_;
  std::set<std::string> outputs_;
  std::map<std::string, size_t> layer_index_;
  std::set<std::string> absorbed_;  // layers folded into their producer
};

BuildContext::BuildContext(vk::Device& dev, const Description& d)
    : device(dev), layers(d.layers), outputs_(d.outputs.begin(), d.outputs.end()) {
  for (const auto& l : layers)
    for (const auto& i : l.inputs) consumers_[i]++;
  for (size_t i = 0; i < layers.size(); ++i) layer_index_[layers[i].name] = i;
}

const Layer* BuildContext::sole_consumer(size_t i, const char* type) const {
  const Layer& l = layers[i];
  auto n = consumers_.find(l.name);
  if (n == consumers_.end() || n->second != 1 || outputs_.count(l.name)) return nullptr;
  for (size_t j = i + 1; j < layers.size(); ++j)
    if (layers[j].type == type && layers[j].inputs.size() == 1 && layers[j].inputs[0] == l.name)
      return &layers[j];
  return nullptr;
}

void BuildContext::absorb(const Layer& l) {
  absorbed_.insert(l.name);
  step_of[l.name] = building;
  ++folded;
}

std::vector<int> BuildContext::resolve_inputs(const Layer& l) const {
  std::vector<int> in;
  for (const auto& name : l.inputs) {
    auto it = step_of.find(name);
    if (it == step_of.end()) throw std::runtime_error("input '" + name + "' is not an earlier layer");
    in.push_back(it->second);
  }
  return in;
}

// Folds a batch normalization into the convolution before it, at build time, so that inference runs one
// convolution and no batch norm: w' = w * s, b' = (b - mean) * s + beta, s = gamma / sqrt(var + eps).
void fold_batchnorm(const Layer& bn, int out_channels, std::vector<float>& w, std::vector<float>& b) {
  const auto &g = weight(bn, "scale"), &beta = weight(bn, "bias"), &mu = weight(bn, "mean"),
             &var = weight(bn, "var");
  const double eps = bn.params.value("eps", 1e-5);
  if (g.size() != static_cast<size_t>(out_channels))
    throw std::runtime_error("batchnorm '" + bn.name + "' has " + std::to_string(g.size()) +
                             " channels after a convolution of " + std::to_string(out_channels));
  // A file can be well formed and still hold arrays of the wrong size: refuse them rather than read past.
  for (const auto* a : {&beta, &mu, &var})
    if (a->size() != g.size())
      throw std::runtime_error("batchnorm '" + bn.name + "': scale, bias, mean and var differ in size");
  if (!b.empty() && b.size() != g.size())
    throw std::runtime_error("the convolution before batchnorm '" + bn.name + "' has " +
                             std::to_string(b.size()) + " biases for " + std::to_string(out_channels) +
                             " channels");
  if (b.empty()) b.assign(out_channels, 0.0f);
  const size_t per = w.size() / out_channels;
  for (int k = 0; k < out_channels; ++k) {
    double s = g[k] / std::sqrt(static_cast<double>(var[k]) + eps);
    for (size_t j = 0; j < per; ++j) w[k * per + j] = static_cast<float>(w[k * per + j] * s);
    b[k] = static_cast<float>((b[k] - mu[k]) * s + beta[k]);
  }
}

enum class Fused { none, relu, relu6 };

// Fuses the ReLU that is layer i's only reader into the step being built (with relu6, also a clip to
// [0, 6], ReLU6): the op clamps as it writes its output, which saves a dispatch and a pass over the tensor.
Fused absorb_activation(BuildContext& ctx, size_t i, bool relu6) {
  if (const Layer* r = ctx.sole_consumer(i, "relu")) {
    ctx.absorb(*r);
    return Fused::relu;
  }
  if (const Layer* c = relu6 ? ctx.sole_consumer(i, "clip") : nullptr; c && is_relu6(*c)) {
    ctx.absorb(*c);
    return Fused::relu6;
  }
  return Fused::none;
}

// A convolution, with the batch norm only it feeds folded in and the ReLU / ReLU6 after either fused.
StepPtr build_conv2d(BuildContext& ctx, const Layer& l, size_t i) {
  vk::ops::Conv2dParams cp = conv2d_params(l);
  std::vector<float> w = weight(l, "weight");
  std::vector<float> b = optional_weight(l, "bias");
  const Layer* last = &l;  // the last layer the step computes
  if (const Layer* bn = ctx.sole_consumer(i, "batchnorm")) {
    fold_batchnorm(*bn, cp.out_channels, w, b);
    ctx.absorb(*bn);
    last = bn;
  }
  const Fused act = absorb_activation(ctx, ctx.index_of(*last), true);
  if (act == Fused::relu) cp.relu = true;
  if (act == Fused::relu6) cp.relu6 = true;
  const double fpo = 2.0 * (cp.in_channels / cp.groups) * cp.kernel_h * cp.kernel_w;
  auto step = unary(vk::ops::Conv2d(ctx.device, cp, w, b));
  step->flops_per_output = fpo;
  return step;
}

StepPtr build_batchnorm(BuildContext& ctx, const Layer& l, size_t) {
  return same_shape(vk::ops::BatchNorm(ctx.device, weight(l, "scale"), weight(l, "bias"), weight(l, "mean"),
                                       weight(l, "var"), l.params.value("eps", 1e-5f)));
}

// y = x * scale + shift per channel: an inference batch norm with mean 0, variance 1, epsilon 0.
StepPtr build_scale_shift(BuildContext& ctx, const Layer& l, size_t) {
  const auto& sc = weight(l, "scale");
  return same_shape(vk::ops::BatchNorm(ctx.device, sc, weight(l, "shift"),
                                       std::vector<float>(sc.size(), 0.0f),
                                       std::vector<float>(sc.size(), 1.0f), 0.0f));
}

StepPtr build_relu(BuildContext& ctx, const Layer&, size_t) {
  return same_shape(vk::ops::Relu(ctx.device));
}

StepPtr build_clip(BuildContext& ctx, const Layer& l, size_t) {
  const auto [lo, hi] = clip_bounds(l);
  return same_shape(vk::ops::Clip(ctx.device, lo, hi));
}

// N x (everything else), ONNX Flatten with axis 1: the same floats, copied.
StepPtr build_flatten(BuildContext&, const Layer&, size_t) {
  return make_step(
      0,
      [](auto&, const Shapes& s) {
        return Shape{s[0].dims[0], s[0].numel() / std::max<int64_t>(s[0].dims[0], 1)};
      },
      [](auto&, Sequence& s, const Inputs& x, Tensor& y) {
        s.copy(x[0]->buffer(), y.buffer(), static_cast<uint64_t>(y.numel()) * 4);
      });
}

StepPtr build_avgpool(BuildContext& ctx, const Layer& l, size_t) {
  return unary(vk::ops::AvgPool2d(ctx.device, avgpool_params(l)));
}

StepPtr build_maxpool(BuildContext& ctx, const Layer& l, size_t) {
  return unary(vk::ops::MaxPool2d(ctx.device, maxpool_params(l)));
}

StepPtr build_upsample(BuildContext& ctx, const Layer& l, size_t) {
  const float sc = l.params.value("scale", 2.0f);
  return unary(vk::ops::ResizeBilinear(ctx.device, sc, sc));
}

StepPtr build_concat(BuildContext& ctx, const Layer& l, size_t) {
  return make_step(
      vk::ops::Concat(ctx.device, l.params.value("axis", 1)),
      [](auto& o, const Shapes& s) { return o.output_shape(s); },
      [](auto& o, Sequence& s, const Inputs& x, Tensor& y) { o.record(s, x, y); });
}

// An element-wise sum (broadcasting), with the ReLU after it fused (a residual block's end).
StepPtr build_add(BuildContext& ctx, const Layer& l, size_t i) {
  if (l.inputs.size() != 2) throw std::runtime_error("add takes two inputs");
  const bool relu = absorb_activation(ctx, i, false) == Fused::relu;
  return make_step(
      vk::ops::Add(ctx.device, relu),
      [](auto&, const Shapes& s) { return vk::ops::Add::output_shape(s[0], s[1]); },
      [](auto& o, Sequence& s, const Inputs& x, Tensor& y) { o.record(s, *x[0], *x[1], y); });
}

StepPtr build_global_avgpool(BuildContext& ctx, const Layer&, size_t) {
  return make_step(
      vk::ops::GlobalAvgPool(ctx.device),
      [](auto&, const Shapes& s) { return vk::ops::GlobalAvgPool::output_shape(s[0]); },
      [](auto& o, Sequence& s, const Inputs& x, Tensor& y) { o.record(s, *x[0], y); });
}

// A fully connected layer, with its own "relu" parameter or the ReLU after it fused.
StepPtr build_fc(BuildContext& ctx, const Layer& l, size_t i) {
  bool relu = l.params.value("relu", false);
  if (absorb_activation(ctx, i, false) == Fused::relu) relu = true;
  const int fin = l.params.at("in").get<int>(), fout = l.params.at("out").get<int>();
  std::vector<float> b = optional_weight(l, "bias");
  auto step = unary(vk::ops::FullyConnected(ctx.device, fin, fout, weight(l, "weight"), b, relu));
  step->flops_per_output = 2.0 * fin;
  return step;
}

StepPtr build_softmax(BuildContext& ctx, const Layer& l, size_t) {
  return same_shape(vk::ops::Softmax(ctx.device, l.params.value("axis", 1)));
}

StepPtr build_argmax(BuildContext& ctx, const Layer& l, size_t) {
  return unary(vk::ops::Argmax(ctx.device, l.params.value("axis", 1), true));
}

struct InferenceKind {
  // The step of layer `index` (its inputs are resolved by the caller); absorbs (BuildContext::absorb) the
  // layers after it that the step folds or fuses.
  std::function<StepPtr(BuildContext&, const Layer&, size_t index)> build;
};

const std::map<std::string, InferenceKind>& inference_kinds() {
  static const std::map<std::string, InferenceKind> kinds = {
      {"conv2d", {build_conv2d}},
      {"batchnorm", {build_batchnorm}},
      {"relu", {build_relu}},
      {"clip", {build_clip}},
      {"scale_shift", {build_scale_shift}},
      {"flatten", {build_flatten}},
      {"avgpool", {build_avgpool}},
      {"maxpool", {build_maxpool}},
      {"upsample", {build_upsample}},
      {"concat", {build_concat}},
      {"add", {build_add}},
      {"global_avgpool", {build_global_avgpool}},
      {"fc", {build_fc}},
      {"softmax", {build_softmax}},
      {"argmax", {build_argmax}},
  };
  return kinds;
}

// The step of layer i, named and mapped in step_of; nullptr for the input layer, which has none.
StepPtr build_step(BuildContext& ctx, size_t i) {
  const Layer& l = ctx.layers[i];
  if (l.type == "input") {
    if (i != 0) throw std::runtime_error("only one input layer is supported");
    ctx.step_of[l.name] = -1;
    return nullptr;
  }
  std::vector<int> in = ctx.resolve_inputs(l);
  const auto& kinds = inference_kinds();
  auto kind = kinds.find(l.type);
  if (kind == kinds.end()) throw std::runtime_error("unknown layer type '" + l.type + "'");
  StepPtr step = kind->second.build(ctx, l, i);
  step->inputs = std::move(in);
  step->name = l.name;
  step->type = l.type;
  ctx.step_of[l.name] = ctx.building;
  return step;
}

}  // namespace

std::vector<std::string> inference_layer_types() {
  std::vector<std::string> out;
  for (const auto& [name, kind] : inference_kinds()) out.push_back(name);
  return out;
}

Network::Network(vk::Device& device, const Description& d) : device_(device), desc_(d) { build(); }
Network::~Network() = default;
Network::Network(Network&& o) noexcept
    : device_(o.device_),
      desc_(std::move(o.desc_)),
      steps_(std::move(o.steps_)),
      output_steps_(std::move(o.output_steps_)),
      plan_(std::move(o.plan_)),
      folded_(o.folded_) {}

size_t Network::layer_count() const { return steps_.size(); }

void Network::build() {
  const auto& layers = desc_.layers;
  if (layers.empty() || layers[0].type != "input")
    throw std::runtime_error("network '" + desc_.name + "': the first layer must be the input");
  BuildContext ctx(device_, desc_);
  for (size_t i = 0; i < layers.size(); ++i) {
    const Layer& l = layers[i];
    if (ctx.absorbed(l.name)) continue;
    try {
      ctx.building = static_cast<int>(steps_.size());
      if (StepPtr step = build_step(ctx, i)) steps_.push_back(std::move(step));
    } catch (const nlohmann::json::exception& e) {
      throw std::runtime_error("network '" + desc_.name + "', layer '" + l.name + "' (" + l.type +
                               "): bad parameters: " + e.what());
    } catch (const std::exception& e) {
      throw std::runtime_error("network '" + desc_.name + "', layer '" + l.name + "' (" + l.type + "): " + e.what());
    }
  }
  folded_ = ctx.folded;
  if (desc_.outputs.empty()) throw std::runtime_error("network '" + desc_.name + "' has no outputs");
  for (const auto& o : desc_.outputs) {
    auto it = ctx.step_of.find(o);
    if (it == ctx.step_of.end() || it->second < 0)
      throw std::runtime_error("network '" + desc_.name + "': output '" + o + "' is not a layer");
    output_steps_.push_back(it->second);
  }
}

Network::Plan& Network::plan_for(const Shape& input) {
  if (plan_ && plan_->input == input) return *plan_;
  const auto& in_layer = desc_.layers[0];
  if (in_layer.params.contains("shape")) {
    auto want = in_layer.params.at("shape").get<std::vector<int64_t>>();
    bool ok = want.size() == input.rank();
    for (size_t i = 1; ok && i < want.size(); ++i) ok = want[i] < 0 || want[i] == input.dims[i];
    if (!ok) {
      throw std::runtime_error("network '" + desc_.name + "': input " + input.str() + " does not match the input layer's " +
                               Shape(want).str() + " (the batch may differ, -1 marks a free axis)");
    }
  }
  auto plan = std::make_unique<Plan>();
  plan->input = input;
  std::vector<Shape> shapes;
  for (auto& s : steps_) {
    std::vector<Shape> in;
    for (int k : s->inputs) in.push_back(k < 0 ? input : shapes[k]);
    try {
      shapes.push_back(s->shape(in));
    } catch (const std::exception& e) {
      std::string ins;
      for (auto& x : in) ins += (ins.empty() ? "" : ", ") + x.str();
      throw std::runtime_error("layer '" + s->name + "' (" + s->type + ") with input " + ins + ": " + e.what());
    }
  }
  plan->tensors.reserve(shapes.size());
  for (const auto& sh : shapes) plan->tensors.emplace_back(device_, sh);
  for (int k : output_steps_) plan->outputs.push_back(&plan->tensors[k]);
  plan_ = std::move(plan);
  return *plan_;
}

const std::vector<Tensor*>& Network::forward(const Tensor& input) {
  Plan& p = plan_for(input.shape());
  if (!p.seq || !p.bound_input || &p.bound_input->buffer() != &input.buffer()) {
    // Record once per (shape, input tensor); later calls resubmit the same command buffer.
    p.seq = std::make_unique<Sequence>(device_);
    for (size_t i = 0; i < steps_.size(); ++i) {
      std::vector<const Tensor*> in;
      for (int k : steps_[i]->inputs) in.push_back(k < 0 ? &input : &p.tensors[k]);
      steps_[i]->record(*p.seq, in, p.tensors[i]);
    }
    p.bound_input = std::make_unique<Tensor>(input);
  }
  p.seq->submit();
  return p.outputs;
}

std::vector<Network::LayerTime> Network::profile(const Tensor& input) {
  Plan& p = plan_for(input.shape());
  Sequence seq(device_);
  seq.enable_timestamps(static_cast<uint32_t>(steps_.size() * 8 + 16));
  std::vector<size_t> ends;
  for (size_t i = 0; i < steps_.size(); ++i) {
    std::vector<const Tensor*> in;
    for (int k : steps_[i]->inputs) in.push_back(k < 0 ? &input : &p.tensors[k]);
    steps_[i]->record(seq, in, p.tensors[i]);
    ends.push_back(seq.dispatch_count());
  }
  seq.submit();
  auto t = seq.timings();
  std::vector<LayerTime> out;
  size_t d = 0;
  for (size_t i = 0; i < steps_.size(); ++i) {
    LayerTime lt{steps_[i]->name, steps_[i]->type, p.tensors[i].shape().str(), 0,
                 steps_[i]->flops_per_output * p.tensors[i].numel()};
    for (; d < ends[i] && d < t.size(); ++d) lt.ms += t[d].second;
    out.push_back(lt);
  }
  return out;
}

std::vector<Shape> Network::output_shapes(const Shape& input) {
  Plan& p = plan_for(input);
  std::vector<Shape> out;
  for (auto* t : p.outputs) out.push_back(t->shape());
  return out;
}

double Network::flops(const Shape& input) {
  Plan& p = plan_for(input);
  double f = 0;
  for (size_t i = 0; i < steps_.size(); ++i) f += steps_[i]->flops_per_output * p.tensors[i].numel();
  return f;
}

}  // namespace dpod::net
