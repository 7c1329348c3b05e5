#include "pipeline/trainer.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <stdexcept>

#include "runtime/graph_layers.h"
#include "runtime/layer_params.h"
#include "runtime/ops/backward.h"
#include "runtime/ops/batchnorm_train.h"
#include "runtime/ops/conv2d_backward.h"
#include "runtime/ops/elementwise.h"
#include "runtime/ops/loss.h"
#include "runtime/ops/pixel_select.h"
#include "runtime/ops/pooling.h"
#include "runtime/ops/tensor_ops.h"

namespace dpod::train {
using vk::Sequence;
using vk::Shape;
using vk::Tensor;
namespace ops = vk::ops;

namespace {
constexpr int32_t kIgnore = -1;

bool matches(const std::string& name, const std::vector<std::string>& patterns) {
  for (const auto& p : patterns) {
    if (!p.empty() && p.back() == '*' ? name.rfind(p.substr(0, p.size() - 1), 0) == 0 : name == p)
      return true;
  }
  return false;
}
}  // namespace

// One layer (graph::Node; its inputs: -1 is the image) and what only this graph's layers need.
struct GraphTrainer::Node : graph::Node {
  bool frozen = false;
  // Some parameter at or before this node trains: its output needs a gradient. Where nothing upstream
  // trains (a frozen encoder's first layers), the backward pass stops: those layers run forward only.
  bool requires_grad = false;
  // A convolution's forward with the ReLU or ReLU6 after it fused (shaders/conv2d*.comp,
  // depthwise_conv.comp): it writes the activation's output (node `fused_into`), whose forward then records
  // nothing.
  std::unique_ptr<ops::Conv2d> fused;
  int fused_into = -1;
  bool fused_away = false;
  // A U/V head on selected object pixels (LossWeights::uv_pixels): its input gathered there, and the
  // gradient with respect to that gathered input.
  std::unique_ptr<Tensor> gathered, gathered_grad;
};

struct GraphTrainer::Impl : graph::GraphView {
  vk::Device& dev;
  net::Description desc;
  LossWeights lw;
  std::vector<Node> nodes;
  std::vector<int> heads;  // node indices of mask, u, v
  ops::Adam adam;
  std::unique_ptr<ops::SoftmaxCrossEntropy> loss[3];
  std::unique_ptr<Tensor> labels[3], loss_value[3];
  std::unique_ptr<Tensor> selected, selected_labels[3];  // uv_pixels > 0: pixel indices, u and v labels
  const vk::ComputePipeline* head_labels;
  std::unique_ptr<Sequence> train_seq, eval_seq;
  const Tensor *image = nullptr, *mask = nullptr, *u = nullptr, *v = nullptr;

  Impl(vk::Device& d, const net::Description& description, LossWeights w, ops::AdamParams ap)
      : dev(d),
        desc(description),
        lw(w),
        adam(d, ap),
        head_labels(&d.pipeline("head_labels.comp", 6, 7 * 4, {8, 8, 1})) {}

  const Tensor& input_of(const Node& n, size_t k) const {
    if (n.gathered && k == 0) return *n.gathered;
    return n.inputs[k] < 0 ? *image : *nodes[n.inputs[k]].out;
  }

  // graph::GraphView. Input -1 is the image; a U/V head's first convolution reads its input gathered at the
  // selected object pixels, and its input gradient is scattered back there.
  vk::Device& device() const override { return dev; }
  const Tensor& input(const graph::Node& n, size_t k) const override {
    return input_of(static_cast<const Node&>(n), k);
  }
  void into_input(Sequence& s, graph::Node& gn, size_t k,
                  const std::function<void(Tensor&, bool)>& record) override {
    Node& n = static_cast<Node&>(gn);
    const int src = n.inputs[k];
    if (src < 0 || !nodes[src].requires_grad) return;  // the image and frozen prefixes need no gradient
    Node& m = nodes[src];
    if (n.gathered && k == 0) {
      record(*n.gathered_grad, false);
      ops::record_scatter_pixels(s, *n.gathered_grad, *selected, *m.grad, m.grad_written);
    } else {
      record(*m.grad, m.grad_written);
    }
    m.grad_written = true;
  }
  std::vector<graph::InputGrad> input_grads(graph::Node& n) override {
    std::vector<graph::InputGrad> out;
    for (int src : n.inputs) {
      if (src < 0) throw std::runtime_error("trainer: concatenating the input image is not supported");
      Node& m = nodes[src];
      out.push_back({m.grad->view(m.grad->shape()), m.grad_written, m.requires_grad});  // frozen taps: none
      if (m.requires_grad) m.grad_written = true;
    }
    return out;
  }
  bool trains(const graph::Node& n) const override { return !static_cast<const Node&>(n).frozen; }

