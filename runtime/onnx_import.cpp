#include "runtime/onnx_import.h"

#include <onnx/onnx_pb.h>
#include <onnx/shape_inference/implementation.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>

#include "runtime/one_line.h"

namespace dpod::net {

nlohmann::json InputConvention::to_json() const {
  return {{"pixel_range", 255}, {"mean", mean}, {"std", std}, {"channels", channels}};
}

InputConvention InputConvention::from_json(const nlohmann::json& j) {
  InputConvention c;
  if (j.contains("mean")) c.mean = j.at("mean").get<std::array<float, 3>>();
  if (j.contains("std")) c.std = j.at("std").get<std::array<float, 3>>();
  if (j.contains("channels")) c.channels = j.at("channels").get<std::string>();
  if (c.channels != "RGB" && c.channels != "BGR")
    throw std::runtime_error("input convention: channels must be RGB or BGR, got '" + c.channels + "'");
  for (float s : c.std)
    if (!(s > 0.0f)) throw std::runtime_error("input convention: every std must be positive");
  return c;
}

InputConvention InputConvention::of(const Description& d) {
  return d.metadata.contains("input") ? from_json(d.metadata.at("input")) : InputConvention{};
}

namespace {

using Dims = std::vector<int64_t>;

struct Importer {
  std::string what;
  const onnx::ModelProto& model;
  OnnxImportOptions opt;
  std::map<std::string, const onnx::TensorProto*> constants;  // initializers and Constant nodes' values
  std::map<std::string, Dims> shapes;                         // inferred (-1: unknown dimension)
  std::map<std::string, std::string> layer_of;                // tensor name -> layer that produces it
  Description d;
  const onnx::NodeProto* node = nullptr;  // the node being converted (for errors)

  [[noreturn]] void fail(const std::string& msg) const {
    std::string where;
    if (node) {
      const std::string name = !node->name().empty() ? node->name() : node->output_size() ? node->output(0) : "?";
      where = ", node '" + name + "' (" + node->op_type() + ")";
    }
    throw std::runtime_error(what + where + ": " + msg);
  }

  const onnx::AttributeProto* attr(const std::string& name) const {
    for (const auto& a : node->attribute())
      if (a.name() == name) return &a;
    return nullptr;
  }
  // Attributes of the wrong type are refused (a Gemm alpha stored as INT would read as 0.0 otherwise).
  const onnx::AttributeProto* typed(const std::string& name, onnx::AttributeProto::AttributeType type) const {
    const auto* a = attr(name);
    if (a && a->type() != type) fail("attribute '" + name + "' has the wrong type");
    return a;
  }
  int64_t attr_int(const std::string& name, int64_t fallback) const {
    const auto* a = typed(name, onnx::AttributeProto::INT);
    return a ? a->i() : fallback;
  }
  float attr_float(const std::string& name, float fallback) const {
    const auto* a = typed(name, onnx::AttributeProto::FLOAT);
    return a ? a->f() : fallback;
  }
  std::string attr_string(const std::string& name, const std::string& fallback) const {
    const auto* a = typed(name, onnx::AttributeProto::STRING);
    return a ? a->s() : fallback;
  }
  Dims attr_ints(const std::string& name, Dims fallback) const {
    const auto* a = typed(name, onnx::AttributeProto::INTS);
    return a ? Dims(a->ints().begin(), a->ints().end()) : fallback;
  }

  const onnx::TensorProto& constant(int input) const {
    if (input >= node->input_size() || node->input(input).empty())
      fail("input " + std::to_string(input) + " is missing");
    auto it = constants.find(node->input(input));
    if (it == constants.end()) fail("input '" + node->input(input) + "' must be a constant (an initializer)");
    return *it->second;
  }
  bool has_input(int input) const { return input < node->input_size() && !node->input(input).empty(); }

  // The element count, refusing negative dimensions and counts past 2^31 (no overflow on the way).
  int64_t numel(const onnx::TensorProto& t) const {
    int64_t n = 1;
    for (int64_t v : t.dims()) {
      if (v < 0) fail("tensor '" + t.name() + "' has a negative dimension");
      if (v > 0 && n > (int64_t(1) << 31) / v) fail("tensor '" + t.name() + "' has an impossible size");
      n *= v;
    }
    return n;
  }

