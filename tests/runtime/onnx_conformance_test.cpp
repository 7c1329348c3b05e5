// Runs ONNX's backend node tests (Debian's libonnx-testdata) through dpod's Vulkan layers: every case of the
// operators dpod implements, one line per case (passed / failed with the largest error / skipped with the
// reason), then "N passed, N failed, N skipped". Every in-scope case must pass and at least 60 must run.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <regex>
#include <set>

#include "runtime/ops/conv2d.h"
#include "runtime/ops/elementwise.h"
#include "runtime/ops/gemm.h"
#include "runtime/ops/pooling.h"
#include "runtime/ops/tensor_ops.h"
#include "support/onnx_data.h"
#include "support/test_device.h"

namespace fs = std::filesystem;
using namespace dpod::vk;
using onnx_data::attr_float;
using onnx_data::attr_int;
using onnx_data::attr_ints;
using onnx_data::attr_string;
using Node = onnx::NodeProto;

namespace {

const char* kDataRoot = "/usr/share/libonnx-testdata/data";

struct Skip {
  std::string reason;
};

struct Value {
  std::vector<int64_t> dims;
  std::vector<float> f;
  std::vector<int64_t> i;
  bool is_int = false;
};

Value from_proto(const onnx_data::TensorData& t) {
  Value v;
  v.dims = t.dims;
  if (t.data_type == onnx::TensorProto::FLOAT || t.data_type == onnx::TensorProto::DOUBLE) {
    v.f = t.floats;
  } else {
    v.is_int = true;
    v.i = t.ints;
  }
  return v;
}

class Runner {
 public:
  Runner(Device& dev, int64_t opset) : dev_(dev), opset_(opset) {}
  std::map<std::string, Value> values;
  std::set<std::string> constants;  // names of initializers and values folded from them

  void run(const Node& n) {
    if (!n.domain().empty() && n.domain() != "ai.onnx") throw Skip{"domain " + n.domain()};
    const std::string& op = n.op_type();
    if (op == "Conv") return conv(n);
    if (op == "MaxPool") return maxpool(n);
    if (op == "Relu") return unary(n, [&](Sequence& s, const Tensor& x, Tensor& y) { ops::Relu(dev_).record(s, x, y); });
    if (op == "BatchNormalization") return batchnorm(n);
    if (op == "Resize") return resize(n);
    if (op == "Concat") return concat(n);
    if (op == "Add") return add(n);
    if (op == "GlobalAveragePool") return gap(n);
    if (op == "Gemm") return gemm(n);
    if (op == "Softmax") return softmax(n);
    if (op == "ArgMax") return argmax(n);
    if (op == "Transpose") return fold_transpose(n);
    if (op == "MatMul") return matmul(n);
    throw Skip{"operator " + op + " outside scope"};
  }

 private:
  const Value& in(const Node& n, int k) {
    if (k >= n.input_size() || n.input(k).empty()) throw Skip{"missing input"};
    auto it = values.find(n.input(k));
    if (it == values.end()) throw Skip{"input " + n.input(k) + " not available"};
    return it->second;
  }
  bool has_input(const Node& n, int k) { return k < n.input_size() && !n.input(k).empty(); }
  const Value& fin(const Node& n, int k) {
    const Value& v = in(n, k);
    if (v.is_int) throw Skip{"integer input outside scope (fp32 only)"};
    return v;
  }
  Tensor upload(const Value& v) {
    Tensor t(dev_, Shape(v.dims));
    t.upload(v.f);
    return t;
  }
  void store(const Node& n, const Tensor& t, int k = 0) {
    Value v;
    v.dims = t.shape().dims;
    v.f = t.download();
    values[n.output(k)] = v;
  }
  void one_output(const Node& n) {
    if (n.output_size() != 1) throw Skip{"more than one output"};
  }
  template <typename F>
  void unary(const Node& n, F&& f) {
    one_output(n);
    Tensor x = upload(fin(n, 0));
    Tensor y(dev_, x.shape());
    Sequence s(dev_);
    f(s, x, y);
    s.submit();
    store(n, y);
  }

