#include "pipeline/encoder_net.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <stdexcept>

#include "runtime/layer_params.h"
#include "runtime/onnx_import.h"

namespace dpod::net {
namespace {

using Dims = std::vector<int64_t>;

int64_t pooled(int64_t in, int p0, int p1, int k, int s, bool ceil_mode) {
  const int64_t span = in + p0 + p1 - k;
  if (span < 0) return 0;
  int64_t out = ceil_mode ? (span + s - 1) / s + 1 : span / s + 1;
  if (ceil_mode && (out - 1) * s >= in + p0) --out;
  return out;
}

Dims shape_of_layer(const Layer& l, const std::vector<Dims>& in) {
  const std::string& t = l.type;
  if (t == "conv2d") {
    const auto o = vk::ops::conv2d_output_shape(conv2d_params(l), vk::Shape(in[0]), l.name.c_str());
    return o.dims;
  }
  if (t == "batchnorm" || t == "relu" || t == "clip" || t == "scale_shift" || t == "softmax") return in[0];
  if (t == "maxpool" || t == "avgpool") {
    const auto p = maxpool_params(l);
    return {in[0][0], in[0][1],
            pooled(in[0][2], p.pad_top, p.pad_bottom, p.kernel_h, p.stride_h, p.ceil_mode),
            pooled(in[0][3], p.pad_left, p.pad_right, p.kernel_w, p.stride_w, p.ceil_mode)};
  }
  if (t == "upsample") {
    const double s = l.params.value("scale", 2.0);
    return {in[0][0], in[0][1], int64_t(std::floor(in[0][2] * s)), int64_t(std::floor(in[0][3] * s))};
  }
  if (t == "concat") {
    Dims o = in[0];
    for (size_t k = 1; k < in.size(); ++k) o[1] += in[k][1];
    return o;
  }
  if (t == "add") {
    Dims o = in[0];
    for (size_t k = 0; k < o.size() && k < in[1].size(); ++k) o[k] = std::max(o[k], in[1][k]);
    return o;
  }
  if (t == "global_avgpool") return {in[0][0], in[0][1], 1, 1};
  if (t == "flatten") {
    int64_t n = 1;
    for (size_t k = 1; k < in[0].size(); ++k) n *= in[0][k];
    return {in[0][0], n};
  }
  if (t == "fc") return {in[0][0], l.params.at("out").get<int64_t>()};
  throw std::runtime_error("no shape rule for layer type '" + t + "'");
}

}  // namespace

std::map<std::string, Dims> layer_shapes(const Description& d, int height, int width) {
  std::map<std::string, Dims> shapes;
  for (const auto& l : d.layers) {
    try {
      if (l.type == "input") {
        shapes[l.name] = {1, 3, height, width};
        continue;
      }
      std::vector<Dims> in;
      for (const auto& name : l.inputs) {
        auto it = shapes.find(name);
        if (it == shapes.end()) throw std::runtime_error("input '" + name + "' is not an earlier layer");
        in.push_back(it->second);
      }
      if (in.empty()) throw std::runtime_error("the layer has no inputs");
      shapes[l.name] = shape_of_layer(l, in);
    } catch (const std::exception& e) {
      throw std::runtime_error("layer '" + l.name + "' (" + l.type + ") at input " + std::to_string(width) +
                               "x" + std::to_string(height) + ": " + e.what());
    }
  }
  return shapes;
}

std::array<std::string, 4> find_taps(const Description& enc, int height, int width, bool required) {
  const auto shapes = layer_shapes(enc, height, width);
  const auto& L = enc.layers;
  std::map<std::string, size_t> index;
  for (size_t i = 0; i < L.size(); ++i) index[L[i].name] = i;
  std::vector<size_t> last_use(L.size());
  for (size_t i = 0; i < L.size(); ++i) {
    last_use[i] = i;
    for (const auto& in : L[i].inputs) last_use[index.at(in)] = std::max(last_use[index.at(in)], i);
  }
  std::array<std::string, 4> taps;
  const int strides[4] = {2, 4, 8, 16};
  for (int k = 0; k < 4; ++k) {
    const int s = strides[k];
    int64_t first_channels = -1;
    size_t alive = 0;  // the last layer read by any layer before i
    for (size_t i = 0; i < L.size(); ++i) {
      const Dims& d = shapes.at(L[i].name);
      const bool cut = alive <= i;  // nothing before i is read after i
      alive = std::max(alive, last_use[i]);
      if (i == 0 || !cut || d.size() != 4 || d[2] * s != height || d[3] * s != width) continue;
      if (first_channels < 0) first_channels = d[1];
      if (d[1] <= first_channels) taps[k] = L[i].name;
    }
    if (taps[k].empty() && required)
      throw std::runtime_error("the encoder has no feature map at stride " + std::to_string(s) +
                               " for input " + std::to_string(width) + "x" + std::to_string(height) +
                               " (name it with --taps)");
  }
  return taps;
}

std::vector<std::string> frozen_layers(const Description& d) {
  return d.metadata.contains("frozen") ? d.metadata.at("frozen").get<std::vector<std::string>>()
                                       : std::vector<std::string>{};
}

std::vector<std::string> layers_needed(const Description& enc, const std::vector<std::string>& outputs) {
  std::set<std::string> needed(outputs.begin(), outputs.end());
  for (auto it = enc.layers.rbegin(); it != enc.layers.rend(); ++it)
    if (needed.count(it->name))
      for (const auto& in : it->inputs) needed.insert(in);
  std::vector<std::string> out;
  for (size_t i = 1; i < enc.layers.size(); ++i)
    if (needed.count(enc.layers[i].name)) out.push_back(enc.layers[i].name);
  return out;
}

void append_encoder(Builder& b, const Description& enc, const std::vector<std::string>& needed,
                    const std::string& input, const std::string& prefix) {
  Description& d = b.description();
  const InputConvention conv = InputConvention::of(enc);
  // [0, 1] RGB -> (255 x - mean) / std in the encoder's channel order.
  Layer norm{prefix + "enc_input", "scale_shift", {input}, nlohmann::json::object(), {}};
  const bool bgr = conv.channels == "BGR";
  for (int k = 0; k < 3; ++k) {
    norm.weights["scale"].push_back(255.0f / conv.std[k]);
    norm.weights["shift"].push_back(-conv.mean[k] / conv.std[k]);
  }
  if (bgr) {  // the normalisation in RGB order
    std::swap(norm.weights["scale"][0], norm.weights["scale"][2]);
    std::swap(norm.weights["shift"][0], norm.weights["shift"][2]);
  }
  d.layers.push_back(norm);
  const std::string enc_input = enc.layers[0].name;
  const std::set<std::string> wanted(needed.begin(), needed.end());
  for (size_t i = 1; i < enc.layers.size(); ++i) {
    Layer l = enc.layers[i];
    if (!wanted.count(l.name)) continue;
    l.name = prefix + l.name;
    for (auto& in : l.inputs) {
      if (in != enc_input) {
        in = prefix + in;
        continue;
      }
      in = norm.name;
      // BGR encoders: the first convolution's input channels reordered, so the network input stays RGB.
      if (bgr) {
        if (l.type != "conv2d" || l.params.value("groups", 1) != 1)
          throw std::runtime_error("a BGR encoder must start with a convolution");
        auto& w = l.weights.at("weight");
        const size_t per = w.size() / l.params.at("out").get<size_t>() / 3;
        for (size_t o = 0; o < w.size(); o += 3 * per)
          std::swap_ranges(w.begin() + o, w.begin() + o + per, w.begin() + o + 2 * per);
      }
    }
    d.layers.push_back(std::move(l));
  }
}

std::vector<std::string> frozen_through(const Description& enc, const std::vector<std::string>& needed,
                                        const std::string& through) {
  if (std::find(needed.begin(), needed.end(), through) == needed.end())
    throw std::runtime_error("the encoder has no layer '" + through +
                             "' before its taps (--freeze-through names one of the layers the taps read)");
  std::vector<std::string> frozen;
  for (const auto& name : needed) {
    const auto l =
        std::find_if(enc.layers.begin(), enc.layers.end(), [&](const Layer& x) { return x.name == name; });
    if (l->type == "batchnorm")  // the trainer would run it on batch statistics, drifting
      throw std::runtime_error("frozen batch normalization ('" + name +
                               "') is not supported: export the encoder with batch norm folded into its "
                               "convolutions (PyTorch's eval-mode export does), or freeze less");
    frozen.push_back(name);
    if (name == through) break;
  }
  return frozen;
}

Description dpod_network_on_encoder(const Description& enc, const EncoderNetConfig& cfg, uint32_t seed) {
  const DpodNetConfig& c = cfg.net;
  if (c.height % 16 || c.width % 16 || c.height <= 0 || c.width <= 0)
    throw std::runtime_error("DPOD network input " + std::to_string(c.width) + "x" +
                             std::to_string(c.height) + " must be a positive multiple of 16");
  if (c.objects < 1 || c.objects > 254) throw std::runtime_error("DPOD network: 1 to 254 objects");
  if (enc.layers.empty() || enc.layers[0].type != "input")
    throw std::runtime_error("the encoder has no input layer");
  if (enc.layers[0].params.contains("shape") && enc.layers[0].params.at("shape").at(1).get<int64_t>() != 3)
    throw std::runtime_error("the encoder's input must have 3 (colour) channels");
  // Named taps first, so that one named stride rescues an encoder where finding it fails.
  std::array<std::string, 4> taps = cfg.taps;
  const std::array<std::string, 4> found = find_taps(enc, c.height, c.width, false);
  for (int k = 0; k < 4; ++k) {
    if (taps[k].empty()) taps[k] = found[k];
    if (taps[k].empty())
      throw std::runtime_error("the encoder has no feature map at stride " + std::to_string(2 << k) + " for input " +
                               std::to_string(c.width) + "x" + std::to_string(c.height) + " (name it with --taps)");
  }
  const auto shapes = layer_shapes(enc, c.height, c.width);
  std::array<int, 4> ch{};
  for (int k = 0; k < 4; ++k) {
    auto it = shapes.find(taps[k]);
    if (it == shapes.end()) throw std::runtime_error("the encoder has no layer '" + taps[k] + "' (--taps)");
    const Dims& d = it->second;
    if (d.size() != 4 || d[2] * (2 << k) != c.height || d[3] * (2 << k) != c.width)
      throw std::runtime_error("tap '" + taps[k] + "' is not at stride " + std::to_string(2 << k));
    ch[k] = int(d[1]);
  }
  const std::vector<std::string> needed = layers_needed(enc, {taps.begin(), taps.end()});

  Builder b("dpod-encoder");
  Description& d = b.description();
  const int w0 = c.width_base > 0 ? c.width_base : 16;
  d.metadata = {{"architecture", "dpod"}, {"preset", "encoder"},
                {"objects", c.objects},   {"height", c.height},
                {"width", c.width},       {"width_base", w0},
                {"taps", taps},           {"encoder_input", InputConvention::of(enc).to_json()}};
  if (c.head_width > 0) d.metadata["head_width"] = c.head_width;
  auto x = b.input("image", {-1, 3, c.height, c.width});
  append_encoder(b, enc, needed, x, "");
  const std::string freeze_at = cfg.freeze_through == "auto" ? taps[2] : cfg.freeze_through;
  const std::vector<std::string> frozen =
      cfg.freeze_through.empty() ? std::vector<std::string>{} : frozen_through(enc, needed, freeze_at);
  d.metadata["frozen"] = frozen;
  d.metadata["freeze_through"] = cfg.freeze_through.empty() ? "" : freeze_at;
  DpodNetConfig dc = c;
  dc.preset = "small";  // one shared decoder
  dpod_decoder_heads(b, taps, ch, dc, w0, seed);
  return b.description();
}

}  // namespace dpod::net
