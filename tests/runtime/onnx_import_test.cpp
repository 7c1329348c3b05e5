// ONNX import (runtime/onnx_import.h): small graphs written here with ONNX's protobuf classes, imported, run
// through net::Network on the device and compared with the double-precision CPU references of the layer
// tests; and the refusals (unsupported operator, non-constant weight, truncated file), each naming the node.
#include <gtest/gtest.h>
#include <onnx/onnx_pb.h>

#include "support/reference_ops.h"
#include "runtime/network.h"
#include "runtime/onnx_import.h"
#include "support/test_device.h"

using namespace dpod;

namespace {

// A graph under construction.
struct Graph {
  onnx::ModelProto m;
  onnx::GraphProto* g;
  explicit Graph(int64_t opset = 13) {
    m.set_ir_version(8);
    m.add_opset_import()->set_version(opset);
    g = m.mutable_graph();
    g->set_name("test");
  }
  void input(const std::string& name, std::vector<int64_t> dims) {
    auto* vi = g->add_input();
    vi->set_name(name);
    auto* tt = vi->mutable_type()->mutable_tensor_type();
    tt->set_elem_type(onnx::TensorProto::FLOAT);
    for (int64_t d : dims) tt->mutable_shape()->add_dim()->set_dim_value(d);
  }
  void output(const std::string& name) { g->add_output()->set_name(name); }
  void init(const std::string& name, std::vector<int64_t> dims, const std::vector<float>& v) {
    auto* t = g->add_initializer();
    t->set_name(name);
    t->set_data_type(onnx::TensorProto::FLOAT);
    for (int64_t d : dims) t->add_dims(d);
    for (float x : v) t->add_float_data(x);
  }
  onnx::NodeProto* node(const std::string& op, std::vector<std::string> in, const std::string& out) {
    auto* n = g->add_node();
    n->set_op_type(op);
    n->set_name(out + "_node");
    for (auto& s : in) n->add_input(s);
    n->add_output(out);
    return n;
  }
  static void ints(onnx::NodeProto* n, const std::string& name, std::vector<int64_t> v) {
    auto* a = n->add_attribute();
    a->set_name(name);
    a->set_type(onnx::AttributeProto::INTS);
    for (int64_t x : v) a->add_ints(x);
  }
  static void integer(onnx::NodeProto* n, const std::string& name, int64_t v) {
    auto* a = n->add_attribute();
    a->set_name(name);
    a->set_type(onnx::AttributeProto::INT);
    a->set_i(v);
  }
  static void text(onnx::NodeProto* n, const std::string& name, const std::string& v) {
    auto* a = n->add_attribute();
    a->set_name(name);
    a->set_type(onnx::AttributeProto::STRING);
    a->set_s(v);
  }
  std::string bytes() const { return m.SerializeAsString(); }
};

std::vector<float> run(const net::Description& d, const std::vector<float>& x, vk::Shape shape,
                       size_t output = 0) {
  net::Network network(test_device(), d);
  vk::Tensor in(test_device(), shape);
  in.upload(x);
  return network.forward(in)[output]->download();
}

std::string import_error(const Graph& g) {
  try {
    net::import_onnx_bytes(g.bytes(), "test.onnx");
  } catch (const std::exception& e) {
    return e.what();
  }
  return "(no error)";
}

}  // namespace

