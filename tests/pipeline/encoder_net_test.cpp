// DPOD's network on an imported encoder (pipeline/encoder_net.h): the taps are found by stride at the ends of
// stages, the encoder's normalisation and channel order are applied in front of it, and the trainer leaves
// the frozen layers untouched (running them forward only) while the rest learns.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "support/reference_ops.h"
#include "pipeline/encoder_net.h"
#include "pipeline/refiner_net.h"
#include "runtime/network.h"
#include "runtime/onnx_import.h"
#include "pipeline/trainer.h"
#include "support/test_device.h"
#include "tiny_refiner.h"

using namespace dpod;

namespace {

net::Layer conv(const std::string& name, const std::string& in, int cin, int cout, int k, int stride,
                int groups, uint32_t seed) {
  const int pad = k / 2;
  net::Layer l{
      name,
      "conv2d",
      {in},
      {{"in", cin}, {"out", cout}, {"kernel", k}, {"stride", stride}, {"pad", pad}, {"groups", groups}},
      {}};
  l.weights["weight"] = ref::random_floats(size_t(cout) * (cin / groups) * k * k, seed, -0.3f, 0.3f);
  l.weights["bias"] = ref::random_floats(cout, seed + 1, -0.1f, 0.1f);
  return l;
}
net::Layer clip6(const std::string& name, const std::string& in) {
  return net::Layer{name, "clip", {in}, {{"min", 0.0f}, {"max", 6.0f}}, {}};
}

// A MobileNetV2-like encoder: stem (stride 2), a projection, then per stride an expansion (wider), a
// depthwise stride-2 convolution, a projection and a residual bottleneck; the expansions before each stride
// change are the widest layers at their stride and must not be taken as taps.
net::Description tiny_encoder(const std::string& channels = "RGB") {
  net::Description d;
  d.name = "tiny";
  d.layers.push_back({"img", "input", {}, {{"shape", {-1, 3, 32, 48}}}, {}});
  uint32_t s = 1;
  d.layers.push_back(conv("stem", "img", 3, 8, 3, 2, 1, s += 2));
  d.layers.push_back(clip6("stem_relu6", "stem"));
  d.layers.push_back(conv("s2_project", "stem_relu6", 8, 4, 1, 1, 1, s += 2));
  std::string x = "s2_project";
  int ch = 4;
  for (int stride : {4, 8, 16}) {
    const std::string p = "s" + std::to_string(stride);
    d.layers.push_back(conv(p + "_expand", x, ch, 6 * ch, 1, 1, 1, s += 2));
    d.layers.push_back(clip6(p + "_expand_relu6", p + "_expand"));
    d.layers.push_back(conv(p + "_dw", p + "_expand_relu6", 6 * ch, 6 * ch, 3, 2, 6 * ch, s += 2));
    d.layers.push_back(clip6(p + "_dw_relu6", p + "_dw"));
    d.layers.push_back(conv(p + "_project", p + "_dw_relu6", 6 * ch, ch + 2, 1, 1, 1, s += 2));
    ch += 2;
    d.layers.push_back(conv(p + "_b_expand", p + "_project", ch, 6 * ch, 1, 1, 1, s += 2));
    d.layers.push_back(conv(p + "_b_project", p + "_b_expand", 6 * ch, ch, 1, 1, 1, s += 2));
    d.layers.push_back(net::Layer{p + "_add", "add", {p + "_project", p + "_b_project"}, {}, {}});
    x = p + "_add";
  }
  d.layers.push_back(net::Layer{"gap", "global_avgpool", {x}, {}, {}});
  d.outputs = {"gap"};
  net::InputConvention c;
  c.mean = {120, 110, 100}, c.std = {60, 50, 40}, c.channels = channels;
  d.metadata["input"] = c.to_json();
  return d;
}

net::EncoderNetConfig config() {
  net::EncoderNetConfig c;
  c.net = net::DpodNetConfig::from_preset("small", 2);
  c.net.height = 32, c.net.width = 48, c.net.width_base = 8;
  return c;
}

// A fixed batch: two boxes of two classes with linear u, v codes.
struct FixedBatch {
  static constexpr int N = 2, H = 32, W = 48;
  vk::Tensor image, mask, u, v;
  explicit FixedBatch(vk::Device& dev)
      : image(dev, {N, 3, H, W}), mask(dev, {N, 1, H, W}), u(dev, {N, 1, H, W}), v(dev, {N, 1, H, W}) {
    std::vector<float> img = ref::random_floats(image.numel(), 3, 0.2f, 0.8f), m(mask.numel()), uu(m.size()),
                       vv(m.size());
    for (int n = 0; n < N; ++n)
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
          const int i = (n * H + y) * W + x, cls = x < 20 && y < 20 ? 1 : (x > 28 && y > 12 ? 2 : 0);
          m[i] = float(cls), uu[i] = cls ? float(x * 5) : 0, vv[i] = cls ? float(y * 7) : 0;
          if (cls)
            for (int k = 0; k < 3; ++k) img[((n * 3 + k) * H + y) * W + x] = cls == 1 ? 0.9f : 0.1f;
        }
    image.upload(img), mask.upload(m), u.upload(uu), v.upload(vv);
  }
};

