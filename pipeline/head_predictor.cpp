#include "pipeline/head_predictor.h"

#include <algorithm>
#include <map>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>

#include "runtime/network.h"
#include "runtime/ops/tensor_ops.h"
#include "runtime/sequence.h"

namespace dpod::render {

namespace {

// A head's per-pixel chain: its layers in execution order and the tensor feeding the first.
struct PixelChain {
  std::vector<const net::Layer*> layers;
  std::string input;
  int channels = 0;  // of the input
};

bool per_pixel(const net::Layer& l) {
  if (l.type == "relu" || l.type == "batchnorm") return true;
  if (l.type != "conv2d") return false;
  auto p = [&](const char* k, int fallback) { return l.params.value(k, fallback); };
  return p("kernel", 0) == 1 && p("stride", 1) == 1 && p("pad", 0) == 0 && p("groups", 1) == 1 &&
         p("dilation", 1) == 1;
}

// The chain ending at output `out`: the output layer and the layers "<out>_*" in front of it, each with one
// input and used by nothing outside the chain; it must start with a 1x1 convolution (whose "in" gives the
// feature channels). nullopt when the head is not such a chain.
std::optional<PixelChain> pixel_chain(const net::Description& d, const std::string& out) {
  PixelChain c;
  const std::string prefix = out + "_";
  std::string name = out;
  for (;;) {
    const net::Layer* l = d.find(name);
    if (!l || !per_pixel(*l) || l->inputs.size() != 1) return std::nullopt;
    c.layers.insert(c.layers.begin(), l);
    const std::string& src = l->inputs[0];
    if (src.rfind(prefix, 0) != 0) {
      if (l->type != "conv2d") return std::nullopt;
      c.input = src;
      c.channels = l->params.value("in", 0);
      break;
    }
    name = src;
  }
  std::set<std::string> inside;
  for (const net::Layer* l : c.layers) inside.insert(l->name);
  for (const net::Layer& l : d.layers)
    if (!inside.count(l.name))
      for (const std::string& i : l.inputs)
        if (inside.count(i)) return std::nullopt;  // another layer reads inside the chain
  for (size_t k = 1; k < d.outputs.size(); ++k)
    if (d.outputs[k] != out && inside.count(d.outputs[k])) return std::nullopt;
  if (c.channels < 1) return std::nullopt;
  return c;
}

// The chain as a network of its own on N = 1, C, H = 1, W = pixels.
net::Description chain_network(const PixelChain& c, const std::string& name) {
  net::Builder b(name);
  const std::string in = b.input("pixels", {1, c.channels, 1, -1});
  for (const net::Layer* l : c.layers) {
    net::Layer copy = *l;
    if (copy.inputs[0] == c.input) copy.inputs[0] = in;
    b.description().layers.push_back(std::move(copy));
  }
  b.output(c.layers.back()->name);
  return b.description();
}

// The network without the chains, its outputs the mask logits and each chain's input.
net::Description trunk_network(const net::Description& d, const PixelChain& u, const PixelChain& v) {
  std::set<std::string> drop;
  for (const PixelChain* c : {&u, &v})
    for (const net::Layer* l : c->layers) drop.insert(l->name);
  net::Description t;
  t.name = d.name + " (without the U and V heads)";
  t.metadata = d.metadata;
  for (const net::Layer& l : d.layers)
    if (!drop.count(l.name)) t.layers.push_back(l);
  t.outputs = {d.outputs[0], u.input, v.input};
  return t;
}

constexpr int64_t kPixelBucket = 256;  // chain widths are rounded up to this, so few plans are recorded

}  // namespace

struct HeadPredictor::Impl {
  vk::Device& device;
  std::unique_ptr<net::Network> network;  // the whole network (dense) or the trunk (sparse)
  vk::ops::Argmax argmax;
  std::vector<std::unique_ptr<vk::Tensor>> indices;  // per dense head, for the last batch shape
  // The network's own input: Network::forward reuses its recorded commands while the input tensor's
  // address is the same, so a caller's short-lived tensors (a new SynthBatch each time, likely at the same
  // address) would be read through a stale command buffer. Copying into this one keeps the binding valid.
  std::unique_ptr<vk::Tensor> input;
  // Sparse: per chain (U, V) and pixel bucket a network with its gathered input and argmax (one network per
  // width, so that alternating widths do not re-record a plan each time).
  struct Bucket {
    std::unique_ptr<net::Network> network;
    std::unique_ptr<vk::Tensor> pixels, classes;
  };
  struct Chain {
    net::Description description;
    int channels = 0;
    std::map<int64_t, Bucket> buckets;
  };
  std::vector<Chain> chains;
  Impl(vk::Device& d) : device(d), argmax(d, 1, false) {}