  std::vector<float> floats(const onnx::TensorProto& t) const {
    if (t.data_location() == onnx::TensorProto::EXTERNAL) fail("tensor '" + t.name() + "' has external data");
    const int64_t n = numel(t);
    const std::string& raw = t.raw_data();
    // The stored count first, so a few bytes declaring a huge tensor allocate nothing.
    const bool dbl = t.data_type() == onnx::TensorProto::DOUBLE;
    if (!dbl && t.data_type() != onnx::TensorProto::FLOAT)
      fail("tensor '" + t.name() + "' is not float (data type " + std::to_string(t.data_type()) + ")");
    const size_t stored = !raw.empty() ? raw.size() / (dbl ? 8 : 4)
                                       : size_t(dbl ? t.double_data_size() : t.float_data_size());
    if (stored != size_t(n) || (!raw.empty() && raw.size() % (dbl ? 8 : 4)))
      fail("tensor '" + t.name() + "' holds " + std::to_string(stored) + " values for " + std::to_string(n));
    std::vector<float> out(static_cast<size_t>(n));
    if (t.data_type() == onnx::TensorProto::FLOAT) {
      if (!raw.empty()) {
        if (raw.size() != out.size() * 4) fail("tensor '" + t.name() + "' has the wrong number of bytes");
        std::memcpy(out.data(), raw.data(), raw.size());
      } else {
        if (t.float_data_size() != n) fail("tensor '" + t.name() + "' has the wrong number of values");
        std::copy(t.float_data().begin(), t.float_data().end(), out.begin());
      }
    } else if (t.data_type() == onnx::TensorProto::DOUBLE) {
      if (!raw.empty()) {
        if (raw.size() != out.size() * 8) fail("tensor '" + t.name() + "' has the wrong number of bytes");
        for (size_t i = 0; i < out.size(); ++i) {
          double v;
          std::memcpy(&v, raw.data() + i * 8, 8);
          out[i] = static_cast<float>(v);
        }
      } else {
        if (t.double_data_size() != n) fail("tensor '" + t.name() + "' has the wrong number of values");
        for (int64_t i = 0; i < n; ++i) out[i] = static_cast<float>(t.double_data(i));
      }
    }
    return out;
  }

  Dims ints(const onnx::TensorProto& t) const {
    if (t.data_type() != onnx::TensorProto::INT64) fail("tensor '" + t.name() + "' is not int64");
    const int64_t n = numel(t);
    Dims out;
    if (!t.raw_data().empty()) {
      if (t.raw_data().size() != static_cast<size_t>(n) * 8)
        fail("tensor '" + t.name() + "' has the wrong size");
      out.resize(n);
      std::memcpy(out.data(), t.raw_data().data(), t.raw_data().size());
    } else {
      if (t.int64_data_size() != n) fail("tensor '" + t.name() + "' has the wrong number of values");
      out.assign(t.int64_data().begin(), t.int64_data().end());
    }
    return out;
  }

  std::string layer_input(int k) const {
    if (!has_input(k)) fail("input " + std::to_string(k) + " is missing");
    auto it = layer_of.find(node->input(k));
    if (it != layer_of.end()) return it->second;
    if (constants.count(node->input(k)))
      fail("a constant input ('" + node->input(k) + "') is not supported here");
    fail("input '" + node->input(k) + "' is produced by no earlier node");
  }

  const Dims* shape_of(const std::string& tensor) const {
    auto it = shapes.find(tensor);
    return it == shapes.end() ? nullptr : &it->second;
  }

  Layer& emit(const std::string& type, std::vector<std::string> inputs,
              nlohmann::json params = nlohmann::json::object()) {
    if (node->output_size() < 1 || node->output(0).empty()) fail("the node has no output");
    for (int k = 1; k < node->output_size(); ++k)
      if (!node->output(k).empty()) fail("only the first output is supported");
    const std::string& name = node->output(0);
    if (layer_of.count(name)) fail("output '" + name + "' is produced twice");
    d.layers.push_back(Layer{name, type, std::move(inputs), std::move(params), {}});
    layer_of[name] = name;
    return d.layers.back();
  }

