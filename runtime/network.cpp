#include "runtime/network.h"

#include "runtime/layer_params.h"

#include <cmath>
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

namespace {


const std::vector<float>& weight(const Layer& l, const char* key) {
  auto it = l.weights.find(key);
  if (it == l.weights.end()) throw std::runtime_error("layer '" + l.name + "' (" + l.type + ") has no '" + key + "' weights");
  return it->second;
}


}  // namespace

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
std::unique_ptr<Network::Step> make_step(Op&& op, S s, R r) {
  return std::make_unique<LambdaStep<std::decay_t<Op>, R, S>>(std::forward<Op>(op), s, r);
}

// Unary layer whose op has output_shape(Shape) and record(seq, in, out).
template <typename Op>
std::unique_ptr<Network::Step> unary(Op&& op) {
  return make_step(
      std::forward<Op>(op), [](auto& o, const std::vector<Shape>& in) { return o.output_shape(in[0]); },
      [](auto& o, Sequence& s, const std::vector<const Tensor*>& in, Tensor& out) { o.record(s, *in[0], out); });
}

}  // namespace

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
  std::map<std::string, int> consumers;
  std::set<std::string> outputs(desc_.outputs.begin(), desc_.outputs.end());
  for (const auto& l : layers)
    for (const auto& i : l.inputs) consumers[i]++;

  std::map<std::string, int> step_of;  // layer name -> step index (-1: network input)
  std::map<std::string, size_t> layer_index;
  for (size_t i = 0; i < layers.size(); ++i) layer_index[layers[i].name] = i;
  std::set<std::string> absorbed;  // layers folded into their producer

  // A layer may be absorbed into its single producer when that producer feeds nothing else.
  auto sole_consumer = [&](size_t i, const char* type) -> const Layer* {
    const Layer& l = layers[i];
    if (consumers[l.name] != 1 || outputs.count(l.name)) return nullptr;
    for (size_t j = i + 1; j < layers.size(); ++j)
      if (layers[j].type == type && layers[j].inputs.size() == 1 && layers[j].inputs[0] == l.name) return &layers[j];
    return nullptr;
  };

  for (size_t i = 0; i < layers.size(); ++i) {
    const Layer& l = layers[i];
    if (absorbed.count(l.name)) continue;
    try {
      if (l.type == "input") {
        if (i != 0) throw std::runtime_error("only one input layer is supported");
        step_of[l.name] = -1;
        continue;
      }
      std::vector<int> in;
      for (const auto& name : l.inputs) {
        auto it = step_of.find(name);
        if (it == step_of.end()) throw std::runtime_error("input '" + name + "' is not an earlier layer");
        in.push_back(it->second);
      }
      const auto& p = l.params;
      std::unique_ptr<Step> step;
      std::string alias = l.name;  // the name later layers use for this step's output
      if (l.type == "conv2d") {
        vk::ops::Conv2dParams cp = conv2d_params(l);
        std::vector<float> w = weight(l, "weight");
        std::vector<float> b = l.weights.count("bias") ? l.weights.at("bias") : std::vector<float>{};
        // Fold a following batch normalization: w' = w * s, b' = (b - mean) * s + beta, s = gamma / sqrt(var + eps).
        std::string out_name = l.name;
        if (const Layer* bn = sole_consumer(i, "batchnorm")) {
          const auto &g = weight(*bn, "scale"), &beta = weight(*bn, "bias"), &mu = weight(*bn, "mean"),
                     &var = weight(*bn, "var");
          const double eps = bn->params.value("eps", 1e-5);
          if (g.size() != static_cast<size_t>(cp.out_channels))
            throw std::runtime_error("batchnorm '" + bn->name + "' has " + std::to_string(g.size()) +
                                     " channels after a convolution of " + std::to_string(cp.out_channels));
          if (b.empty()) b.assign(cp.out_channels, 0.0f);
          const size_t per = w.size() / cp.out_channels;
          for (int k = 0; k < cp.out_channels; ++k) {
            double s = g[k] / std::sqrt(static_cast<double>(var[k]) + eps);
            for (size_t j = 0; j < per; ++j) w[k * per + j] = static_cast<float>(w[k * per + j] * s);
            b[k] = static_cast<float>((b[k] - mu[k]) * s + beta[k]);
          }
          absorbed.insert(bn->name);
          step_of[bn->name] = static_cast<int>(steps_.size());
          out_name = bn->name;
          ++folded_;
          alias = bn->name;
        }
        size_t last = layer_index[out_name];
        if (const Layer* r = sole_consumer(last, "relu")) {
          cp.relu = true;
          absorbed.insert(r->name);
          step_of[r->name] = static_cast<int>(steps_.size());
          ++folded_;
          alias = r->name;
        } else if (const Layer* c = sole_consumer(last, "clip"); c && is_relu6(*c)) {
          cp.relu6 = true;
          absorbed.insert(c->name);
          step_of[c->name] = static_cast<int>(steps_.size());
          ++folded_;
          alias = c->name;
        }
        vk::ops::Conv2d op(device_, cp, w, b);
        double fpo = 2.0 * (cp.in_channels / cp.groups) * cp.kernel_h * cp.kernel_w;
        step = unary(std::move(op));
        step->flops_per_output = fpo;
      } else if (l.type == "batchnorm") {
        step = make_step(
            vk::ops::BatchNorm(device_, weight(l, "scale"), weight(l, "bias"), weight(l, "mean"), weight(l, "var"),
                               p.value("eps", 1e-5f)),
            [](auto&, const std::vector<Shape>& s) { return s[0]; },
            [](auto& o, Sequence& s, const std::vector<const Tensor*>& x, Tensor& y) { o.record(s, *x[0], y); });
      } else if (l.type == "relu") {
        step = make_step(
            vk::ops::Relu(device_), [](auto&, const std::vector<Shape>& s) { return s[0]; },
            [](auto& o, Sequence& s, const std::vector<const Tensor*>& x, Tensor& y) { o.record(s, *x[0], y); });
      } else if (l.type == "clip") {
        step = make_step(
            vk::ops::Clip(device_, clip_bounds(l).first, clip_bounds(l).second),
            [](auto&, const std::vector<Shape>& s) { return s[0]; },
            [](auto& o, Sequence& s, const std::vector<const Tensor*>& x, Tensor& y) { o.record(s, *x[0], y); });
      } else if (l.type == "scale_shift") {
        // y = x * scale + shift per channel: an inference batch norm with mean 0, variance 1, epsilon 0.
        const auto& sc = weight(l, "scale");
        step = make_step(
            vk::ops::BatchNorm(device_, sc, weight(l, "shift"), std::vector<float>(sc.size(), 0.0f),
                               std::vector<float>(sc.size(), 1.0f), 0.0f),
            [](auto&, const std::vector<Shape>& s) { return s[0]; },
            [](auto& o, Sequence& s, const std::vector<const Tensor*>& x, Tensor& y) { o.record(s, *x[0], y); });
      } else if (l.type == "flatten") {
        // N x (everything else), ONNX Flatten with axis 1: the same floats, copied.
        step = make_step(
            0, [](auto&, const std::vector<Shape>& s) { return Shape{s[0].dims[0], s[0].numel() / std::max<int64_t>(s[0].dims[0], 1)}; },
            [](auto&, Sequence& s, const std::vector<const Tensor*>& x, Tensor& y) {
              s.copy(x[0]->buffer(), y.buffer(), static_cast<uint64_t>(y.numel()) * 4);
            });
      } else if (l.type == "avgpool") {
        step = unary(vk::ops::AvgPool2d(device_, avgpool_params(l)));
      } else if (l.type == "maxpool") {
        step = unary(vk::ops::MaxPool2d(device_, maxpool_params(l)));
      } else if (l.type == "upsample") {
        float sc = p.value("scale", 2.0f);
        step = unary(vk::ops::ResizeBilinear(device_, sc, sc));
      } else if (l.type == "concat") {
        step = make_step(
            vk::ops::Concat(device_, p.value("axis", 1)),
            [](auto& o, const std::vector<Shape>& s) { return o.output_shape(s); },
            [](auto& o, Sequence& s, const std::vector<const Tensor*>& x, Tensor& y) { o.record(s, x, y); });
      } else if (l.type == "add") {
        if (l.inputs.size() != 2) throw std::runtime_error("add takes two inputs");
        bool relu = false;
        if (const Layer* r = sole_consumer(i, "relu")) {
          relu = true;
          absorbed.insert(r->name);
          step_of[r->name] = static_cast<int>(steps_.size());
          ++folded_;
        }
        step = make_step(
            vk::ops::Add(device_, relu),
            [](auto&, const std::vector<Shape>& s) { return vk::ops::Add::output_shape(s[0], s[1]); },
            [](auto& o, Sequence& s, const std::vector<const Tensor*>& x, Tensor& y) { o.record(s, *x[0], *x[1], y); });
      } else if (l.type == "global_avgpool") {
        step = make_step(
            vk::ops::GlobalAvgPool(device_),
            [](auto&, const std::vector<Shape>& s) { return vk::ops::GlobalAvgPool::output_shape(s[0]); },
            [](auto& o, Sequence& s, const std::vector<const Tensor*>& x, Tensor& y) { o.record(s, *x[0], y); });
      } else if (l.type == "fc") {
        bool relu = p.value("relu", false);
        if (const Layer* r = sole_consumer(i, "relu")) {
          relu = true;
          absorbed.insert(r->name);
          step_of[r->name] = static_cast<int>(steps_.size());
          ++folded_;
        }
        int fin = p.at("in").get<int>(), fout = p.at("out").get<int>();
        std::vector<float> b = l.weights.count("bias") ? l.weights.at("bias") : std::vector<float>{};
        step = unary(vk::ops::FullyConnected(device_, fin, fout, weight(l, "weight"), b, relu));
        step->flops_per_output = 2.0 * fin;
      } else if (l.type == "softmax") {
        step = make_step(
            vk::ops::Softmax(device_, p.value("axis", 1)), [](auto&, const std::vector<Shape>& s) { return s[0]; },
            [](auto& o, Sequence& s, const std::vector<const Tensor*>& x, Tensor& y) { o.record(s, *x[0], y); });
      } else if (l.type == "argmax") {
        step = unary(vk::ops::Argmax(device_, p.value("axis", 1), true));
      } else {
        throw std::runtime_error("unknown layer type '" + l.type + "'");
      }
      if (step->inputs.empty()) step->inputs = in;
      step->name = l.name;
      step->type = l.type;
      step_of[l.name] = static_cast<int>(steps_.size());
      step_of[alias] = static_cast<int>(steps_.size());
      steps_.push_back(std::move(step));
    } catch (const nlohmann::json::exception& e) {
      throw std::runtime_error("network '" + desc_.name + "', layer '" + l.name + "' (" + l.type +
                               "): bad parameters: " + e.what());
    } catch (const std::exception& e) {
      throw std::runtime_error("network '" + desc_.name + "', layer '" + l.name + "' (" + l.type + "): " + e.what());
    }
  }
  if (desc_.outputs.empty()) throw std::runtime_error("network '" + desc_.name + "' has no outputs");
  for (const auto& o : desc_.outputs) {
    auto it = step_of.find(o);
    if (it == step_of.end() || it->second < 0)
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