// Conv (stride 2, TensorFlow's asymmetric SAME pads) + Clip(0, 6), depthwise Conv + BatchNormalization +
// Relu, 1x1 Conv, Add (residual), MaxPool: MobileNetV2's ops, with the ReLU6 and the batch norm fused.
TEST(OnnxImport, MobileNetOpsMatchTheCpuReference) {
  const int N = 2, C = 3, H = 13, W = 11, K = 6;
  Graph g;
  g.input("x", {N, C, H, W});
  const auto w1 = ref::random_floats(K * C * 9, 1), b1 = ref::random_floats(K, 2);
  const auto wd = ref::random_floats(K * 9, 3), bd = ref::random_floats(K, 4);
  const auto w3 = ref::random_floats(K * K, 5);
  const auto gamma = ref::random_floats(K, 6, 0.5f, 1.5f), beta = ref::random_floats(K, 7);
  const auto mean = ref::random_floats(K, 8), var = ref::random_floats(K, 9, 0.5f, 2.0f);
  g.init("w1", {K, C, 3, 3}, w1), g.init("b1", {K}, b1), g.init("wd", {K, 1, 3, 3}, wd),
      g.init("bd", {K}, bd);
  g.init("w3", {K, K, 1, 1}, w3), g.init("gamma", {K}, gamma), g.init("beta", {K}, beta);
  g.init("mean", {K}, mean), g.init("var", {K}, var), g.init("lo", {}, {0.0f}), g.init("hi", {}, {6.0f});
  auto* c1 = g.node("Conv", {"x", "w1", "b1"}, "c1");
  Graph::ints(c1, "strides", {2, 2}), Graph::ints(c1, "pads", {0, 0, 1, 1});
  g.node("Clip", {"c1", "lo", "hi"}, "r1");
  auto* dw = g.node("Conv", {"r1", "wd", "bd"}, "dw");
  Graph::integer(dw, "group", K), Graph::ints(dw, "pads", {1, 1, 1, 1});
  g.node("BatchNormalization", {"dw", "gamma", "beta", "mean", "var"}, "bn");
  g.node("Relu", {"bn"}, "r2");
  g.node("Conv", {"r2", "w3"}, "pw");
  g.node("Add", {"pw", "r1"}, "sum");
  auto* mp = g.node("MaxPool", {"sum"}, "pool");
  Graph::ints(mp, "kernel_shape", {2, 2}), Graph::ints(mp, "strides", {2, 2});
  g.output("pool");
  const net::Description d = net::import_onnx_bytes(g.bytes(), "test.onnx");
  const auto x = ref::random_floats(size_t(N) * C * H * W, 10, -2.0f, 2.0f);
  const std::vector<float> got = run(d, x, {N, C, H, W});

  ref::ConvSpec s1{N, C, H, W, K, 3, 3, 2, 2, 0, 0, 1, 1};
  ref::Vec a = ref::conv2d(s1, ref::to_double(x), ref::to_double(w1), ref::to_double(b1), false);
  for (auto& v : a) v = std::clamp(v, 0.0, 6.0);
  const int h1 = s1.OH(), wd1 = s1.OW();
  ref::ConvSpec s2{N, K, h1, wd1, K, 3, 3, 1, 1, 1, 1, 1, 1, 1, 1, K};
  ref::Vec b = ref::conv2d(s2, a, ref::to_double(wd), ref::to_double(bd), false);
  const size_t plane = size_t(h1) * wd1;
  for (size_t i = 0; i < b.size(); ++i) {
    const int k = int(i / plane) % K;
    b[i] = std::max(0.0, (b[i] - mean[k]) / std::sqrt(double(var[k]) + 1e-5) * gamma[k] + beta[k]);
  }
  ref::ConvSpec s3{N, K, h1, wd1, K, 1, 1};
  ref::Vec c = ref::conv2d(s3, b, ref::to_double(w3), {}, false);
  for (size_t i = 0; i < c.size(); ++i) c[i] += a[i];
  const ref::Vec want = ref::maxpool(N, K, h1, wd1, 2, 2, 0, h1 / 2, wd1 / 2, c);
  ASSERT_EQ(got.size(), want.size());
  EXPECT_LT(ref::bound_ratio(got, want, 1e-4, 1e-4), 1.0);
}