  // pads [top, left, bottom, right] of a 2-D window op from pads or auto_pad (which needs the input size).
  Dims window_pads(const Dims& kernel, const Dims& stride, const Dims& dilation) const {
    const std::string ap = attr_string("auto_pad", "NOTSET");
    if (ap == "NOTSET") {
      Dims pads = attr_ints("pads", {0, 0, 0, 0});
      if (pads.size() != 4)
        fail("pads must have 4 values for a 2-D window, got " + std::to_string(pads.size()));
      for (int64_t v : pads)
        if (v < 0) fail("negative padding");
      return pads;
    }
    if (ap == "VALID") return {0, 0, 0, 0};
    if (ap != "SAME_UPPER" && ap != "SAME_LOWER") fail("unknown auto_pad '" + ap + "'");
    const Dims* in = shape_of(node->input(0));
    if (!in || in->size() != 4 || (*in)[2] <= 0 || (*in)[3] <= 0)
      fail("auto_pad " + ap + " needs the input's spatial size, which shape inference could not resolve");
    Dims pads(4);
    for (int a = 0; a < 2; ++a) {
      const int64_t size = (*in)[2 + a], s = stride[a], k = (kernel[a] - 1) * dilation[a] + 1;
      const int64_t total = std::max<int64_t>(((size + s - 1) / s - 1) * s + k - size, 0);
      const int64_t small = total / 2, big = total - small;
      pads[a] = ap == "SAME_UPPER" ? small : big;
      pads[a + 2] = ap == "SAME_UPPER" ? big : small;
    }
    return pads;
  }

  Dims pair_attr(const char* name, int64_t fallback) const {
    Dims v = attr_ints(name, {fallback, fallback});
    if (v.size() != 2) fail(std::string(name) + " must have 2 values (2-D only)");
    for (int64_t x : v)
      if (x <= 0) fail(std::string(name) + " must be positive");
    return v;
  }

  void conv() {
    const onnx::TensorProto& w = constant(1);
    if (w.dims_size() != 4) fail("the weight must be 4-D (O x I/groups x kH x kW): 2-D convolutions only");
    const int64_t groups = attr_int("group", 1), out = w.dims(0), cg = w.dims(1);
    Dims kernel = attr_ints("kernel_shape", {w.dims(2), w.dims(3)});
    if (kernel.size() != 2 || kernel[0] != w.dims(2) || kernel[1] != w.dims(3))
      fail("kernel_shape does not match the weight");
    Dims stride = pair_attr("strides", 1), dil = pair_attr("dilations", 1);
    Dims pads = window_pads(kernel, stride, dil);
    if (groups < 1 || out % groups)
      fail("group " + std::to_string(groups) + " does not divide the output channels");
    if (const Dims* in = shape_of(node->input(0));
        in && in->size() == 4 && (*in)[1] > 0 && (*in)[1] != cg * groups)
      fail("input has " + std::to_string((*in)[1]) + " channels, the weight expects " +
           std::to_string(cg * groups));
    Layer& l = emit("conv2d", {layer_input(0)},
                    {{"in", cg * groups},
                     {"out", out},
                     {"kernel", kernel},
                     {"stride", stride},
                     {"dilation", dil},
                     {"pad", pads},
                     {"groups", groups}});
    l.weights["weight"] = floats(w);
    if (has_input(2)) {
      l.weights["bias"] = floats(constant(2));
      if (l.weights["bias"].size() != static_cast<size_t>(out))
        fail("the bias does not have one value per output channel");
    }
  }

  void pool(bool average) {
    Dims kernel = attr_ints("kernel_shape", {});
    if (kernel.size() != 2) fail("kernel_shape must have 2 values (2-D pooling only)");
    Dims stride = pair_attr("strides", 1), dil = pair_attr("dilations", 1);
    if (dil[0] != 1 || dil[1] != 1) fail("dilated pooling is not supported");
    Dims pads = window_pads(kernel, stride, dil);
    nlohmann::json p = {
        {"kernel", kernel}, {"stride", stride}, {"pad", pads}, {"ceil", attr_int("ceil_mode", 0) != 0}};
    if (average) p["count_include_pad"] = attr_int("count_include_pad", 0) != 0;
    emit(average ? "avgpool" : "maxpool", {layer_input(0)}, p);
  }

  void batchnorm() {
    Layer& l = emit("batchnorm", {layer_input(0)}, {{"eps", attr_float("epsilon", 1e-5f)}});
    const char* keys[4] = {"scale", "bias", "mean", "var"};
    for (int k = 0; k < 4; ++k) l.weights[keys[k]] = floats(constant(k + 1));
    for (int k = 1; k < 4; ++k)
      if (l.weights[keys[k]].size() != l.weights["scale"].size())
        fail("batch-norm parameters of different sizes");
  }

