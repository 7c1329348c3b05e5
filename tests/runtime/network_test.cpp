// The network description: a small graph (conv + batchnorm + relu, max pool, residual add, bilinear
// upsampling, concatenation, global pooling, fully connected, softmax) against the CPU reference of the
// unfolded graph, the file round trip, the rejection of corrupt files and mismatched shapes, and the registry
// of inference layer types against the training one.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <set>

#include "runtime/graph_layers.h"
#include "runtime/network.h"
#include "runtime/network_file.h"
#include "support/reference_ops.h"
#include "support/test_device.h"

using namespace dpod;

namespace {

struct Tiny {
  net::Description desc;
  std::vector<float> w1, b1, g, beta, mu, var, w2, fcw, fcb;
};

Tiny tiny_network() {
  Tiny t;
  const int C = 3, K = 6;
  t.w1 = ref::random_floats(K * C * 9, 31);
  t.b1 = ref::random_floats(K, 32);
  t.g = ref::random_floats(K, 33, 0.5f, 1.5f);
  t.beta = ref::random_floats(K, 34);
  t.mu = ref::random_floats(K, 35);
  t.var = ref::random_floats(K, 36, 0.2f, 1.0f);
  t.w2 = ref::random_floats(K * K * 9, 37);
  t.fcw = ref::random_floats(5 * 2 * K, 38);
  t.fcb = ref::random_floats(5, 39);
  net::Builder b("tiny");
  auto x = b.input("image", {-1, C, -1, -1});
  auto c1 = b.conv(x, C, K, 3, 1, 1, true, t.w1, t.b1, "conv1");
  auto bn = b.batchnorm(c1, t.g, t.beta, t.mu, t.var, 1e-5f, "bn1");
  auto r1 = b.relu(bn, "relu1");
  auto p = b.maxpool(r1, 2, 2, 0, "pool");
  auto c2 = b.conv(p, K, K, 3, 1, 1, false, t.w2, {}, "conv2");
  auto res = b.relu(b.add(c2, p, "residual"), "relu2");
  auto up = b.upsample(res, 2.0f, "up");
  auto cat = b.concat({up, r1}, "cat");
  auto gap = b.global_avgpool(cat, "gap");
  auto fc = b.fc(gap, 2 * K, 5, t.fcw, t.fcb, "fc");
  b.output(b.softmax(fc, "prob"));
  b.output(up);
  t.desc = b.description();
  return t;
}

}  // namespace

TEST(Network, ForwardMatchesUnfoldedReference) {
  auto& dev = test_device();
  Tiny t = tiny_network();
  net::Network n(dev, t.desc);
  EXPECT_EQ(n.folded_count(), 3u);  // bn1 and relu1 into conv1, relu2 into the add
  const int N = 2, C = 3, H = 14, W = 10, K = 6;
  auto x = ref::random_floats(N * C * H * W, 40);
  vk::Tensor xt(dev, {N, C, H, W});
  xt.upload(x);
  const auto& outs = n.forward(xt);
  ASSERT_EQ(outs.size(), 2u);
  ASSERT_EQ(outs[0]->shape(), (vk::Shape{N, 5}));

  // Reference, layer by layer, batch norm applied separately.
  ref::ConvSpec s1{N, C, H, W, K, 3, 3, 1, 1, 1, 1, 1, 1};
  auto c1 = ref::conv2d(s1, ref::to_double(x), ref::to_double(t.w1), ref::to_double(t.b1), false);
  for (size_t i = 0; i < c1.size(); ++i) {
    int k = (i / (H * W)) % K;
    double v = (c1[i] - t.mu[k]) / std::sqrt(t.var[k] + 1e-5) * t.g[k] + t.beta[k];
    c1[i] = std::max(v, 0.0);
  }
  auto p = ref::maxpool(N, K, H, W, 2, 2, 0, H / 2, W / 2, c1);
  ref::ConvSpec s2{N, K, H / 2, W / 2, K, 3, 3, 1, 1, 1, 1, 1, 1};
  auto c2 = ref::conv2d(s2, p, ref::to_double(t.w2), {}, false);
  for (size_t i = 0; i < c2.size(); ++i) c2[i] = std::max(c2[i] + p[i], 0.0);
  auto up = ref::resize_bilinear(N * K, H / 2, W / 2, H, W, 2, 2, c2);
  EXPECT_LE(ref::bound_ratio(outs[1]->download(), up, 1e-4, 1e-4), 1.0);
  ref::Vec gap;
  for (int n2 = 0; n2 < N; ++n2) {
    for (int k = 0; k < K; ++k) {
      double sum = 0;
      for (int i = 0; i < H * W; ++i) sum += up[(n2 * K + k) * H * W + i];
      gap.push_back(sum / (H * W));
    }
    for (int k = 0; k < K; ++k) {
      double sum = 0;
      for (int i = 0; i < H * W; ++i) sum += c1[(n2 * K + k) * H * W + i];
      gap.push_back(sum / (H * W));
    }
  }
  auto fcb = ref::to_double(t.fcb);
  auto logits = ref::gemm(N, 5, 2 * K, gap, false, ref::to_double(t.fcw), true, &fcb, 1, 5, 1, 1);
  auto prob = ref::softmax_channels(N, 5, 1, logits);
  EXPECT_LE(ref::bound_ratio(outs[0]->download(), prob, 1e-4, 1e-5), 1.0);

  // A second forward with the same tensor reuses the recorded sequence and gives the same result.
  auto first = outs[0]->download();
  auto again = n.forward(xt)[0]->download();
  EXPECT_EQ(again, first);
  // New input tensors, one after another (the same stack slot each time): each forward must read its own.
  for (int k = 0; k < 3; ++k) {
    vk::Tensor fresh(dev, {N, C, H, W});
    fresh.upload(k == 1 ? x : std::vector<float>(x.size(), 0.25f * k));
    auto got = n.forward(fresh)[0]->download();
    if (k == 1) EXPECT_EQ(got, first);
    if (k != 1) EXPECT_NE(got, first);
  }
}

