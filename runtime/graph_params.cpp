#include "runtime/graph_params.h"

#include "runtime/layer_params.h"

namespace dpod::train::graph {
using vk::Shape;
using vk::Tensor;
namespace ops = vk::ops;

bool init_trainable(vk::Device& dev, const net::Layer& l, Node& n) {
  auto add_param = [&](const std::string& name, Shape shape) {
    auto it = l.weights.find(name);
    if (it == l.weights.end()) throw std::runtime_error("no '" + name + "' weights");
    if (static_cast<int64_t>(it->second.size()) != shape.numel())
      throw std::runtime_error("'" + name + "' has " + std::to_string(it->second.size()) +
                               " values, expected " + shape.str());
    Param prm{name, std::make_unique<Tensor>(dev, shape), std::make_unique<Tensor>(dev, shape)};
    prm.value->upload(it->second);
    n.params.push_back(std::move(prm));
  };
  const auto& p = l.params;
  if (l.type == "conv2d") {
    ops::Conv2dParams cp = net::conv2d_params(l);
    if (cp.relu || cp.relu6) throw std::runtime_error("a fused ReLU or ReLU6 is inference-only; use a relu or clip layer");
    n.conv = std::make_unique<ops::Conv2dTrain>(dev, cp);
    add_param("weight", n.conv->weight_shape());
    if (l.weights.count("bias")) add_param("bias", Shape{cp.out_channels});
  } else if (l.type == "batchnorm") {
    const int C = static_cast<int>(l.weights.at("scale").size());
    n.bn = std::make_unique<ops::BatchNormTrain>(dev, C, p.value("eps", 1e-5f), p.value("momentum", 0.1f));
    add_param("scale", Shape{C});
    add_param("bias", Shape{C});
    n.running_mean = std::make_unique<Tensor>(dev, Shape{C});
    n.running_var = std::make_unique<Tensor>(dev, Shape{C});
    n.running_mean->upload(l.weights.at("mean"));
    n.running_var->upload(l.weights.at("var"));
  } else if (l.type == "maxpool") {
    n.pool = std::make_unique<ops::MaxPool2dTrain>(dev, net::maxpool_params(l));
  } else if (l.type == "fc") {
    const int fin = p.at("in").get<int>(), fout = p.at("out").get<int>();
    n.fc = std::make_unique<ops::FullyConnectedTrain>(dev, fin, fout);
    add_param("weight", Shape{fout, fin});
    if (l.weights.count("bias")) add_param("bias", Shape{fout});
  } else {
    return false;
  }
  return true;
}

}  // namespace dpod::train::graph