  void record_forward(Sequence& s, bool update_running) {
    for (auto& n : nodes) {
      s.set_scope(n.layer->name);  // profile labels per layer
      if (n.fused_away) continue;
      if (n.fused) {
        n.fused->record_pack(s, *n.param("weight"), n.param("bias"));
        n.fused->record(s, input_of(n, 0), *nodes[n.fused_into].out);
        continue;
      }
      if (n.gathered) ops::record_gather_pixels(s, *nodes[n.inputs[0]].out, *selected, *n.gathered);
      graph::layer_kind(n.layer->type).forward(*this, s, n, {true, update_running});
    }
    s.set_scope("");
  }

  // The targets at the heads' resolution (and the selected object pixels): before the forward pass, which
  // gathers the U/V heads' inputs at those pixels.
  void record_labels(Sequence& s) {
    const Shape& hs = nodes[heads[0]].out->shape();
    const int N = static_cast<int>(hs.n()), h = static_cast<int>(hs.h()), w = static_cast<int>(hs.w());
    const Shape& ts = mask->shape();
    const int H = static_cast<int>(ts.h()), W = static_cast<int>(ts.w());
    int32_t push[7] = {N, H, W, h, w, H / h, kIgnore};
    s.set_scope("labels");
    s.dispatch(*head_labels,
               {&mask->buffer(), &u->buffer(), &v->buffer(), &labels[0]->buffer(), &labels[1]->buffer(),
                &labels[2]->buffer()},
               push, sizeof(push), (w + 7) / 8, (h + 7) / 8, N);
    if (selected)
      ops::record_select_pixels(s, *labels[1], *labels[2], static_cast<int>(nodes[heads[1]].out->shape().c()),
                                kIgnore, *selected, *selected_labels[1], *selected_labels[2]);
    s.set_scope("");
  }

  void record_losses(Sequence& s, bool backward) {
    const float scale[3] = {lw.mask, lw.u, lw.v};
    for (int k = 0; k < 3; ++k) {
      Node& head = nodes[heads[k]];
      const Tensor& lab = k > 0 && selected ? *selected_labels[k] : *labels[k];
      s.set_scope("loss " + head.layer->name);
      loss[k]->record_forward(s, *head.out, lab, *loss_value[k]);
      if (backward) loss[k]->record_backward(s, *head.out, lab, *head.grad, scale[k], false);
    }
    s.set_scope("");
  }

  // With uv_pixels, head k (U or V) runs on the selected object pixels from the first layer of its own chain:
  // the head and the layers "<head>_*" before it (DpodNetConfig::head_width), all per pixel (1x1 convolutions
  // with stride 1, ReLU). Batch norm there would count the unused columns. Returns that layer's node.
  int selected_chain_start(int k) const {
    int g = heads[k];
    const std::string prefix = nodes[g].layer->name + "_";
    for (;;) {
      const Node& n = nodes[g];
      const std::string& t = n.layer->type;
      const auto& cp = n.conv ? n.conv->params() : vk::ops::Conv2dParams{};
      const bool conv1x1 =
          t == "conv2d" && cp.kernel_h == 1 && cp.kernel_w == 1 && cp.stride_h == 1 && cp.stride_w == 1;
      if ((!conv1x1 && t != "relu") || n.inputs.size() != 1 || n.inputs[0] < 0)
        throw std::runtime_error(
            "trainer: uv_pixels needs the U and V heads made of 1x1 convolutions and ReLU, got '" +
            n.layer->name + "' (" + t + ")");
      const int src = n.inputs[0];
      if (nodes[src].layer->name.rfind(prefix, 0) != 0) {
        if (!conv1x1)
          throw std::runtime_error(
              "trainer: with uv_pixels a head chain must start with a 1x1 convolution, got '" +
              n.layer->name + "'");
        return g;
      }
      g = src;
    }
  }

