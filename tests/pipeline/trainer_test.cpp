// The graph trainer: a tiny DPOD network learns a fixed synthetic batch (the loss must fall), and an
// exported checkpoint with optimizer state resumes to exactly the same next step.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "support/reference_ops.h"
#include "pipeline/architectures.h"
#include "pipeline/trainer.h"
#include "support/test_device.h"

using namespace dpod;

namespace {

struct Batch {
  vk::Tensor image, mask, u, v;
  explicit Batch(vk::Device& d, int N, int H, int W)
      : image(d, {N, 3, H, W}), mask(d, {N, 1, H, W}), u(d, {N, 1, H, W}), v(d, {N, 1, H, W}) {
    // Two "objects": a bright square (class 1) and a dark disc (class 2) on noise; u and v are linear codes
    // over each object, as a correspondence map would be.
    std::vector<float> img = ref::random_floats(image.numel(), 51, 0.3f, 0.7f), m(mask.numel(), 0.f),
                       uu(mask.numel(), 0.f), vv(mask.numel(), 0.f);
    for (int n = 0; n < N; ++n)
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
          int i = (n * H + y) * W + x;
          int cls = 0;
          if (x >= 4 + 3 * n && x < 20 + 3 * n && y >= 4 && y < 20) cls = 1;
          if ((x - 34) * (x - 34) + (y - 20 + n) * (y - 20 + n) < 64) cls = 2;
          m[i] = static_cast<float>(cls);
          if (cls) {
            uu[i] = static_cast<float>((x * 5) % 256);
            vv[i] = static_cast<float>((y * 7) % 256);
            for (int c = 0; c < 3; ++c) img[((n * 3 + c) * H + y) * W + x] = cls == 1 ? 0.9f - 0.2f * c : 0.1f + 0.1f * c;
          }
        }
    image.upload(img);
    mask.upload(m);
    u.upload(uu);
    v.upload(vv);
  }
};

net::Description tiny_dpod(int head_width = 0) {
  auto cfg = net::DpodNetConfig::from_preset("small", 2);
  cfg.height = 32, cfg.width = 48, cfg.width_base = 8, cfg.head_width = head_width;
  return net::dpod_network(cfg, 3);
}

}  // namespace

TEST(Trainer, LowersTheLossOnAFixedBatch) {
  auto& dev = test_device();
  Batch b(dev, 2, 32, 48);
  // A larger learning rate than DPOD's 3e-4, so that 40 steps show learning rather than noise.
  vk::ops::AdamParams adam;
  adam.lr = 1e-2f;
  train::GraphTrainer t(dev, tiny_dpod(), {}, adam);
  t.bind(b.image, b.mask, b.u, b.v);
  auto first = t.step();
  ASSERT_TRUE(std::isfinite(first.total)) << first.total;
  EXPECT_GT(first.u, 4.0f);  // about log(256) = 5.5 at the start
  train::LossTerms last;
  for (int i = 0; i < 40; ++i) last = t.step();
  EXPECT_EQ(t.steps_done(), 41);
  EXPECT_LT(last.total, 0.6f * first.total) << "first " << first.total << " last " << last.total;
  EXPECT_LT(last.mask, first.mask);
  std::printf("loss %.3f -> %.3f after %d steps (mask %.3f -> %.3f, u %.3f -> %.3f)\n", first.total, last.total,
              t.steps_done(), first.mask, last.mask, first.u, last.u);
}

TEST(Trainer, CheckpointResumesExactly) {
  auto& dev = test_device();
  Batch b(dev, 2, 32, 48);
  train::GraphTrainer a(dev, tiny_dpod());
  a.bind(b.image, b.mask, b.u, b.v);
  for (int i = 0; i < 3; ++i) a.step();
  net::Description ckpt = net::parse(net::serialize(a.export_description(true)), "checkpoint");
  train::GraphTrainer resumed(dev, ckpt);
  resumed.restore_optimizer(ckpt);
  resumed.bind(b.image, b.mask, b.u, b.v);
  EXPECT_EQ(resumed.steps_done(), 3);
  auto la = a.step(), lb = resumed.step();
  EXPECT_FLOAT_EQ(la.total, lb.total);
  EXPECT_FLOAT_EQ(la.mask, lb.mask);
}