  // ONNX auto_pad for one axis: returns {begin, end}.
  static std::pair<int, int> auto_pad(const std::string& mode, int64_t in, int k, int s, int d) {
    if (mode == "VALID") return {0, 0};
    int64_t out = (in + s - 1) / s;
    int64_t total = std::max<int64_t>((out - 1) * s + (static_cast<int64_t>(k) - 1) * d + 1 - in, 0);
    int small = static_cast<int>(total / 2), big = static_cast<int>(total - total / 2);
    return mode == "SAME_LOWER" ? std::make_pair(big, small) : std::make_pair(small, big);
  }

  struct Window {
    int kh, kw, sh = 1, sw = 1, pt = 0, pl = 0, pb = 0, pr = 0, dh = 1, dw = 1;
  };
  Window window(const Node& n, const std::vector<int64_t>& xdims, int kh, int kw) {
    Window w{kh, kw};
    auto strides = attr_ints(n, "strides"), pads = attr_ints(n, "pads"), dil = attr_ints(n, "dilations");
    if (!strides.empty()) w.sh = strides[0], w.sw = strides[1];
    if (!dil.empty()) w.dh = dil[0], w.dw = dil[1];
    std::string ap = attr_string(n, "auto_pad", "NOTSET");
    if (ap == "NOTSET") {
      if (!pads.empty()) w.pt = pads[0], w.pl = pads[1], w.pb = pads[2], w.pr = pads[3];
    } else {
      auto [t, b] = auto_pad(ap, xdims[2], kh, w.sh, w.dh);
      auto [l, r] = auto_pad(ap, xdims[3], kw, w.sw, w.dw);
      w.pt = t, w.pb = b, w.pl = l, w.pr = r;
    }
    return w;
  }

  void conv(const Node& n) {
    one_output(n);
    const Value& x = fin(n, 0);
    const Value& w = fin(n, 1);
    if (x.dims.size() != 4) throw Skip{std::to_string(x.dims.size() - 2) + "-D convolution (2-D only)"};
    ops::Conv2dParams p;
    p.in_channels = static_cast<int>(x.dims[1]);
    p.out_channels = static_cast<int>(w.dims[0]);
    p.groups = static_cast<int>(attr_int(n, "group", 1));
    Window win = window(n, x.dims, static_cast<int>(w.dims[2]), static_cast<int>(w.dims[3]));
    p.kernel_h = win.kh, p.kernel_w = win.kw, p.stride_h = win.sh, p.stride_w = win.sw;
    p.pad_top = win.pt, p.pad_left = win.pl, p.pad_bottom = win.pb, p.pad_right = win.pr;
    p.dilation_h = win.dh, p.dilation_w = win.dw;
    std::vector<float> bias = has_input(n, 2) ? fin(n, 2).f : std::vector<float>{};
    ops::Conv2d c(dev_, p, w.f, bias);
    Tensor xt = upload(x);
    Tensor yt(dev_, c.output_shape(xt.shape()));
    Sequence s(dev_);
    c.record(s, xt, yt);
    s.submit();
    store(n, yt);
  }

  void maxpool(const Node& n) {
    if (n.output_size() != 1) throw Skip{"Indices output outside scope"};
    const Value& x = fin(n, 0);
    if (x.dims.size() != 4) throw Skip{std::to_string(x.dims.size() - 2) + "-D pooling (2-D only)"};
    auto k = attr_ints(n, "kernel_shape");
    Window win = window(n, x.dims, static_cast<int>(k[0]), static_cast<int>(k[1]));
    ops::MaxPoolParams p{win.kh, win.kw, win.sh, win.sw, win.pt, win.pl, win.pb, win.pr, win.dh, win.dw,
                         attr_int(n, "ceil_mode", 0) != 0};
    ops::MaxPool2d m(dev_, p);
    Tensor xt = upload(x);
    Tensor yt(dev_, m.output_shape(xt.shape()));
    Sequence s(dev_);
    m.record(s, xt, yt);
    s.submit();
    store(n, yt);
  }

