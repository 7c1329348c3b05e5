#include "runtime/graph_layers.h"

#include <map>
#include <stdexcept>

#include "runtime/layer_params.h"
#include "runtime/ops/elementwise.h"
#include "runtime/ops/pooling.h"
#include "runtime/ops/tensor_ops.h"

namespace dpod::train::graph {
using vk::Sequence;
using vk::Shape;
using vk::Tensor;
namespace ops = vk::ops;

namespace {

void no_setup(vk::Device&, const net::Layer&, Node&) {}

// A concatenation with a vector among its inputs (N x k pose vectors with pooled features or a flattened
// map, as the refiner's heads have) is one of N x total vectors; maps alone are concatenated along the
// layer's axis.
bool flat_concat(const std::vector<Shape>& inputs) {
  for (const auto& s : inputs)
    if (s.dims.size() <= 2) return true;
  return false;
}
bool flat_concat(const GraphView& g, const Node& n) {
  std::vector<Shape> shapes;
  for (size_t k = 0; k < n.inputs.size(); ++k) shapes.push_back(g.input(n, k).shape());
  return flat_concat(shapes);
}
Shape same_shape(vk::Device&, const Node&, const std::vector<Shape>& in) {
  return in.at(0);
}
Tensor flat(const Tensor& t) {
  return t.view(Shape{t.shape().dims[0], t.numel() / t.shape().dims[0]});
}

LayerKind conv2d() {
  return {
      [](vk::Device& dev, const net::Layer& l, Node& n) { init_trainable(dev, l, n); },
      [](vk::Device&, const Node& n, const std::vector<Shape>& in) { return n.conv->output_shape(in.at(0)); },
      [](GraphView& g, Sequence& s, Node& n, const ForwardMode&) {
        n.conv->record_forward(s, g.input(n, 0), *n.param("weight"), n.param("bias"), *n.out);
      },
      [](GraphView& g, Sequence& s, Node& n) {
        const Tensor& dy = *n.grad;
        Tensor* w = n.param("weight");
        if (g.trains(n)) {
          n.conv->record_weight_grad(s, g.input(n, 0), dy, *n.params[0].grad);
          if (n.params.size() > 1) n.conv->record_bias_grad(s, dy, *n.params[1].grad);
        }
        g.into_input(s, n, 0, [&](Tensor& dx, bool acc) { n.conv->record_input_grad(s, dy, *w, dx, acc); });
      }};
}

LayerKind batchnorm() {
  return {[](vk::Device& dev, const net::Layer& l, Node& n) { init_trainable(dev, l, n); }, same_shape,
          [](GraphView& g, Sequence& s, Node& n, const ForwardMode& mode) {
            const Tensor& x = g.input(n, 0);
            if (mode.batch_statistics)
              n.bn->record_forward(s, x, *n.param("scale"), *n.param("bias"), *n.running_mean, *n.running_var,
                                   *n.out, mode.update_running);
            else
              n.bn->record_inference(s, x, *n.param("scale"), *n.param("bias"), *n.running_mean,
                                     *n.running_var, *n.out, n.layer->params.value("eps", 1e-5f));
          },
          [](GraphView& g, Sequence& s, Node& n) {
            g.into_input(s, n, 0, [&](Tensor& dx, bool acc) {
              // dgamma and dbeta are overwritten even when dx adds: go through scratch then.
              Tensor& target = acc ? *n.scratch : dx;
              n.bn->record_backward(s, g.input(n, 0), *n.grad, *n.param("scale"), target, *n.params[0].grad,
                                    *n.params[1].grad, false);
              if (acc) ops::record_accumulate(s, target, dx, true);
            });
          }};
}

LayerKind fc() {
  return {
      [](vk::Device& dev, const net::Layer& l, Node& n) { init_trainable(dev, l, n); },
      [](vk::Device&, const Node& n, const std::vector<Shape>& in) { return n.fc->output_shape(in.at(0)); },
      [](GraphView& g, Sequence& s, Node& n, const ForwardMode&) {
        n.fc->record_forward(s, g.input(n, 0), *n.param("weight"), n.param("bias"), *n.out);
      },
      [](GraphView& g, Sequence& s, Node& n) {
        const Tensor& x = g.input(n, 0);
        Tensor* w = n.param("weight");
        if (g.trains(n)) {
          Tensor* db = n.params.size() > 1 ? n.params[1].grad.get() : nullptr;
          n.fc->record_backward(s, x, *n.grad, *w, nullptr, n.params[0].grad.get(), db, false);
        }
        g.into_input(s, n, 0, [&](Tensor& dx, bool acc) {
          n.fc->record_backward(s, x, *n.grad, *w, &dx, nullptr, nullptr, acc);
        });
      }};
}

LayerKind maxpool() {
  return {
      [](vk::Device& dev, const net::Layer& l, Node& n) { init_trainable(dev, l, n); },
      [](vk::Device&, const Node& n, const std::vector<Shape>& in) { return n.pool->output_shape(in.at(0)); },
      [](GraphView& g, Sequence& s, Node& n, const ForwardMode&) {
        n.pool->record_forward(s, g.input(n, 0), *n.out);
      },
      [](GraphView& g, Sequence& s, Node& n) {
        g.into_input(s, n, 0, [&](Tensor& dx, bool acc) { n.pool->record_backward(s, *n.grad, dx, acc); });
      }};
}

LayerKind relu() {
  return {no_setup, same_shape,
          [](GraphView& g, Sequence& s, Node& n, const ForwardMode&) {
            ops::Relu(g.device()).record(s, g.input(n, 0), *n.out);
          },
          [](GraphView& g, Sequence& s, Node& n) {
            const ops::ReluBackward rb(g.device());
            g.into_input(s, n, 0, [&](Tensor& dx, bool acc) { rb.record(s, *n.out, *n.grad, dx, acc); });
          }};
}

LayerKind clip() {
  return {[](vk::Device&, const net::Layer& l, Node& n) { std::tie(n.lo, n.hi) = net::clip_bounds(l); },
          same_shape,
          [](GraphView& g, Sequence& s, Node& n, const ForwardMode&) {
            ops::Clip(g.device(), n.lo, n.hi).record(s, g.input(n, 0), *n.out);
          },
          [](GraphView& g, Sequence& s, Node& n) {
            const ops::ClipBackward cb(g.device(), n.lo, n.hi);
            g.into_input(s, n, 0, [&](Tensor& dx, bool acc) { cb.record(s, *n.out, *n.grad, dx, acc); });
          }};
}

// The fixed input normalisation of an imported encoder, y = x * scale + shift: it reads the image, which
// needs no gradient, so it has no backward.
LayerKind scale_shift() {
  return {[](vk::Device& dev, const net::Layer& l, Node& n) {
            const auto& sc = l.weights.at("scale");
            n.scale_shift = std::make_unique<ops::BatchNorm>(dev, sc, l.weights.at("shift"),
                                                             std::vector<float>(sc.size(), 0.0f),
                                                             std::vector<float>(sc.size(), 1.0f), 0.0f);
          },
          same_shape,
          [](GraphView& g, Sequence& s, Node& n, const ForwardMode&) {
            n.scale_shift->record(s, g.input(n, 0), *n.out);
          },
          [](GraphView& g, Sequence& s, Node& n) {
            g.into_input(s, n, 0, [&](Tensor&, bool) {
              throw std::runtime_error("layer '" + n.layer->name +
                                       "': scale_shift must read the image (no backward)");
            });
          }};
}

LayerKind upsample() {
  return {[](vk::Device&, const net::Layer& l, Node& n) { n.scale = l.params.value("scale", 2.0f); },
          [](vk::Device& dev, const Node& n, const std::vector<Shape>& in) {
            return ops::ResizeBilinear(dev, n.scale, n.scale).output_shape(in.at(0));
          },
          [](GraphView& g, Sequence& s, Node& n, const ForwardMode&) {
            ops::ResizeBilinear(g.device(), n.scale, n.scale).record(s, g.input(n, 0), *n.out);
          },
          [](GraphView& g, Sequence& s, Node& n) {
            const ops::ResizeBilinearBackward rb(g.device(), n.scale, n.scale);
            g.into_input(s, n, 0, [&](Tensor& dx, bool acc) { rb.record(s, *n.grad, dx, acc); });
          }};
}

LayerKind concat() {
  return {[](vk::Device&, const net::Layer& l, Node& n) { n.axis = l.params.value("axis", 1); },
          [](vk::Device& dev, const Node& n, const std::vector<Shape>& in) {
            if (!flat_concat(in)) return ops::Concat(dev, n.axis).output_shape(in);
            const int64_t N = in.at(0).dims.at(0);
            int64_t c = 0;
            for (const auto& s : in) {
              if (s.dims.at(0) != N)
                throw std::runtime_error("batch sizes " + in[0].str() + " and " + s.str() + " differ");
              c += s.numel() / N;
            }
            return Shape{N, c};
          },
          [](GraphView& g, Sequence& s, Node& n, const ForwardMode&) {
            const bool fl = flat_concat(g, n);
            std::vector<Tensor> views;
            for (size_t k = 0; k < n.inputs.size(); ++k)
              views.push_back(fl ? flat(g.input(n, k)) : g.input(n, k).view(g.input(n, k).shape()));
            std::vector<const Tensor*> xs;
            for (const auto& v : views) xs.push_back(&v);
            Tensor y = fl ? flat(*n.out) : n.out->view(n.out->shape());
            ops::Concat(g.device(), fl ? 1 : n.axis).record(s, xs, y);
          },
          [](GraphView& g, Sequence& s, Node& n) {
            const bool fl = flat_concat(g, n);
            std::vector<InputGrad> targets = g.input_grads(n);
            std::vector<Tensor> views;
            std::vector<Tensor*> dxs;
            std::vector<bool> acc, needed;
            views.reserve(targets.size());
            for (auto& t : targets) {
              views.push_back(fl ? flat(t.target) : t.target);
              acc.push_back(t.accumulate);
              needed.push_back(t.needed);
            }
            for (auto& v : views) dxs.push_back(&v);
            ops::ConcatBackward(g.device(), fl ? 1 : n.axis)
                .record(s, fl ? flat(*n.grad) : n.grad->view(n.grad->shape()), dxs, acc, &needed);
          }};
}

// add and sub: y = a + b, y = a - b.
LayerKind add_or_sub(float sign) {
  return {no_setup,
          [](vk::Device&, const Node&, const std::vector<Shape>& in) {
            return ops::Add::output_shape(in.at(0), in.at(1));
          },
          [sign](GraphView& g, Sequence& s, Node& n, const ForwardMode&) {
            if (sign > 0) {
              ops::Add(g.device()).record(s, g.input(n, 0), g.input(n, 1), *n.out);
            } else {
              ops::record_accumulate(s, g.input(n, 0), *n.out, false, 1.0f);
              ops::record_accumulate(s, g.input(n, 1), *n.out, true, -1.0f);
            }
          },
          [sign](GraphView& g, Sequence& s, Node& n) {
            for (size_t k = 0; k < 2; ++k) {
              const float f = k == 1 ? sign : 1.0f;
              g.into_input(s, n, k,
                           [&](Tensor& dx, bool acc) { ops::record_accumulate(s, *n.grad, dx, acc, f); });
            }
          }};
}

LayerKind global_avgpool() {
  return {no_setup,
          [](vk::Device&, const Node&, const std::vector<Shape>& in) {
            return ops::GlobalAvgPool::output_shape(in.at(0));
          },
          [](GraphView& g, Sequence& s, Node& n, const ForwardMode&) {
            ops::GlobalAvgPool(g.device()).record(s, g.input(n, 0), *n.out);
          },
          [](GraphView& g, Sequence& s, Node& n) {
            const ops::GlobalAvgPoolBackward gb(g.device());
            g.into_input(s, n, 0, [&](Tensor& dx, bool acc) { gb.record(s, *n.grad, dx, acc); });
          }};
}

const std::map<std::string, LayerKind>& registry() {
  static const std::map<std::string, LayerKind> kinds = {
      {"conv2d", conv2d()},           {"batchnorm", batchnorm()}, {"fc", fc()},
      {"maxpool", maxpool()},         {"relu", relu()},           {"clip", clip()},
      {"scale_shift", scale_shift()}, {"upsample", upsample()},   {"concat", concat()},
      {"add", add_or_sub(1.0f)},      {"sub", add_or_sub(-1.0f)}, {"global_avgpool", global_avgpool()},
  };
  return kinds;
}

}  // namespace

const LayerKind& layer_kind(const std::string& type) {
  const auto& r = registry();
  const auto it = r.find(type);
  if (it == r.end()) throw std::runtime_error("layer type '" + type + "' cannot be trained");
  return it->second;
}

std::vector<std::string> layer_types() {
  std::vector<std::string> out;
  for (const auto& [name, kind] : registry()) out.push_back(name);
  return out;
}

}  // namespace dpod::train::graph