TEST(Network, FileRoundTripAndCorruption) {
  Tiny t = tiny_network();
  t.desc.blobs["table/1"] = {1.5f, -2.0f, 3.25f};
  t.desc.metadata["objects"] = {{{"id", 1}, {"diameter", 102.1}}};
  auto path = std::filesystem::temp_directory_path() / "dpod_tiny_test.dpodnet";
  net::save(t.desc, path.string());
  net::Description back = net::load(path.string());
  ASSERT_EQ(back.layers.size(), t.desc.layers.size());
  EXPECT_EQ(back.find("conv1")->weights.at("weight"), t.w1);
  EXPECT_EQ(back.outputs, t.desc.outputs);
  EXPECT_EQ(back.blobs.at("table/1"), t.desc.blobs.at("table/1"));
  EXPECT_EQ(back.metadata, t.desc.metadata);

  std::string bytes = net::serialize(t.desc);
  auto expect_error = [&](const std::string& data, const std::string& fragment) {
    try {
      net::parse(data, "test.dpodnet");
      ADD_FAILURE() << "accepted a file that should fail with '" << fragment << "'";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    }
  };
  std::string flipped = bytes;
  flipped[bytes.size() / 2] ^= 0x10;
  expect_error(flipped, "checksum");
  expect_error(bytes.substr(0, bytes.size() - 9), "truncated");
  expect_error(bytes.substr(0, 10), "truncated");
  expect_error("GARBAGE!" + bytes.substr(8), "bad magic");
  std::string future = bytes;
  future[8] = 99;
  expect_error(future, "version 99");
  std::filesystem::remove(path);
}

// The file's checksum is the standard CRC-32 (zlib's): the check value of "123456789", and a running CRC
// over two pieces equals the CRC of the whole.
TEST(Network, FileChecksumIsTheStandardCrc32) {
  const std::string s = "123456789";
  EXPECT_EQ(net::crc32(s.data(), s.size()), 0xCBF43926u);
  EXPECT_EQ(net::crc32(s.data() + 4, 5, net::crc32(s.data(), 4)), 0xCBF43926u);
  EXPECT_EQ(net::crc32(nullptr, 0), 0u);
}

TEST(Network, ShapeMismatchNamesTheLayerAndShapes) {
  auto& dev = test_device();
  Tiny t = tiny_network();
  t.desc.layers[0].params["shape"] = {-1, -1, -1, -1};  // let a 4-channel input reach conv1
  net::Network n(dev, t.desc);
  vk::Tensor wrong(dev, {1, 4, 8, 8});
  try {
    n.forward(wrong);
    FAIL() << "a 4-channel input ran through a 3-channel network";
  } catch (const std::runtime_error& e) {
    std::string m = e.what();
    EXPECT_NE(m.find("conv1"), std::string::npos) << m;
    EXPECT_NE(m.find("1x4x8x8"), std::string::npos) << m;
  }
  net::Description bad = tiny_network().desc;
  bad.layers[1].weights["weight"].resize(5);
  try {
    net::Network broken(dev, bad);
    FAIL() << "a convolution with 5 weights was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("conv1"), std::string::npos) << e.what();
  }
  // Batch-norm arrays and a bias of the wrong size (a well-formed file can hold them) are refused, naming
  // the layer, rather than read past their end when the batch norm is folded into the convolution.
  for (const char* key : {"bias", "mean", "var"}) {
    net::Description short_bn = tiny_network().desc;
    short_bn.layers[2].weights[key].resize(2);
    try {
      net::Network broken(dev, short_bn);
      FAIL() << "a batch norm with 2 " << key << " values for 6 channels was accepted";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("bn1"), std::string::npos) << e.what();
    }
  }
  net::Description short_bias = tiny_network().desc;
  short_bias.layers[1].weights["bias"].resize(2);
  EXPECT_THROW(net::Network(dev, short_bias), std::runtime_error);
}