std::vector<float>& weight_of(net::Description& d, const std::string& layer) {
  for (auto& l : d.layers)
    if (l.name == layer) return l.weights.at("weight");
  throw std::runtime_error("no layer " + layer);
}

}  // namespace

TEST(EncoderNet, TapsAreTheStageEndsAtEachStride) {
  const auto taps = net::find_taps(tiny_encoder(), 32, 48);
  EXPECT_EQ(taps[0], "s2_project");  // not s4_expand (wider, still at stride 2)
  EXPECT_EQ(taps[1], "s4_add");
  EXPECT_EQ(taps[2], "s8_add");
  EXPECT_EQ(taps[3], "s16_add");
  EXPECT_THROW(net::find_taps(tiny_encoder(), 30, 48), std::runtime_error);  // no stride-16 map of 30 rows
}

// The network's input is RGB in [0, 1]: its encoder part must compute what the encoder computes on
// (255 x - mean) / std in the encoder's channel order, BGR included.
TEST(EncoderNet, AppliesTheEncodersInputConvention) {
  for (const std::string channels : {"RGB", "BGR"}) {
    const net::Description enc = tiny_encoder(channels);
    net::Description det = net::dpod_network_on_encoder(enc, config(), 5);
    det.outputs = {"s8_add"};
    net::Description ref_enc = enc;
    ref_enc.outputs = {"s8_add"};
    const std::vector<float> x = ref::random_floats(2 * 3 * 32 * 48, 7, 0.0f, 1.0f);
    const net::InputConvention c = net::InputConvention::of(enc);
    std::vector<float> pre(x.size());
    const size_t plane = 32 * 48;
    for (int n = 0; n < 2; ++n)
      for (int k = 0; k < 3; ++k) {
        const int src = channels == "BGR" ? 2 - k : k;  // encoder channel k holds image channel src
        for (size_t i = 0; i < plane; ++i)
          pre[(n * 3 + k) * plane + i] = (255 * x[(n * 3 + src) * plane + i] - c.mean[k]) / c.std[k];
      }
    auto run = [&](const net::Description& d, const std::vector<float>& in) {
      net::Network net(test_device(), d);
      vk::Tensor t(test_device(), {2, 3, 32, 48});
      t.upload(in);
      return net.forward(t)[0]->download();
    };
    const std::vector<float> got = run(det, x), want = run(ref_enc, pre);
    ASSERT_EQ(got.size(), want.size());
    double worst = 0;
    for (size_t i = 0; i < got.size(); ++i)
      worst = std::max(worst, double(std::abs(got[i] - want[i])) / (1e-4 + std::abs(want[i])));
    EXPECT_LT(worst, 1e-3) << channels;
  }
}

// The encoder's layers as the trainer runs them (convolutions with their ReLU6 fused into the forward,
// depthwise convolutions with their own weight-gradient shader) against central differences of the loss.
TEST(EncoderNet, GradientsThroughTheEncoderMatchFiniteDifferences) {
  auto& dev = test_device();
  const net::Description d = net::dpod_network_on_encoder(tiny_encoder(), config(), 5);
  FixedBatch b(dev);
  vk::ops::AdamParams still;
  still.lr = 0, still.weight_decay = 0;
  auto loss_of = [&](const net::Description& desc) {
    train::GraphTrainer t(dev, desc, {}, still);
    t.bind(b.image, b.mask, b.u, b.v);
    return double(t.step().total);
  };
  train::GraphTrainer t(dev, d, {}, still);
  t.bind(b.image, b.mask, b.u, b.v);
  t.step();
  const auto grads = t.gradients();
  int checked = 0;
  for (const std::string name : {"stem", "s4_dw", "s8_dw", "s8_expand", "s16_b_expand"}) {
    ASSERT_TRUE(grads.count(name)) << name;
    const std::vector<float>& g = grads.at(name).at("weight");
    std::vector<size_t> order(g.size());
    for (size_t i = 0; i < order.size(); ++i) order[i] = i;
    std::partial_sort(order.begin(), order.begin() + 2, order.end(),
                      [&](size_t x, size_t y) { return std::abs(g[x]) > std::abs(g[y]); });
    for (int r = 0; r < 2; ++r) {
      const size_t i = order[r];
      const float eps = 4e-3f;
      net::Description plus = d, minus = d;
      weight_of(plus, name)[i] += eps;
      weight_of(minus, name)[i] -= eps;
      const double fd = (loss_of(plus) - loss_of(minus)) / (2.0 * eps);
      EXPECT_NEAR(g[i], fd, 0.08 * std::abs(fd) + 4e-4) << name << ".weight[" << i << "]";
      std::printf("%-14s %4zu  backward %+.5f  differences %+.5f\n", name.c_str(), i, g[i], fd);
      ++checked;
    }
  }
  EXPECT_EQ(checked, 10);
}