  void batchnorm(const Node& n) {
    if (attr_int(n, "training_mode", 0) != 0 || n.output_size() != 1)
      throw Skip{"training mode (inference only)"};
    ops::BatchNorm bn(dev_, fin(n, 1).f, fin(n, 2).f, fin(n, 3).f, fin(n, 4).f,
                      attr_float(n, "epsilon", 1e-5f));
    unary(n, [&](Sequence& s, const Tensor& x, Tensor& y) { bn.record(s, x, y); });
  }

  void resize(const Node& n) {
    one_output(n);
    if (attr_string(n, "mode", "nearest") != "linear")
      throw Skip{"mode " + attr_string(n, "mode", "nearest")};
    std::string ct = attr_string(n, "coordinate_transformation_mode", "half_pixel");
    if (ct != "half_pixel" && ct != "pytorch_half_pixel") throw Skip{"coordinate mode " + ct};
    const Value& x = fin(n, 0);
    if (!has_input(n, 2) || fin(n, 2).f.empty()) throw Skip{"sizes instead of scales"};
    const auto& sc = fin(n, 2).f;
    if (x.dims.size() != 4 || sc.size() != 4 || sc[0] != 1 || sc[1] != 1) throw Skip{"resize of N or C axes"};
    ops::ResizeBilinear r(dev_, sc[2], sc[3]);
    Tensor xt = upload(x);
    Tensor yt(dev_, r.output_shape(xt.shape()));
    Sequence s(dev_);
    r.record(s, xt, yt);
    s.submit();
    store(n, yt);
  }

  void concat(const Node& n) {
    one_output(n);
    std::vector<Tensor> ts;
    for (int k = 0; k < n.input_size(); ++k) ts.push_back(upload(fin(n, k)));
    std::vector<const Tensor*> ptrs;
    std::vector<Shape> shapes;
    for (auto& t : ts) ptrs.push_back(&t), shapes.push_back(t.shape());
    ops::Concat c(dev_, static_cast<int>(attr_int(n, "axis", 1)));
    Tensor yt(dev_, c.output_shape(shapes));
    Sequence s(dev_);
    c.record(s, ptrs, yt);
    s.submit();
    store(n, yt);
  }

  void add(const Node& n) {
    one_output(n);
    Tensor a = upload(fin(n, 0)), b = upload(fin(n, 1));
    Tensor yt(dev_, ops::Add::output_shape(a.shape(), b.shape()));
    Sequence s(dev_);
    ops::Add(dev_).record(s, a, b, yt);
    s.submit();
    store(n, yt);
  }

  void gap(const Node& n) {
    one_output(n);
    Tensor xt = upload(fin(n, 0));
    Tensor yt(dev_, ops::GlobalAvgPool::output_shape(xt.shape()));
    Sequence s(dev_);
    ops::GlobalAvgPool(dev_).record(s, xt, yt);
    s.submit();
    store(n, yt);
  }

  void gemm(const Node& n) {
    one_output(n);
    ops::GemmParams p{attr_int(n, "transA", 0) != 0, attr_int(n, "transB", 0) != 0,
                      attr_float(n, "alpha", 1.0f), attr_float(n, "beta", 1.0f), false};
    ops::Gemm g(dev_, p);
    Tensor a = upload(fin(n, 0)), b = upload(fin(n, 1));
    std::unique_ptr<Tensor> c;
    if (has_input(n, 2)) c = std::make_unique<Tensor>(upload(fin(n, 2)));
    Tensor yt(dev_, g.output_shape(a.shape(), b.shape()));
    Sequence s(dev_);
    g.record(s, a, b, c.get(), yt);
    s.submit();
    store(n, yt);
  }

  // Transpose of a constant (PyTorch exports Linear without bias as Transpose(W) + MatMul): folded on the
  // host when the graph is loaded, as a network importer folds constants; never of a runtime value.
  void fold_transpose(const Node& n) {
    one_output(n);
    if (!constants.count(n.input(0))) throw Skip{"Transpose of a runtime value outside scope"};
    const Value& x = fin(n, 0);
    auto perm = attr_ints(n, "perm");
    if (x.dims.size() != 2 || (!perm.empty() && perm != std::vector<int64_t>{1, 0}))
      throw Skip{"Transpose other than 2-D outside scope"};
    Value t;
    t.dims = {x.dims[1], x.dims[0]};
    t.f.resize(x.f.size());
    for (int64_t r = 0; r < x.dims[0]; ++r)
      for (int64_t c = 0; c < x.dims[1]; ++c) t.f[c * x.dims[0] + r] = x.f[r * x.dims[1] + c];
    values[n.output(0)] = t;
    constants.insert(n.output(0));
  }