// Every layer type the training graphs register must run at inference too, or a model trained with it
// could not be detected with. "sub" is the exception: only the refiner uses it, and the refiner runs on
// its own graph (two image inputs, which a Network does not take).
TEST(Network, InferenceRunsEveryTrainedLayerType) {
  const auto inference = net::inference_layer_types();
  const std::set<std::string> training_only = {"sub"};
  for (const auto& type : train::graph::layer_types()) {
    if (training_only.count(type)) continue;
    EXPECT_TRUE(std::find(inference.begin(), inference.end(), type) != inference.end())
        << "layer type '" << type << "' is registered for training but not for inference";
  }
}

namespace {

struct OneLayer {
  net::Layer layer;
  vk::Shape out;
};

// A network of one layer of that type after a 1x2x4x4 input "x", and the output's shape; none for a type
// this test does not know.
std::optional<OneLayer> one_layer(const std::string& type) {
  const std::vector<float> two = {0.5f, 1.5f};
  const vk::Shape same{1, 2, 4, 4};
  net::Layer l{"y", type, {"x"}, nlohmann::json::object(), {}};
  if (type == "conv2d") {
    l.params = {{"in", 2}, {"out", 3}, {"kernel", 3}, {"pad", 1}};
    l.weights = {{"weight", ref::random_floats(3 * 2 * 9, 50)}, {"bias", {0.1f, 0.2f, 0.3f}}};
    return OneLayer{l, {1, 3, 4, 4}};
  }
  if (type == "batchnorm") l.weights = {{"scale", two}, {"bias", two}, {"mean", two}, {"var", two}};
  if (type == "scale_shift") l.weights = {{"scale", two}, {"shift", two}};
  if (type == "clip") l.params = {{"min", 0.0f}, {"max", 6.0f}};
  if (type == "batchnorm" || type == "scale_shift" || type == "clip" || type == "relu" || type == "softmax")
    return OneLayer{l, same};
  if (type == "add") return OneLayer{net::Layer{"y", type, {"x", "x"}, l.params, {}}, same};
  if (type == "concat") return OneLayer{net::Layer{"y", type, {"x", "x"}, l.params, {}}, {1, 4, 4, 4}};
  if (type == "avgpool" || type == "maxpool") {
    l.params = {{"kernel", 2}, {"stride", 2}};
    return OneLayer{l, {1, 2, 2, 2}};
  }
  if (type == "upsample") return OneLayer{l, {1, 2, 8, 8}};
  if (type == "flatten") return OneLayer{l, {1, 32}};
  if (type == "global_avgpool") return OneLayer{l, {1, 2, 1, 1}};
  if (type == "argmax") return OneLayer{l, {1, 1, 4, 4}};
  if (type == "fc") {
    l.params = {{"in", 32}, {"out", 3}};
    l.weights = {{"weight", ref::random_floats(3 * 32, 51)}, {"bias", {0.1f, 0.2f, 0.3f}}};
    return OneLayer{l, {1, 3}};
  }
  return std::nullopt;
}

}  // namespace

// Every registered inference type builds a one-layer network that runs and gives its output's shape.
TEST(Network, EveryInferenceLayerTypeRunsAlone) {
  auto& dev = test_device();
  vk::Tensor x(dev, {1, 2, 4, 4});
  x.upload(ref::random_floats(32, 52));
  for (const auto& type : net::inference_layer_types()) {
    SCOPED_TRACE(type);
    auto c = one_layer(type);
    ASSERT_TRUE(c) << "no one-layer case for the inference layer type '" << type << "'";
    net::Description d;
    d.name = "one-" + type;
    d.layers = {net::Layer{"x", "input", {}, {{"shape", {-1, 2, 4, 4}}}, {}}, c->layer};
    d.outputs = {"y"};
    net::Network n(dev, d);
    EXPECT_EQ(n.layer_count(), 1u);
    const auto& outs = n.forward(x);
    ASSERT_EQ(outs.size(), 1u);
    EXPECT_EQ(outs[0]->shape(), c->out);
  }
}