  void clip() {
    nlohmann::json p = {{"min", nullptr}, {"max", nullptr}};
    auto scalar = [&](int k) {
      std::vector<float> v = floats(constant(k));
      if (v.size() != 1) fail("Clip bounds must be scalars");
      return v[0];
    };
    if (model_opset() < 11) {
      if (attr("min")) p["min"] = attr_float("min", 0);
      if (attr("max")) p["max"] = attr_float("max", 0);
    } else {
      if (has_input(1)) p["min"] = scalar(1);
      if (has_input(2)) p["max"] = scalar(2);
    }
    emit("clip", {layer_input(0)}, p);
  }

  void gemm() {
    if (attr_int("transA", 0) != 0) fail("transA is not supported");
    const onnx::TensorProto& b = constant(1);
    if (b.dims_size() != 2) fail("B must be a 2-D constant");
    const bool transB = attr_int("transB", 0) != 0;
    const int64_t K = transB ? b.dims(1) : b.dims(0), N = transB ? b.dims(0) : b.dims(1);
    std::vector<float> w = floats(b), wt(w.size());
    const float alpha = attr_float("alpha", 1.0f), beta = attr_float("beta", 1.0f);
    for (int64_t n = 0; n < N; ++n)  // fc weights are out x in
      for (int64_t k = 0; k < K; ++k) wt[n * K + k] = alpha * (transB ? w[n * K + k] : w[k * N + n]);
    Layer& l = emit("fc", {layer_input(0)}, {{"in", K}, {"out", N}});
    l.weights["weight"] = std::move(wt);
    if (has_input(2)) {
      std::vector<float> c = floats(constant(2));
      if (c.size() == 1) c.assign(N, c[0]);
      if (c.size() != static_cast<size_t>(N)) fail("C must have one value per output");
      for (auto& v : c) v *= beta;
      l.weights["bias"] = std::move(c);
    }
  }

  int64_t rank_of_input() const {
    const Dims* s = shape_of(node->input(0));
    if (!s) fail("the rank of the input could not be resolved");
    return static_cast<int64_t>(s->size());
  }
  int64_t axis_attr(int64_t fallback) const {
    int64_t axis = attr_int("axis", fallback);
    return axis < 0 ? axis + rank_of_input() : axis;
  }

  void resize() {
    if (attr_string("mode", "nearest") != "linear") fail("only mode 'linear' (bilinear) is supported");
    if (model_opset() < 11 || node->op_type() == "Upsample")
      fail("before opset 11 bilinear resizing is 'asymmetric'; only half_pixel is supported");
    const std::string ct = attr_string("coordinate_transformation_mode", "half_pixel");
    if (ct != "half_pixel" && ct != "pytorch_half_pixel")
      fail("coordinate_transformation_mode '" + ct + "' is not supported");
    std::vector<float> scales;
    const int scales_input = model_opset() < 11 ? 1 : 2;
    if (has_input(scales_input) && numel(constant(scales_input)) > 0) {
      scales = floats(constant(scales_input));
    } else if (has_input(3)) {
      Dims sizes = ints(constant(3));
      const Dims* in = shape_of(node->input(0));
      if (!in || in->size() != 4 || sizes.size() != 4 || (*in)[2] <= 0 || (*in)[3] <= 0)
        fail("Resize by sizes needs the input's shape, which could not be resolved");
      scales = {1, 1, float(sizes[2]) / (*in)[2], float(sizes[3]) / (*in)[3]};
      if (int64_t(std::floor((*in)[2] * double(scales[2]))) != sizes[2] ||
          int64_t(std::floor((*in)[3] * double(scales[3]))) != sizes[3])
        fail("Resize to sizes that are not a whole scale of the input is not supported");
    }
    if (scales.size() != 4 || scales[0] != 1 || scales[1] != 1 || scales[2] != scales[3] || !(scales[2] > 0))
      fail("only scales [1, 1, s, s] are supported");
    emit("upsample", {layer_input(0)}, {{"scale", scales[2]}});
  }

  void reshape_to_flat() {
    Dims target = ints(constant(1));
    const Dims* in = shape_of(node->input(0));
    const bool flat = target.size() == 2 && (target[1] == -1 || (in && in->size() >= 2 && [&] {
                                               int64_t rest = 1;
                                               for (size_t i = 1; i < in->size(); ++i) rest *= (*in)[i];
                                               return rest == target[1];
                                             }()));
    if (!flat || (target[0] != 0 && target[0] != -1 && target[0] != 1))
      fail("only a Reshape to N x -1 (a flatten) is supported");
    emit("flatten", {layer_input(0)});
  }