  // MatMul of two 2-D matrices is Gemm without C.
  void matmul(const Node& n) {
    one_output(n);
    if (fin(n, 0).dims.size() != 2 || fin(n, 1).dims.size() != 2) throw Skip{"batched MatMul outside scope"};
    ops::Gemm g(dev_, ops::GemmParams{});
    Tensor a = upload(fin(n, 0)), b = upload(fin(n, 1));
    Tensor yt(dev_, g.output_shape(a.shape(), b.shape()));
    Sequence s(dev_);
    g.record(s, a, b, nullptr, yt);
    s.submit();
    store(n, yt);
  }

  void softmax(const Node& n) {
    one_output(n);
    const Value& x = fin(n, 0);
    int rank = static_cast<int>(x.dims.size());
    int axis = static_cast<int>(attr_int(n, "axis", opset_ >= 13 ? -1 : 1));
    if (axis < 0) axis += rank;
    Tensor xt = upload(x);
    Tensor yt(dev_, xt.shape());
    Sequence s(dev_);
    if (opset_ >= 13) {
      ops::Softmax(dev_, axis).record(s, xt, yt);
    } else {
      // Before opset 13 Softmax flattens to 2-D at `axis` and normalises over the whole trailing block.
      int64_t outer = 1;
      for (int i = 0; i < axis; ++i) outer *= x.dims[i];
      Shape flat{outer, xt.numel() / std::max<int64_t>(outer, 1)};
      Tensor xf = xt.view(flat), yf = yt.view(flat);
      ops::Softmax(dev_, 1).record(s, xf, yf);
    }
    s.submit();
    store(n, yt);
  }

  void argmax(const Node& n) {
    one_output(n);
    ops::Argmax a(dev_, static_cast<int>(attr_int(n, "axis", 0)), attr_int(n, "keepdims", 1) != 0,
                  attr_int(n, "select_last_index", 0) != 0);
    Tensor xt = upload(fin(n, 0));
    Tensor yt(dev_, a.output_shape(xt.shape()));
    Sequence s(dev_);
    a.record(s, xt, yt);
    s.submit();
    Value v;
    v.dims = yt.shape().dims;
    v.is_int = true;
    for (int32_t k : ops::Argmax::download_indices(yt)) v.i.push_back(k);
    values[n.output(0)] = v;
  }