  void record_backward(Sequence& s) {
    for (auto& n : nodes) n.grad_written = false;
    for (int h : heads) nodes[h].grad_written = true;
    for (int i = static_cast<int>(nodes.size()) - 1; i >= 0; --i) {
      Node& n = nodes[i];
      if (!n.grad_written || !n.requires_grad) continue;  // feeds no loss, or nothing before it trains
      s.set_scope(n.layer->name + " backward");
      graph::layer_kind(n.layer->type).backward(*this, s, n);
    }
  }

  // A ReLU or ReLU6 that is the sole reader of a convolution is fused into the convolution's forward (a pass
  // over the activations saved: 9% of a training step on MobileNetV2's first layers). The backward needs
  // nothing the fusion drops: the activation's gradient reads the activation's own output, and the
  // convolution's gradients read its input and the activation's input gradient.
  void fuse_activations() {
    std::vector<int> readers(nodes.size(), 0);
    for (const auto& n : nodes)
      for (int src : n.inputs)
        if (src >= 0) ++readers[src];
    for (int h : heads) ++readers[h];
    // The first convolution of a U/V head chain on selected pixels gathers its input in its forward (a
    // chain that cannot run on selected pixels is refused by bind, with its reason).
    std::vector<int> gathers;
    if (lw.uv_pixels > 0)
      for (int k = 1; k < 3; ++k) try {
          gathers.push_back(selected_chain_start(k));
        } catch (const std::runtime_error&) {
        }
    for (size_t i = 0; i < nodes.size(); ++i) {
      Node& a = nodes[i];
      const std::string& t = a.layer->type;
      const bool relu6 = t == "clip" && a.lo == 0.0f && a.hi == 6.0f;
      if ((t != "relu" && !relu6) || a.inputs.size() != 1 || a.inputs[0] < 0) continue;
      Node& c = nodes[a.inputs[0]];
      if (c.layer->type != "conv2d" || readers[a.inputs[0]] != 1 ||
          std::find(gathers.begin(), gathers.end(), a.inputs[0]) != gathers.end())
        continue;
      ops::Conv2dParams p = c.conv->params();
      p.relu = !relu6, p.relu6 = relu6;
      c.fused = std::make_unique<ops::Conv2d>(dev, p, c.params.size() > 1);
      c.fused_into = int(i);
      a.fused_away = true;
    }
  }