TEST(Trainer, RejectsMismatchedTargets) {
  auto& dev = test_device();
  Batch b(dev, 2, 32, 48);
  vk::Tensor small(dev, {2, 1, 16, 24});
  train::GraphTrainer t(dev, tiny_dpod());
  EXPECT_THROW(t.bind(b.image, small, b.u, b.v), std::runtime_error);
  EXPECT_THROW(t.step(), std::runtime_error);  // nothing bound
}

// LossWeights::uv_pixels: U/V heads on the gathered object pixels must train exactly like dense heads when
// every object pixel fits (the same losses and, after a few steps, the same weights up to summation order),
// also with smoothed targets, with unused slots, and with a hidden layer in each head (head_width: the
// whole "<head>_*" chain runs on the gathered pixels); with fewer slots than object pixels they still learn.
TEST(Trainer, ObjectPixelHeadsMatchDenseHeads) {
  auto& dev = test_device();
  Batch b(dev, 2, 32, 48);
  train::LossWeights dense;
  dense.uv_sigma = 2.0f;
  vk::ops::AdamParams adam;
  adam.lr = 1e-2f;
  for (const int head_width : {0, 13})
    for (const int spare : {0, 29}) {  // every head pixel fits: nothing is dropped; spare slots stay unused
      SCOPED_TRACE("head_width " + std::to_string(head_width) + ", spare slots " + std::to_string(spare));
      train::LossWeights sparse = dense;
      sparse.uv_pixels = 2 * 16 * 24 + spare;
      train::GraphTrainer a(dev, tiny_dpod(head_width), dense, adam),
          c(dev, tiny_dpod(head_width), sparse, adam);
      a.bind(b.image, b.mask, b.u, b.v);
      c.bind(b.image, b.mask, b.u, b.v);
      for (int i = 0; i < 4; ++i) {
        auto la = a.step(), lc = c.step();
        EXPECT_NEAR(la.mask, lc.mask, 1e-4f * std::abs(la.mask)) << "step " << i;
        EXPECT_NEAR(la.u, lc.u, 1e-4f * std::abs(la.u)) << "step " << i;
        EXPECT_NEAR(la.v, lc.v, 1e-4f * std::abs(la.v)) << "step " << i;
      }
      const net::Description da = a.export_description(), dc = c.export_description();
      ASSERT_EQ(da.layers.size(), dc.layers.size());
      EXPECT_EQ(da.layers.size(), tiny_dpod().layers.size() + (head_width ? 4u : 0u));
      double worst = 0, scale = 0;
      for (size_t i = 0; i < da.layers.size(); ++i)
        for (const auto& [name, w] : da.layers[i].weights) {
          const auto& wc = dc.layers[i].weights.at(name);
          ASSERT_EQ(w.size(), wc.size()) << da.layers[i].name << "." << name;
          for (size_t k = 0; k < w.size(); ++k) {
            worst = std::max(worst, std::abs(double(w[k]) - wc[k]));
            scale = std::max(scale, std::abs(double(w[k])));
          }
        }
      EXPECT_LT(worst, 1e-4 * scale) << "largest weight difference after 4 steps";
    }

  train::LossWeights few = dense;
  few.uv_pixels = 37;  // far fewer than the batch's object pixels: a subsample of them
  for (const int head_width : {0, 13}) {
    train::GraphTrainer f(dev, tiny_dpod(head_width), few, adam);
    f.bind(b.image, b.mask, b.u, b.v);
    auto first = f.step();
    train::LossTerms last;
    for (int i = 0; i < 30; ++i) last = f.step();
    ASSERT_TRUE(std::isfinite(last.total));
    EXPECT_LT(last.u, first.u) << "head_width " << head_width;
    EXPECT_LT(last.v, first.v) << "head_width " << head_width;
  }
}