TEST(EncoderNet, FrozenLayersStayAndTheRestLearns) {
  auto& dev = test_device();
  net::EncoderNetConfig c = config();
  c.freeze_through = "s8_add";
  const net::Description d = net::dpod_network_on_encoder(tiny_encoder(), c, 5);
  const auto frozen = net::frozen_layers(d);
  ASSERT_FALSE(frozen.empty());
  EXPECT_EQ(frozen.back(), "s8_add");
  EXPECT_EQ(std::count(frozen.begin(), frozen.end(), "s16_dw"), 0);
  FixedBatch b(dev);
  vk::Tensor &image = b.image, &mask = b.mask, &u = b.u, &v = b.v;
  vk::ops::AdamParams adam;
  adam.lr = 1e-2f;
  train::GraphTrainer t(dev, d, {}, adam, frozen);
  t.bind(image, mask, u, v);
  // What does not train: the frozen layers' weights and biases, counted from the description.
  size_t frozen_params = 0;
  for (const auto& name : frozen)
    for (const auto& [key, w] : d.find(name)->weights)
      if (key == "weight" || key == "bias") frozen_params += w.size();
  EXPECT_GT(frozen_params, 0u);
  EXPECT_EQ(t.parameter_count() - t.trained_parameter_count(), frozen_params);
  {
    // The frozen prefix runs forward only, its ReLU6s fused into the convolutions: the same forward as the
    // unfrozen network's.
    train::GraphTrainer all(dev, d, {}, adam);
    all.bind(image, mask, u, v);
    EXPECT_EQ(all.trained_parameter_count(), all.parameter_count());
    EXPECT_EQ(all.parameter_count(), t.parameter_count());
    const auto a = all.evaluate(), f = t.evaluate();
    EXPECT_NEAR(a.mask, f.mask, 1e-5 * a.mask);
    EXPECT_NEAR(a.u, f.u, 1e-5 * a.u);
  }
  const auto first = t.step();
  train::LossTerms last;
  for (int i = 0; i < 30; ++i) last = t.step();
  EXPECT_LT(last.total, 0.8f * first.total) << first.total << " -> " << last.total;
  const net::Description after = t.export_description();
  for (const auto& name : {std::string("stem"), std::string("s8_dw"), std::string("s8_b_project")})
    EXPECT_EQ(after.find(name)->weights.at("weight"), d.find(name)->weights.at("weight"))
        << name << " changed";
  for (const auto& name : {std::string("s16_dw"), std::string("dec_conv2"), std::string("mask")})
    EXPECT_NE(after.find(name)->weights.at("weight"), d.find(name)->weights.at("weight"))
        << name << " did not learn";
}