  LossTerms read_losses() const {
    LossTerms l;
    l.mask = loss_value[0]->download()[0];
    l.u = loss_value[1]->download()[0];
    l.v = loss_value[2]->download()[0];
    l.total = lw.mask * l.mask + lw.u * l.u + lw.v * l.v;
    return l;
  }
};

GraphTrainer::GraphTrainer(vk::Device& dev, const net::Description& d, LossWeights lw, ops::AdamParams ap,
                           std::vector<std::string> frozen, std::map<std::string, float> lr_scales)
    : impl_(std::make_unique<Impl>(dev, d, lw, ap)) {
  Impl& m = *impl_;
  const auto& layers = m.desc.layers;
  if (layers.empty() || layers[0].type != "input")
    throw std::runtime_error("trainer: the first layer must be the input");
  if (m.desc.outputs.size() != 3)
    throw std::runtime_error("trainer: the network must have three outputs (mask, u, v logits)");
  std::map<std::string, int> index{{layers[0].name, -1}};  // the input layer has no node
  graph::add_nodes(layers, 1, index, m.nodes, "trainer", [&](const net::Layer& l, Node& n) {
    // The input normalisation of an imported encoder is fixed and reads the image (it has no backward).
    if (l.type == "scale_shift" && (n.inputs.size() != 1 || n.inputs[0] >= 0))
      throw std::runtime_error("scale_shift must read the image");
    graph::layer_kind(l.type).init(dev, l, n);
  });
  for (const auto& o : m.desc.outputs) {
    auto it = index.find(o);
    if (it == index.end() || it->second < 0)
      throw std::runtime_error("trainer: output '" + o + "' is not a layer");
    m.heads.push_back(it->second);
  }
  for (auto& n : m.nodes) {
    n.frozen = matches(n.layer->name, frozen);
    float scale = 1.0f;
    for (const auto& [pattern, s] : lr_scales)
      if (matches(n.layer->name, {pattern})) scale = s;
    for (auto& prm : n.params) m.adam.add(*prm.value, *prm.grad, n.frozen, scale);
    n.requires_grad = !n.frozen && !n.params.empty();
    for (int src : n.inputs) n.requires_grad = n.requires_grad || (src >= 0 && m.nodes[src].requires_grad);
  }
  m.fuse_activations();
}

GraphTrainer::~GraphTrainer() = default;

void GraphTrainer::bind(const Tensor& image, const Tensor& mask, const Tensor& u, const Tensor& v) {
  Impl& m = *impl_;
  m.image = &image, m.mask = &mask, m.u = &u, m.v = &v;
  // Shapes, then every activation and gradient tensor, allocated once per batch shape.
  std::vector<Shape> shapes;
  const int64_t M = m.lw.uv_pixels;
  if (M < 0) throw std::runtime_error("trainer: uv_pixels must be >= 0");
  int gather_at[3] = {-1, -1, -1};
  if (M > 0)
    for (int k = 1; k < 3; ++k) gather_at[k] = m.selected_chain_start(k);
  for (size_t i = 0; i < m.nodes.size(); ++i) {
    Node& n = m.nodes[i];
    auto in = [&](size_t k) { return n.inputs[k] < 0 ? image.shape() : shapes[n.inputs[k]]; };
    const std::string& t = n.layer->type;
    const bool gather_here = M > 0 && (int(i) == gather_at[1] || int(i) == gather_at[2]);
    Shape s;
    try {
      if (gather_here) {
        const Shape gs{1, in(0).c(), 1, M};
        if (!n.gathered || n.gathered->shape() != gs) {
          n.gathered = std::make_unique<Tensor>(m.dev, gs);
          n.gathered_grad = std::make_unique<Tensor>(m.dev, gs);
        }
        s = n.conv->output_shape(gs);
      } else {
        std::vector<Shape> ins;
        for (size_t k = 0; k < n.inputs.size(); ++k) ins.push_back(in(k));
        s = graph::layer_kind(t).output_shape(m.dev, n, ins);
      }
    } catch (const std::exception& e) {
      throw std::runtime_error("trainer: layer '" + n.layer->name + "' with input " + in(0).str() + ": " +
                               e.what());
    }
    shapes.push_back(s);
    if (!n.out || n.out->shape() != s) {
      n.out = std::make_unique<Tensor>(m.dev, s);
      n.grad = std::make_unique<Tensor>(m.dev, s);
    }
    if (t == "batchnorm") n.scratch = std::make_unique<Tensor>(m.dev, in(0));
  }
  const Shape& hs = shapes[m.heads[0]];
  const Shape& ts = mask.shape();
  if (ts.rank() != 4 || ts.c() != 1 || u.shape() != ts || v.shape() != ts || ts.n() != image.shape().n() ||
      ts.h() != image.shape().h() || ts.w() != image.shape().w())
    throw std::runtime_error("trainer: targets must be N x 1 x H x W like the image " + image.shape().str() +
                             ", got mask " + ts.str() + ", u " + u.shape().str() + ", v " + v.shape().str());
  if (ts.h() % hs.h() != 0 || ts.w() % hs.w() != 0 || ts.h() / hs.h() != ts.w() / hs.w())
    throw std::runtime_error("trainer: head resolution " + hs.str() + " does not divide the target's " +
                             ts.str());
  const int classes[3] = {static_cast<int>(shapes[m.heads[0]].c()), static_cast<int>(shapes[m.heads[1]].c()),
                          static_cast<int>(shapes[m.heads[2]].c())};
  for (int k = 0; k < 3; ++k) {
    ops::CrossEntropyParams cp;
    if (k == 0) {
      cp.class_weights = ops::mask_class_weights(classes[0], m.lw.background);
    } else {
      cp.ignore_index = kIgnore;
      cp.label_sigma = m.lw.uv_sigma;
      cp.circular = k == 1;  // u is an azimuth (spherical and cylindrical projections)
    }
    m.loss[k] = std::make_unique<ops::SoftmaxCrossEntropy>(m.dev, classes[k], cp);
    m.labels[k] = std::make_unique<Tensor>(m.dev, Shape{hs.n(), hs.h(), hs.w()});
    m.loss_value[k] = std::make_unique<Tensor>(m.dev, Shape{1});
  }
  m.selected.reset();
  if (M > 0) {
    m.selected = std::make_unique<Tensor>(m.dev, Shape{M});
    for (int k = 1; k < 3; ++k) m.selected_labels[k] = std::make_unique<Tensor>(m.dev, Shape{1, 1, M});
  }
  m.train_seq = std::make_unique<Sequence>(m.dev);
  if (profiling_) m.train_seq->enable_timestamps(16384);
  m.record_labels(*m.train_seq);
  m.record_forward(*m.train_seq, true);
  m.record_losses(*m.train_seq, true);
  m.record_backward(*m.train_seq);
  m.train_seq->set_scope("adam");
  m.adam.record(*m.train_seq);
  m.train_seq->set_scope("");
  m.eval_seq.reset();
}

LossTerms GraphTrainer::step() {
  Impl& m = *impl_;
  if (!m.train_seq) throw std::runtime_error("trainer: bind() the batch tensors before step()");
  m.adam.next_step();
  m.train_seq->submit();
  return m.read_losses();
}

LossTerms GraphTrainer::evaluate() {
  Impl& m = *impl_;
  if (!m.train_seq) throw std::runtime_error("trainer: bind() the batch tensors before evaluate()");
  if (!m.eval_seq) {
    m.eval_seq = std::make_unique<Sequence>(m.dev);
    m.record_labels(*m.eval_seq);
    m.record_forward(*m.eval_seq, false);
    m.record_losses(*m.eval_seq, false);
  }
  m.eval_seq->submit();
  return m.read_losses();
}

std::vector<std::pair<std::string, double>> GraphTrainer::profile() const {
  std::map<std::string, double> by;
  if (impl_->train_seq)
    for (const auto& [name, ms] : impl_->train_seq->timings()) by[name] += ms;
  std::vector<std::pair<std::string, double>> out(by.begin(), by.end());
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) { return a.second > b.second; });
  return out;
}