// AveragePool (padding counted), Concat, Resize (bilinear x2), GlobalAveragePool, Flatten, Gemm (B not
// transposed, alpha and beta), Softmax over the last axis (opset 13's default).
TEST(OnnxImport, ClassifierOpsMatchTheCpuReference) {
  const int N = 2, C = 4, H = 9, W = 7, F = 5;
  Graph g;
  g.input("x", {N, C, H, W});
  const auto w = ref::random_floats(C * C, 21), gw = ref::random_floats(2 * C * F, 22),
             gc = ref::random_floats(F, 23);
  g.init("w", {C, C, 1, 1}, w), g.init("B", {2 * C, F}, gw), g.init("C", {F}, gc);
  auto* ap = g.node("AveragePool", {"x"}, "p");
  Graph::ints(ap, "kernel_shape", {3, 3}), Graph::ints(ap, "strides", {2, 2}),
      Graph::ints(ap, "pads", {1, 1, 1, 1});
  Graph::integer(ap, "count_include_pad", 1);
  g.node("Conv", {"p", "w"}, "q");
  auto* cat = g.node("Concat", {"p", "q"}, "cat");
  Graph::integer(cat, "axis", 1);
  g.init("roi", {0}, {}), g.init("scales", {4}, {1, 1, 2, 2});
  auto* rs = g.node("Resize", {"cat", "roi", "scales"}, "up");
  Graph::text(rs, "mode", "linear");
  g.node("GlobalAveragePool", {"up"}, "gap");
  g.node("Flatten", {"gap"}, "flat");
  auto* gm = g.node("Gemm", {"flat", "B", "C"}, "logits");
  auto* alpha = gm->add_attribute();
  alpha->set_name("alpha"), alpha->set_type(onnx::AttributeProto::FLOAT), alpha->set_f(0.5f);
  g.node("Softmax", {"logits"}, "prob");
  g.output("prob");
  const net::Description d = net::import_onnx_bytes(g.bytes(), "test.onnx");
  const auto x = ref::random_floats(size_t(N) * C * H * W, 24, -2.0f, 2.0f);
  const std::vector<float> got = run(d, x, {N, C, H, W});

  const int PH = 5, PW = 4;  // (9 + 2 - 3) / 2 + 1, (7 + 2 - 3) / 2 + 1
  ref::Vec p(size_t(N) * C * PH * PW);
  for (int nc = 0; nc < N * C; ++nc)
    for (int oy = 0; oy < PH; ++oy)
      for (int ox = 0; ox < PW; ++ox) {
        double s = 0;
        for (int ky = 0; ky < 3; ++ky)
          for (int kx = 0; kx < 3; ++kx) {
            const int iy = oy * 2 - 1 + ky, ix = ox * 2 - 1 + kx;
            if (iy >= 0 && iy < H && ix >= 0 && ix < W) s += x[(size_t(nc) * H + iy) * W + ix];
          }
        p[(size_t(nc) * PH + oy) * PW + ox] = s / 9.0;  // count_include_pad: always 9
      }
  const ref::Vec q = ref::conv2d(ref::ConvSpec{N, C, PH, PW, C, 1, 1}, p, ref::to_double(w), {}, false);
  ref::Vec cat_v;
  for (int n = 0; n < N; ++n) {
    const size_t per = size_t(C) * PH * PW;
    cat_v.insert(cat_v.end(), p.begin() + n * per, p.begin() + (n + 1) * per);
    cat_v.insert(cat_v.end(), q.begin() + n * per, q.begin() + (n + 1) * per);
  }
  const ref::Vec up = ref::resize_bilinear(N * 2 * C, PH, PW, 2 * PH, 2 * PW, 2.0, 2.0, cat_v);
  ref::Vec gap(size_t(N) * 2 * C, 0.0);
  for (size_t i = 0; i < up.size(); ++i) gap[i / (4 * PH * PW)] += up[i] / (4 * PH * PW);
  ref::Vec logits = ref::gemm(N, F, 2 * C, gap, false, ref::to_double(gw), false, nullptr, 0, 0, 0.5, 0.0);
  for (int n = 0; n < N; ++n)
    for (int f = 0; f < F; ++f) logits[n * F + f] += gc[f];
  const ref::Vec want = ref::softmax_channels(N, F, 1, logits);
  ASSERT_EQ(got.size(), want.size());
  EXPECT_LT(ref::bound_ratio(got, want, 1e-4, 1e-5), 1.0);
}