  int64_t model_opset() const {
    for (const auto& o : model.opset_import())
      if (o.domain().empty() || o.domain() == "ai.onnx") return o.version();
    return 1;
  }

  void convert(const onnx::NodeProto& n) {
    node = &n;
    if (n.output_size() < 1 || n.output(0).empty()) fail("the node has no output");
    if (n.op_type() != "Constant" && (n.input_size() < 1 || n.input(0).empty())) fail("the node has no input");
    if (!n.domain().empty() && n.domain() != "ai.onnx")
      fail("operators of domain '" + n.domain() + "' are not supported");
    const std::string& op = n.op_type();
    if (op == "Conv") return conv();
    if (op == "BatchNormalization") return batchnorm();
    if (op == "Relu") return void(emit("relu", {layer_input(0)}));
    if (op == "Clip") return clip();
    if (op == "Add") return void(emit("add", {layer_input(0), layer_input(1)}));
    if (op == "MaxPool") return pool(false);
    if (op == "AveragePool") return pool(true);
    if (op == "GlobalAveragePool") return void(emit("global_avgpool", {layer_input(0)}));
    if (op == "Flatten") {
      if (axis_attr(1) != 1) fail("only axis 1 is supported");
      return void(emit("flatten", {layer_input(0)}));
    }
    if (op == "Reshape") return reshape_to_flat();
    if (op == "Gemm") return gemm();
    if (op == "Concat") {
      std::vector<std::string> xs;
      for (int k = 0; k < n.input_size(); ++k) xs.push_back(layer_input(k));
      return void(emit("concat", xs, {{"axis", axis_attr(0)}}));
    }
    if (op == "Resize" || op == "Upsample") return resize();
    if (op == "Softmax" && model_opset() < 13) {
      // There ONNX normalises over everything after the axis: the same as one axis only when that is last.
      const Dims* s = shape_of(n.input(0));
      const int64_t axis = axis_attr(1);
      bool one_axis = s && int64_t(s->size()) >= axis + 1;
      for (size_t k = size_t(axis) + 1; one_axis && k < s->size(); ++k) one_axis = (*s)[k] == 1;
      if (!one_axis) fail("Softmax before opset 13 over more than one axis is not supported");
    }
    if (op == "Softmax")
      return void(emit("softmax", {layer_input(0)}, {{"axis", axis_attr(model_opset() < 13 ? 1 : -1)}}));
    if (op == "Identity" || op == "Dropout") {
      for (int k = 1; k < n.output_size(); ++k)
        if (!n.output(k).empty()) fail("the mask output is not supported");
      layer_of[n.output(0)] = layer_input(0);
      return;
    }
    if (op == "Constant") {
      const auto* v = attr("value");
      if (!v || n.output_size() != 1) fail("only Constant with a 'value' tensor is supported");
      constants[n.output(0)] = &v->t();
      return;
    }
    fail("unsupported operator " + op);
  }

  void infer_shapes(const std::string& input) {
    onnx::ModelProto copy = model;
    auto* dims = copy.mutable_graph()->mutable_input();
    for (auto& vi : *dims)
      if (vi.name() == input && (opt.height > 0 || opt.width > 0)) {
        auto* shape = vi.mutable_type()->mutable_tensor_type()->mutable_shape();
        if (shape->dim_size() == 4) {
          if (opt.height > 0) shape->mutable_dim(2)->set_dim_value(opt.height);
          if (opt.width > 0) shape->mutable_dim(3)->set_dim_value(opt.width);
        }
      }
    try {
      onnx::shape_inference::InferShapes(copy);
    } catch (const std::exception& e) {
      throw std::runtime_error(what + ": shape inference failed: " + std::string(e.what()).substr(0, 300));
    }
    auto record = [&](const onnx::ValueInfoProto& vi) {
      if (!vi.type().has_tensor_type() || !vi.type().tensor_type().has_shape()) return;
      Dims s;
      for (const auto& dim : vi.type().tensor_type().shape().dim())
        s.push_back(dim.has_dim_value() ? dim.dim_value() : -1);
      shapes[vi.name()] = s;
    };
    for (const auto& vi : copy.graph().input()) record(vi);
    for (const auto& vi : copy.graph().value_info()) record(vi);
    for (const auto& vi : copy.graph().output()) record(vi);
  }