  std::vector<HeadMaps> dense(const std::vector<vk::Tensor*>& outs);
  std::vector<HeadMaps> sparse(const std::vector<vk::Tensor*>& outs);
};

HeadPredictor::HeadPredictor(vk::Device& device, const net::Description& network, bool sparse)
    : impl_(std::make_unique<Impl>(device)) {
  if (network.outputs.size() != 3)
    throw std::runtime_error("eval-corr: the network has " + std::to_string(network.outputs.size()) +
                             " outputs, a DPOD network has 3 (mask, u, v)");
  std::optional<PixelChain> u, v;
  if (sparse) u = pixel_chain(network, network.outputs[1]), v = pixel_chain(network, network.outputs[2]);
  if (u && v) {
    impl_->network = std::make_unique<net::Network>(device, trunk_network(network, *u, *v));
    for (const PixelChain* c : {&*u, &*v}) {
      Impl::Chain ch;
      ch.description = chain_network(*c, c->layers.back()->name + " head");
      ch.channels = c->channels;
      impl_->chains.push_back(std::move(ch));
    }
  } else {
    impl_->network = std::make_unique<net::Network>(device, network);
  }
}
HeadPredictor::~HeadPredictor() = default;

bool HeadPredictor::sparse() const {
  return !impl_->chains.empty();
}

int HeadPredictor::stride(int width, int height) const {
  const auto shapes = impl_->network->output_shapes(vk::Shape{1, 3, height, width});
  const int64_t w = shapes.at(0).dims.back();
  if (w < 1 || width % w) throw std::runtime_error("eval-corr: unexpected head width for the input size");
  return int(width / w);
}

std::vector<HeadMaps> HeadPredictor::predict(const vk::Tensor& images) {
  vk::Device& dev = impl_->device;
  if (!impl_->input || impl_->input->shape() != images.shape())
    impl_->input = std::make_unique<vk::Tensor>(dev, images.shape());
  {
    vk::Sequence copy(dev);
    copy.copy(images.buffer(), impl_->input->buffer(), uint64_t(images.numel()) * 4);
    copy.submit();
  }
  const auto& outs = impl_->network->forward(*impl_->input);
  return impl_->chains.empty() ? impl_->dense(outs) : impl_->sparse(outs);
}

std::vector<HeadMaps> HeadPredictor::Impl::dense(const std::vector<vk::Tensor*>& outs) {
  const size_t heads = chains.empty() ? outs.size() : 1;  // sparse: only the mask here
  vk::Sequence seq(device);
  auto& idx = indices;
  if (idx.size() != heads || idx[0]->shape() != argmax.output_shape(outs[0]->shape())) {
    idx.clear();
    for (size_t k = 0; k < heads; ++k)
      idx.push_back(std::make_unique<vk::Tensor>(device, argmax.output_shape(outs[k]->shape())));
  }
  for (size_t k = 0; k < heads; ++k) argmax.record(seq, *outs[k], *idx[k]);
  seq.submit();
  const auto& s = idx[0]->shape().dims;  // N x h x w
  const int n = int(s[0]), h = int(s[1]), w = int(s[2]);
  std::vector<HeadMaps> maps(n);
  for (size_t k = 0; k < heads; ++k) {
    const std::vector<int32_t> v = vk::ops::Argmax::download_indices(*idx[k]);
    for (int i = 0; i < n; ++i) {
      cv::Mat m = cv::Mat(h, w, CV_32S, const_cast<int32_t*>(v.data()) + size_t(i) * h * w).clone();
      (k == 0 ? maps[i].cls : k == 1 ? maps[i].u : maps[i].v) = m;
    }
  }
  return maps;
}

std::vector<HeadMaps> HeadPredictor::Impl::sparse(const std::vector<vk::Tensor*>& outs) {
  std::vector<HeadMaps> maps = dense(outs);  // the mask
  const int n = int(maps.size()), h = maps[0].cls.rows, w = maps[0].cls.cols;
  const size_t plane = size_t(h) * w;
  std::vector<size_t> where;  // object pixels: image * plane + y * w + x
  for (int i = 0; i < n; ++i) {
    maps[i].u = cv::Mat::zeros(h, w, CV_32S), maps[i].v = cv::Mat::zeros(h, w, CV_32S);
    const cv::Mat& cls = maps[i].cls;
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        if (cls.at<int32_t>(y, x) != 0) where.push_back(i * plane + size_t(y) * w + x);
  }
  if (where.empty()) return maps;
  const int64_t P = int64_t(where.size());
  const int64_t width = (P + kPixelBucket - 1) / kPixelBucket * kPixelBucket;
  std::vector<float> features, gathered;
  for (size_t k = 0; k < 2; ++k) {
    Chain& ch = chains[k];
    const vk::Tensor& f = *outs[k + 1];  // N x C x h x w
    if (f.shape() != vk::Shape{n, ch.channels, h, w})
      throw std::runtime_error("head predictor: the " + std::string(k ? "V" : "U") + " head's input is " +
                               f.shape().str() + ", not the mask's size");
    // The U and V chains of the small preset read the same decoder output: download it once.
    if (k == 0 || outs[2] != outs[1]) features = f.download();
    gathered.assign(size_t(ch.channels) * width, 0.0f);
    for (int c = 0; c < ch.channels; ++c)
      for (int64_t p = 0; p < P; ++p) {
        const size_t i = where[p] / plane, r = where[p] % plane;
        gathered[size_t(c) * width + p] = features[(i * ch.channels + c) * plane + r];
      }
    Bucket& b = ch.buckets[width];
    if (!b.network) {
      b.network = std::make_unique<net::Network>(device, ch.description);
      b.pixels = std::make_unique<vk::Tensor>(device, vk::Shape{1, ch.channels, 1, width});
      b.classes = std::make_unique<vk::Tensor>(device, vk::Shape{1, 1, width});
    }
    b.pixels->upload(gathered);
    const auto& logits = b.network->forward(*b.pixels);
    vk::Sequence seq(device);
    argmax.record(seq, *logits[0], *b.classes);
    seq.submit();
    const std::vector<int32_t> cls = vk::ops::Argmax::download_indices(*b.classes);
    for (int64_t p = 0; p < P; ++p) {
      const size_t i = where[p] / plane, r = where[p] % plane;
      cv::Mat& m = k == 0 ? maps[i].u : maps[i].v;
      m.at<int32_t>(int(r / w), int(r % w)) = cls[p];
    }
  }
  return maps;
}

}  // namespace dpod::render