// The U/V chain that runs on the selected pixels must be per pixel and without batch norm (its statistics
// would count the unused slots): such a head is refused with uv_pixels, naming the layer, and trains dense.
TEST(Trainer, ObjectPixelHeadsRefuseBatchNorm) {
  auto& dev = test_device();
  Batch b(dev, 2, 32, 48);
  net::Builder nb("bn-head");
  uint32_t seed = 5;
  auto x = nb.input("image", {-1, 3, 32, 48});
  auto d = net::conv_bn(nb, x, 3, 8, 3, 2, 1, true, seed, "dec");  // the heads at half resolution
  auto head = [&](const std::string& in, int classes, const std::string& name) {
    return nb.conv(in, 8, classes, 1, 1, 0, true, net::he_weights(classes, 8, 1, seed++),
                   std::vector<float>(classes, 0.0f), name);
  };
  nb.output(head(d, 3, "mask"));
  const std::vector<float> ones(8, 1.0f), zeros(8, 0.0f);
  nb.output(head(nb.batchnorm(d, ones, zeros, zeros, ones, 1e-5f, "u_norm"), 256, "u"));
  nb.output(head(d, 256, "v"));
  train::LossWeights sparse;
  sparse.uv_pixels = 100;
  train::GraphTrainer refused(dev, nb.description(), sparse);
  try {
    refused.bind(b.image, b.mask, b.u, b.v);
    ADD_FAILURE() << "a batch-norm layer in the U head was accepted on selected pixels";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("u_norm"), std::string::npos) << e.what();
  }
  train::GraphTrainer dense(dev, nb.description());
  dense.bind(b.image, b.mask, b.u, b.v);
  EXPECT_TRUE(std::isfinite(dense.step().total));
}

// The detector trainer's gradients end to end (issue 26: a broken batch-norm backward still let the loss
// fall): every layer's backward, the three losses with their class weights, the batch norms in training
// mode and the concatenations, against central differences of the total loss the same trainer reports.
// Adam's learning rate is 0, so a step computes the loss and the gradients without changing the weights.
// Checked: the two weights with the largest gradients in each of seven layers spread over the network.
TEST(Trainer, GradientsMatchFiniteDifferencesEndToEnd) {
  auto& dev = test_device();
  Batch b(dev, 2, 32, 48);
  vk::ops::AdamParams still;
  still.lr = 0, still.weight_decay = 0;
  const net::Description d = tiny_dpod();
  auto loss_of = [&](const net::Description& desc) {
    train::GraphTrainer t(dev, desc, {}, still);
    t.bind(b.image, b.mask, b.u, b.v);
    return static_cast<double>(t.step().total);
  };
  train::GraphTrainer t(dev, d, {}, still);
  t.bind(b.image, b.mask, b.u, b.v);
  t.step();
  const auto grads = t.gradients();
  std::vector<size_t> with_weights;
  for (size_t i = 0; i < d.layers.size(); ++i)
    if (d.layers[i].weights.count("weight")) with_weights.push_back(i);
  ASSERT_GE(with_weights.size(), 7u);
  int checked = 0;
  double worst = 0;
  for (int k = 0; k < 7; ++k) {
    const net::Layer& layer = d.layers[with_weights[k * (with_weights.size() - 1) / 6]];
    for (const auto& [pname, values] : layer.weights) {
      ASSERT_TRUE(grads.count(layer.name) && grads.at(layer.name).count(pname)) << layer.name << "." << pname;
      const std::vector<float>& g = grads.at(layer.name).at(pname);
      ASSERT_EQ(g.size(), values.size()) << layer.name << "." << pname;
      std::vector<size_t> order(g.size());
      for (size_t i = 0; i < order.size(); ++i) order[i] = i;
      std::partial_sort(order.begin(), order.begin() + std::min<size_t>(2, order.size()), order.end(),
                        [&](size_t x, size_t y) { return std::abs(g[x]) > std::abs(g[y]); });
      for (size_t r = 0; r < std::min<size_t>(2, order.size()); ++r) {
        const size_t i = order[r];
        const float eps = 4e-3f;
        net::Description plus = d, minus = d;
        for (auto& l : plus.layers)
          if (l.name == layer.name) l.weights[pname][i] += eps;
        for (auto& l : minus.layers)
          if (l.name == layer.name) l.weights[pname][i] -= eps;
        const double fd = (loss_of(plus) - loss_of(minus)) / (2.0 * eps);
        EXPECT_NEAR(g[i], fd, 0.08 * std::abs(fd) + 4e-4)
            << layer.name << "." << pname << "[" << i << "] (" << layer.type << ")";
        std::printf("%-16s %-7s %5zu  backward %+.5f  differences %+.5f\n", layer.name.c_str(), pname.c_str(),
                    i, g[i], fd);
        worst = std::max(worst, std::abs(g[i] - fd) / std::abs(fd));
        ++checked;
      }
    }
  }
  EXPECT_GE(checked, 14);
  std::printf("%d weights, worst relative difference %.4f\n", checked, worst);
}