TEST(OnnxImport, RefusalsNameTheNode) {
  {
    Graph g;
    g.input("x", {1, 3, 8, 8});
    g.node("LRN", {"x"}, "norm");
    g.output("norm");
    const std::string e = import_error(g);
    EXPECT_NE(e.find("node 'norm_node' (LRN)"), std::string::npos) << e;
    EXPECT_NE(e.find("unsupported operator"), std::string::npos) << e;
  }
  {
    Graph g;  // the weight is a second graph input, not a constant
    g.input("x", {1, 3, 8, 8});
    g.input("w", {4, 3, 3, 3});
    g.node("Conv", {"x", "w"}, "c");
    g.output("c");
    EXPECT_NE(import_error(g).find("the graph must have one image input"), std::string::npos);
  }
  {
    Graph g;
    g.input("x", {1, 3, 8, 8});
    g.init("s", {4}, {1, 1, 2, 2});
    g.init("roi", {0}, {});
    g.node("Resize", {"x", "roi", "s"}, "up");  // mode defaults to nearest
    g.output("up");
    const std::string e = import_error(g);
    EXPECT_NE(e.find("node 'up_node' (Resize): only mode 'linear'"), std::string::npos) << e;
  }
  {
    Graph g;  // hostile shapes: a nameless node with no outputs, a huge declared tensor with no data
    g.input("x", {1, 3, 8, 8});
    g.g->add_node()->set_op_type("Relu");
    EXPECT_EQ(import_error(g).rfind("test.onnx", 0), 0u) << import_error(g);  // refused, not a crash
    Graph h;
    h.input("x", {1, 3, 8, 8});
    auto* t = h.g->add_initializer();
    t->set_name("w"), t->set_data_type(onnx::TensorProto::FLOAT);
    for (int64_t d : {int64_t(1) << 24, int64_t(3), int64_t(3), int64_t(3)}) t->add_dims(d);  // 1.8 GB declared
    h.node("Conv", {"x", "w"}, "c");
    h.output("c");
    EXPECT_NE(import_error(h).find("holds 0 values"), std::string::npos) << import_error(h);
    Graph k;  // a Gemm alpha stored as an integer would otherwise read as 0
    k.input("x", {1, 3, 1, 1});
    k.init("B", {3, 2}, ref::random_floats(6, 1));
    k.node("Flatten", {"x"}, "f");
    Graph::integer(k.node("Gemm", {"f", "B"}, "y"), "alpha", 2);
    k.output("y");
    EXPECT_NE(import_error(k).find("attribute 'alpha' has the wrong type"), std::string::npos) << import_error(k);
  }
  {
    Graph g;
    g.input("x", {1, 3, 8, 8});
    const auto w = ref::random_floats(4 * 27, 1);
    g.init("w", {4, 3, 3, 3}, w);
    g.node("Conv", {"x", "w"}, "c");
    g.output("c");
    const std::string bytes = g.bytes();
    ASSERT_NO_THROW(net::import_onnx_bytes(bytes, "whole.onnx"));
    for (size_t cut : {bytes.size() / 3, bytes.size() - 7}) {
      try {
        net::import_onnx_bytes(bytes.substr(0, cut), "cut.onnx");
        ADD_FAILURE() << "a file cut at " << cut << " of " << bytes.size() << " bytes was accepted";
      } catch (const std::exception& e) {
        EXPECT_EQ(std::string(e.what()).rfind("cut.onnx", 0), 0u) << e.what();
        EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos) << e.what();
      }
    }
  }
}