// The refiner on an imported encoder: both branches are copies of the encoder up to its stride-4 map, with
// its weights, frozen; the untrained network returns zero corrections; a training step leaves the copies
// as they were and moves the trunk, whose gradient (through the difference of the frozen branches) agrees
// with central differences.
TEST(EncoderNet, RefinerBranchesAreFrozenCopiesOfTheEncoder) {
  net::RefinerNetConfig c;
  c.crop = 32, c.width_base = 4, c.hidden = 8;
  const net::Description enc = tiny_encoder();
  net::Description d = net::refiner_network_on_encoder(enc, c, "", 3);
  EXPECT_EQ(d.metadata.at("encoder_tap"), "s4_add");
  const std::vector<std::string> frozen = net::frozen_layers(d);
  const std::vector<std::string> needed = net::layers_needed(enc, {"s4_add"});
  ASSERT_EQ(frozen.size(), 2 * needed.size());
  for (const auto& n : needed) {
    EXPECT_NE(std::find(frozen.begin(), frozen.end(), "img/" + n), frozen.end()) << n;
    EXPECT_NE(std::find(frozen.begin(), frozen.end(), "ren/" + n), frozen.end()) << n;
  }
  net::Description e = enc;
  EXPECT_EQ(weight_of(d, "img/stem"), weight_of(e, "stem"));
  EXPECT_EQ(weight_of(d, "ren/s4_project"), weight_of(e, "s4_project"));
  EXPECT_THROW(net::refiner_network_on_encoder(enc, c, "s8_add"), std::runtime_error);  // not at stride 4
  {
    // The two copies' weights and biases are all that does not train.
    size_t copies = 0;
    for (const auto& name : frozen)
      for (const auto& [key, w] : d.find(name)->weights)
        if (key == "weight" || key == "bias") copies += w.size();
    train::PoseGraph g(test_device(), d);
    EXPECT_GT(copies, 0u);
    EXPECT_EQ(g.parameter_count() - g.trained_parameter_count(), copies);
  }

  auto fill = [](train::PoseGraph& g, int N) {
    g.input("image").upload(ref::random_floats(size_t(N) * 3 * 32 * 32, 41, 0.0f, 1.0f));
    g.input("render").upload(ref::random_floats(size_t(N) * 3 * 32 * 32, 42, 0.0f, 1.0f));
    g.input("q0").upload(std::vector<float>{1, 0, 0, 0, 0.6f, 0.8f, 0, 0});
    g.input("p0").upload(ref::random_floats(size_t(N) * 2, 43, -0.3f, 0.3f));
  };
  {
    train::PoseGraph g(test_device(), d);
    g.bind(2);
    fill(g, 2);
    g.forward(true);
    for (size_t k = 0; k < 3; ++k)
      for (float v : g.output(k).download()) EXPECT_EQ(v, 0.0f) << "output " << k;
  }
  for (auto& l : d.layers)
    if (l.name == "rot" || l.name == "z" || l.name == "xy")
      l.weights["weight"] = ref::random_floats(l.weights["weight"].size(), 5, -0.3f, 0.3f);
  const std::vector<std::vector<float>> r = {ref::random_floats(8, 31, -1.0f, 1.0f),
                                             ref::random_floats(2, 32, -1.0f, 1.0f),
                                             ref::random_floats(4, 33, -1.0f, 1.0f)};
  vk::ops::AdamParams still;  // lr 0: the step computes gradients and moves nothing
  still.lr = 0, still.weight_decay = 0;
  train::PoseGraph g(test_device(), d, still);
  g.bind(2);
  fill(g, 2);
  auto loss = [&] { return render::test::weighted_outputs(g, r); };
  loss();
  render::test::backward_of_weighted(g, r);
  vk::Tensor* p = g.parameter("trunk_l2_0_conv1", "weight");
  ASSERT_NE(p, nullptr);
  const auto analytic = g.gradient("trunk_l2_0_conv1", "weight")->download();
  std::vector<float> w = p->download();
  double worst = 0, scale = 0;
  for (size_t j = 0; j < w.size(); j += w.size() / 6) {
    const float w0 = w[j], h = 2.5e-4f * std::max(1.0f, std::abs(w0));
    w[j] = w0 + h, p->upload(w);
    const double lp = loss();
    w[j] = w0 - h, p->upload(w);
    const double lm = loss();
    w[j] = w0, p->upload(w);
    const double numeric = (lp - lm) / (2.0 * h);
    worst = std::max(worst, std::abs(numeric - analytic[j]));
    scale = std::max(scale, std::abs(numeric));
  }
  std::printf("[grad] refiner on an encoder, trunk_l2_0_conv1: worst %.2e of %.2e\n", worst, scale);
  EXPECT_GT(scale, 1e-6);
  EXPECT_LT(worst, 0.02 * scale + 1e-5);

  // A real step: the frozen copies stay, the trunk moves.
  train::PoseGraph t(test_device(), d);
  t.bind(2);
  fill(t, 2);
  const auto stem0 = t.parameter("img/stem", "weight")->download();
  const auto trunk0 = t.parameter("trunk_l2_0_conv1", "weight")->download();
  render::test::weighted_outputs(t, r);
  render::test::backward_of_weighted(t, r);
  EXPECT_EQ(t.parameter("img/stem", "weight")->download(), stem0);
  EXPECT_NE(t.parameter("trunk_l2_0_conv1", "weight")->download(), trunk0);
}