std::vector<vk::Sequence::Timing> GraphTrainer::profile_details() const {
  return impl_->train_seq ? impl_->train_seq->timing_details() : std::vector<vk::Sequence::Timing>{};
}

std::map<std::string, double> GraphTrainer::conv_flops() const {
  std::map<std::string, double> out;
  for (const auto& n : impl_->nodes) {
    if (!n.conv || !n.out) continue;
    const ops::Conv2dParams& p = n.conv->params();
    const Shape& y = n.out->shape();
    if (y.rank() != 4) continue;
    out[n.layer->name] =
        2.0 * double(y.n()) * y.c() * y.h() * y.w() * (p.in_channels / p.groups) * p.kernel_h * p.kernel_w;
  }
  return out;
}

std::map<std::string, std::map<std::string, std::vector<float>>> GraphTrainer::gradients() const {
  std::map<std::string, std::map<std::string, std::vector<float>>> out;
  for (const auto& n : impl_->nodes)
    for (const auto& prm : n.params)
      if (prm.grad) out[n.layer->name][prm.name] = prm.grad->download();
  return out;
}

int GraphTrainer::steps_done() const {
  return impl_->adam.step();
}

size_t GraphTrainer::parameter_count() const {
  return graph::count_parameters(impl_->nodes);
}

size_t GraphTrainer::trained_parameter_count() const {
  return graph::count_trained_parameters(impl_->nodes);
}

// nodes[i] is layer i + 1: the input layer has no node.
net::Description GraphTrainer::export_description(bool optimizer) const {
  return graph::export_weights_and_adam(impl_->nodes, 1, impl_->desc, impl_->adam, optimizer);
}

void GraphTrainer::restore_optimizer(const net::Description& d) {
  graph::restore_adam(impl_->nodes, 1, impl_->desc, d, impl_->adam);
}

}  // namespace dpod::train