  Device& dev_;
  int64_t opset_;
};

struct Outcome {
  enum Kind { kPassed, kFailed, kSkipped } kind;
  std::string detail;
};

Outcome run_case(Device& dev, const fs::path& dir) {
  try {
    const std::string model_path = (dir / "model.onnx").string();
    const onnx::ModelProto model = onnx_data::read_model(model_path);
    const onnx::GraphProto& graph = model.graph();
    std::vector<onnx_data::TensorData> initializers;
    for (const auto& init : graph.initializer())
      initializers.push_back(onnx_data::tensor_data(init, model_path));
    std::vector<fs::path> sets;
    for (auto& e : fs::directory_iterator(dir))
      if (e.is_directory() && e.path().filename().string().rfind("test_data_set_", 0) == 0) sets.push_back(e.path());
    std::sort(sets.begin(), sets.end());
    if (sets.empty()) return {Outcome::kSkipped, "no test data"};
    double worst = 0;
    for (const auto& set : sets) {
      Runner r(dev, onnx_data::opset(model));
      for (const auto& init : initializers) {
        r.values[init.name] = from_proto(init);
        r.constants.insert(init.name);
      }
      // Graph inputs that are not initializers are fed from input_<k>.pb in order.
      size_t k = 0;
      for (const auto& input : graph.input()) {
        const std::string& name = input.name();
        if (r.values.count(name)) continue;
        fs::path f = set / ("input_" + std::to_string(k++) + ".pb");
        if (!fs::exists(f)) throw Skip{"missing " + f.filename().string()};
        r.values[name] = from_proto(onnx_data::read_tensor(f.string()));
      }
      for (const auto& node : graph.node()) r.run(node);
      for (int o = 0; o < graph.output_size(); ++o) {
        Value expected =
            from_proto(onnx_data::read_tensor((set / ("output_" + std::to_string(o) + ".pb")).string()));
        const Value& got = r.values.at(graph.output(o).name());
        int64_t en = 1, gn = 1;
        for (auto d : expected.dims) en *= d;
        for (auto d : got.dims) gn *= d;
        if (en != gn || (expected.dims != got.dims && !(expected.dims.empty() && gn == 1)))
          return {Outcome::kFailed, "shape mismatch"};
        if (expected.is_int) {
          for (size_t i = 0; i < expected.i.size(); ++i)
            if (expected.i[i] != got.i[i]) return {Outcome::kFailed, "index " + std::to_string(i) + " differs"};
        } else {
          for (size_t i = 0; i < expected.f.size(); ++i) {
            double e = expected.f[i], g = got.f[i];
            double err = std::abs(e - g) / (1e-4 + 1e-3 * std::abs(e));  // > 1: outside rtol 1e-3, atol 1e-4
            if (std::isnan(g) != std::isnan(e)) err = 1e9;
            worst = std::max(worst, err);
          }
        }
      }
    }
    char buf[64];
    std::snprintf(buf, sizeof buf, "largest error %.3g of the bound", worst);
    return {worst <= 1.0 ? Outcome::kPassed : Outcome::kFailed, buf};
  } catch (const Skip& s) {
    return {Outcome::kSkipped, s.reason};
  } catch (const std::exception& e) {
    return {Outcome::kFailed, e.what()};
  }
}

}  // namespace

TEST(OnnxConformance, NodeTestsOfTheImplementedOperators) {
  if (!fs::exists(kDataRoot)) GTEST_SKIP() << "libonnx-testdata is not installed (" << kDataRoot << ")";
  const std::regex node_cases(
      "test_(conv_.*|basic_conv_.*|maxpool_2d_.*|relu|resize_upsample_scales_linear.*|concat_.*|add.*|"
      "globalaveragepool.*|gemm_.*|softmax_.*|argmax_.*|batchnorm_.*)");
  const std::regex torch_cases("test_(Conv2d.*|MaxPool2d.*|BatchNorm2d_eval.*|BatchNorm2d_momentum_eval.*|ReLU|"
                               "Linear.*|Softmax)");
  std::vector<fs::path> cases;
  for (auto& [sub, re] : {std::pair{"node", node_cases}, std::pair{"pytorch-converted", torch_cases}}) {
    for (auto& e : fs::directory_iterator(fs::path(kDataRoot) / sub)) {
      std::string name = e.path().filename().string();
      if (std::regex_match(name, re) && name.find("_expanded") == std::string::npos) cases.push_back(e.path());
    }
  }
  std::sort(cases.begin(), cases.end());
  Device& dev = test_device();
  int passed = 0, failed = 0, skipped = 0;
  for (const auto& c : cases) {
    Outcome o = run_case(dev, c);
    const char* word = o.kind == Outcome::kPassed ? "passed" : o.kind == Outcome::kFailed ? "FAILED" : "skipped";
    std::printf("%-18s %-62s %-7s %s\n", c.parent_path().filename().string().c_str(),
                c.filename().string().c_str(), word, o.detail.c_str());
    (o.kind == Outcome::kPassed ? passed : o.kind == Outcome::kFailed ? failed : skipped)++;
    EXPECT_NE(o.kind, Outcome::kFailed) << c << ": " << o.detail;
  }
  std::printf("%d passed, %d failed, %d skipped\n", passed, failed, skipped);
  EXPECT_GE(passed + failed, 60) << "fewer in-scope cases than expected";
}