  void read_convention() {
    InputConvention c = opt.convention;
    bool from_file = false;
    if (!opt.convention_given) {
      nlohmann::json j = nlohmann::json::object();
      for (const auto& p : model.metadata_props()) {
        try {
          if (p.key() == "mean" || p.key() == "std") {
            j[p.key()] = nlohmann::json::parse("[" + p.value() + "]");
            if (j[p.key()].size() != 3) throw std::runtime_error("three numbers expected");
          }
          if (p.key() == "channels") j["channels"] = p.value();
        } catch (const std::exception&) {
          throw std::runtime_error(what + ": metadata '" + p.key() + "' is not three numbers: " + p.value());
        }
      }
      try {
        if (!j.empty()) c = InputConvention::from_json(j), from_file = true;
      } catch (const std::exception& e) {
        throw std::runtime_error(what + ": metadata: " + e.what());
      }
    }
    d.metadata["input"] = c.to_json();
    // Whether someone said so (the caller or the file), rather than the default standing in.
    d.metadata["input"]["recorded"] = opt.convention_given || from_file;
  }

  Description run() {
    const auto& g = model.graph();
    for (const auto& t : g.initializer()) constants[t.name()] = &t;
    std::vector<const onnx::ValueInfoProto*> inputs;
    for (const auto& vi : g.input())
      if (!constants.count(vi.name())) inputs.push_back(&vi);
    if (inputs.size() != 1)
      throw std::runtime_error(what + ": the graph must have one image input, it has " +
                               std::to_string(inputs.size()));
    const auto& in = *inputs[0];
    infer_shapes(in.name());
    Dims s = shapes.count(in.name()) ? shapes[in.name()] : Dims{};
    if (s.size() != 4) throw std::runtime_error(what + ": input '" + in.name() + "' must be N x C x H x W");
    if (opt.height > 0) s[2] = opt.height;
    if (opt.width > 0) s[3] = opt.width;
    if (s[1] <= 0) throw std::runtime_error(what + ": input '" + in.name() + "' has no fixed channel count");
    if (s[2] <= 0 || s[3] <= 0)
      throw std::runtime_error(what + ": input '" + in.name() +
                               "' has no fixed height and width: give them (--size WxH)");
    s[0] = -1;
    d.name = g.name().empty() ? "onnx" : g.name();
    d.layers.push_back(Layer{in.name(), "input", {}, {{"shape", s}}, {}});
    layer_of[in.name()] = in.name();
    for (const auto& n : g.node()) convert(n);
    node = nullptr;
    for (const auto& o : g.output()) {
      auto it = layer_of.find(o.name());
      if (it == layer_of.end())
        throw std::runtime_error(what + ": graph output '" + o.name() + "' is produced by no node");
      d.outputs.push_back(it->second);
    }
    if (d.outputs.empty()) throw std::runtime_error(what + ": the graph has no outputs");
    d.metadata["architecture"] = "onnx";
    d.metadata["onnx_opset"] = model_opset();
    if (!model.producer_name().empty()) d.metadata["onnx_producer"] = model.producer_name();
    read_convention();
    return std::move(d);
  }
};

}  // namespace

Description import_onnx_bytes(const std::string& bytes, const std::string& what,
                              const OnnxImportOptions& options) {
  onnx::ModelProto model;
  if (bytes.empty()) throw std::runtime_error(what + ": empty file");
  if (!model.ParseFromString(bytes))
    throw std::runtime_error(what +
                             ": not an ONNX model, or a corrupt or truncated one (protobuf parse failed)");
  if (!model.has_graph() || model.graph().node_size() == 0)
    throw std::runtime_error(what + ": not an ONNX model, or a truncated one (no graph nodes)");
  Importer im{what, model, options, {}, {}, {}, {}, nullptr};
  try {
    return im.run();
  } catch (const std::runtime_error& e) {
    // Names come from the file: a control character in one must not break the one-line refusal (found by
    // tests/fuzz/fuzz_onnx: an input named "\n\n\n").
    throw std::runtime_error(one_line(e.what()));
  }
}

Description import_onnx(const std::string& path, const OnnxImportOptions& options) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw std::runtime_error("cannot open " + path);
  std::ostringstream ss;
  ss << f.rdbuf();
  return import_onnx_bytes(ss.str(), path, options);
}

}  // namespace dpod::net
