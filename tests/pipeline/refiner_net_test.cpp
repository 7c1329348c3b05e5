// The refiner network's device graph: the untrained network returns zero corrections exactly (the input
// pose), and the back-propagated gradients of parameters in every part of the graph (both branches and
// their difference, the trunk, the three heads and the x-y head's use of the refined z) agree with central
// finite differences of the device forward, with the rotation head on the spatial map and on the pooled
// features.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "pipeline/refiner_net.h"
#include "support/test_device.h"
#include "tiny_refiner.h"

using namespace dpod;

namespace {

net::RefinerNetConfig tiny() {
  net::RefinerNetConfig c;
  c.crop = 32;
  c.width_base = 4;
  c.hidden = 8;
  return c;
}

std::vector<float> random_values(size_t n, uint32_t seed, float lo, float hi) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> d(lo, hi);
  std::vector<float> v(n);
  for (auto& x : v) x = d(rng);
  return v;
}

void fill_inputs(train::PoseGraph& g, int N, int S, uint32_t seed) {
  g.input("image").upload(random_values(static_cast<size_t>(N) * 3 * S * S, seed, 0, 1));
  g.input("render").upload(random_values(static_cast<size_t>(N) * 3 * S * S, seed + 1, 0, 1));
  std::vector<float> q = random_values(static_cast<size_t>(N) * 4, seed + 2, -1, 1);
  for (int n = 0; n < N; ++n) {
    float s = 0;
    for (int k = 0; k < 4; ++k) s += q[4 * n + k] * q[4 * n + k];
    for (int k = 0; k < 4; ++k) q[4 * n + k] /= std::sqrt(s);
  }
  g.input("q0").upload(q);
  g.input("p0").upload(random_values(static_cast<size_t>(N) * 2, seed + 3, -0.3f, 0.3f));
}

}  // namespace

TEST(RefinerNet, UntrainedReturnsZeroCorrections) {
  const auto c = tiny();
  train::PoseGraph g(test_device(), net::refiner_network(c, 7));
  g.bind(3);
  fill_inputs(g, 3, c.crop, 11);
  for (bool training : {true, false}) {
    g.forward(training);
    ASSERT_EQ(g.output_count(), 3u);
    const size_t sizes[3] = {12, 3, 6};
    for (size_t k = 0; k < 3; ++k) {
      const auto o = g.output(k).download();
      ASSERT_EQ(o.size(), sizes[k]);
      for (float v : o) EXPECT_EQ(v, 0.0f) << "output " << k << (training ? " (training)" : " (inference)");
    }
  }
}

// (rotation input, crop): at crop 32 the trunk's map is already 4 x 4; at 64 the spatial input max-pools it.
class RefinerNetGradients : public ::testing::TestWithParam<std::pair<const char*, int>> {};

TEST_P(RefinerNetGradients, MatchFiniteDifferences) {
  auto c = tiny();
  c.rotation_input = GetParam().first;
  c.crop = GetParam().second;
  net::Description d = net::refiner_network(c, 3);
  // Non-zero last layers, so that gradients reach everything.
  for (auto& l : d.layers)
    if (l.name == "rot" || l.name == "z" || l.name == "xy")
      l.weights["weight"] = random_values(l.weights["weight"].size(), 5, -0.3f, 0.3f);
  vk::ops::AdamParams frozen;
  frozen.lr = 0;
  frozen.weight_decay = 0;
  train::PoseGraph g(test_device(), d, frozen);
  const int N = 2;
  g.bind(N);
  fill_inputs(g, N, c.crop, 21);
  std::vector<std::vector<float>> r = {random_values(4 * N, 31, -1, 1), random_values(N, 32, -1, 1),
                                       random_values(2 * N, 33, -1, 1)};
  auto loss = [&] { return render::test::weighted_outputs(g, r); };
  loss();
  render::test::backward_of_weighted(g, r);

  const std::pair<const char*, const char*> params[] = {{"img_conv1", "weight"},
                                                        {"ren_conv1", "weight"},
                                                        {"img_l1_1_conv2_bn", "scale"},
                                                        {"trunk_l2_0_conv1", "weight"},
                                                        {"trunk_l2_0_down", "weight"},
                                                        {"rot_fc1", "weight"},
                                                        {"rot_map", "weight"},
                                                        {"z_fc1", "weight"},
                                                        {"z", "bias"},
                                                        {"xy_fc1", "bias"},
                                                        {"xy", "weight"}};
  for (const auto& [layer, name] : params) {
    vk::Tensor* p = g.parameter(layer, name);
    if (!p && std::string(layer) == "rot_map" && c.rotation_input == "pooled") continue;
    ASSERT_NE(p, nullptr) << layer << "/" << name;
    const auto analytic = g.gradient(layer, name)->download();
    std::vector<float> w = p->download();
    double worst = 0, scale = 0;
    for (size_t j = 0; j < w.size(); j += std::max<size_t>(1, w.size() / 5)) {
      // The step that crosses no kink agrees; one that crosses a ReLU or max-pool kink does not. So each
      // entry counts with the best of three steps (a wrong path is off at every step).
      const float w0 = w[j];
      double best = 1e30;
      for (float rel : {5e-4f, 2.5e-4f, 1e-4f}) {
        const float h = rel * std::max(1.0f, std::abs(w0));
        w[j] = w0 + h;
        p->upload(w);
        const double lp = loss();
        w[j] = w0 - h;
        p->upload(w);
        const double lm = loss();
        w[j] = w0;
        p->upload(w);
        const double numeric = (lp - lm) / (2.0 * h);
        best = std::min(best, std::abs(numeric - analytic[j]));
        scale = std::max(scale, std::abs(numeric));
      }
      worst = std::max(worst, best);
    }
    EXPECT_GT(scale, 1e-6) << layer << "/" << name << ": no gradient reaches it";
    // Central differences in fp32 through ReLU and max-pool kinks, batch statistics and 30 layers. At crop
    // 64 a single step of 5e-4 was still 10% off at the trunk (the error shrank with the step: kinks, not a
    // wrong gradient); the best of three steps is within 1.1% everywhere (measured). A wrong or missing path
    // is off by 100%.
    EXPECT_LT(worst, 0.02 * scale + 1e-4) << layer << "/" << name;
  }
}

INSTANTIATE_TEST_SUITE_P(RotationInput, RefinerNetGradients,
                         ::testing::Values(std::make_pair("spatial", 32), std::make_pair("spatial", 64),
                                           std::make_pair("pooled", 32)));
