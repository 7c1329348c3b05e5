// Adam on the device against a double-precision CPU Adam written from torch.optim.Adam's update rule
// (weight decay as L2 added to the gradient, bias-corrected moments), over several steps with a gradient that
// changes every step; a frozen parameter must stay unchanged.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "support/reference_ops.h"
#include "runtime/ops/adam.h"
#include "support/test_device.h"

using namespace dpod::vk;

namespace {

struct CpuAdam {
  double lr, b1, b2, eps, wd;
  std::vector<double> m, v;
  int t = 0;
  void step(std::vector<double>& w, const std::vector<double>& grad) {
    if (m.empty()) m.assign(w.size(), 0.0), v.assign(w.size(), 0.0);
    ++t;
    for (size_t i = 0; i < w.size(); ++i) {
      double g = grad[i] + wd * w[i];
      m[i] = b1 * m[i] + (1 - b1) * g;
      v[i] = b2 * v[i] + (1 - b2) * g * g;
      double mhat = m[i] / (1 - std::pow(b1, t)), vhat = v[i] / (1 - std::pow(b2, t));
      w[i] -= lr * mhat / (std::sqrt(vhat) + eps);
    }
  }
};

}  // namespace

TEST(AdamOptimizer, MatchesDoublePrecisionAdamOverSteps) {
  const ops::AdamParams hp;  // DPOD's: lr 3e-4, betas 0.9/0.999, eps 1e-8, weight decay 3e-5
  EXPECT_FLOAT_EQ(hp.lr, 3e-4f);
  EXPECT_FLOAT_EQ(hp.weight_decay, 3e-5f);
  const int n = 1000, steps = 5;
  auto w0 = ref::random_floats(n, 1, -2.0f, 2.0f), frozen0 = ref::random_floats(17, 2);
  Tensor w(test_device(), Shape{n}), g(test_device(), Shape{n}), fw(test_device(), Shape{17}),
      fg(test_device(), Shape{17});
  w.upload(w0);
  fw.upload(frozen0);
  fg.upload(ref::random_floats(17, 3));
  ops::Adam adam(test_device(), hp);
  adam.add(w, g);
  int frozen_index = adam.add(fw, fg);
  adam.set_frozen(frozen_index, true);
  Sequence seq(test_device());
  adam.record(seq);  // recorded once, submitted every step
  CpuAdam cpu{hp.lr, hp.beta1, hp.beta2, hp.eps, hp.weight_decay};
  std::vector<double> wr(w0.begin(), w0.end());
  double worst = 0;
  for (int s = 0; s < steps; ++s) {
    // Gradients of varied magnitude, a few exactly zero (then only weight decay moves the parameter).
    auto gs = ref::random_floats(n, 10 + s, -1.0f, 1.0f);
    for (int i = 0; i < n; ++i)
      gs[i] *= (i % 10 == 0) ? 0.0f : std::pow(10.0f, static_cast<float>(i % 5) - 2.0f);
    g.upload(gs);
    adam.next_step();
    seq.submit();
    cpu.step(wr, std::vector<double>(gs.begin(), gs.end()));
    auto got = w.download();
    // The step is at most ~lr per parameter: compare the total displacement relative to lr.
    for (int i = 0; i < n; ++i) worst = std::max(worst, std::abs(got[i] - wr[i]) / hp.lr);
  }
  std::printf("[adam] %d steps, %d parameters: largest |device - double| = %.2e * lr\n", steps, n, worst);
  EXPECT_EQ(adam.step(), steps);
  // fp32 parameters of size ~1 carry ~1.2e-7 absolute rounding per step: ~4e-4 lr per step.
  EXPECT_LT(worst, 1e-2);
  EXPECT_EQ(fw.download(), frozen0);
  // Displacements of the CPU reference: the test would fail if the device did nothing.
  double moved = 0;
  for (int i = 0; i < n; ++i) moved = std::max(moved, std::abs(wr[i] - w0[i]));
  EXPECT_GT(moved, 2 * hp.lr);
}

// A parameter with lr_scale s follows double-precision Adam at lr * s, in the same optimizer as one at the
// plain lr (the heads' faster learning rate); a negative scale is refused.
TEST(AdamOptimizer, PerParameterLearningRateScale) {
  const ops::AdamParams hp;
  const int n = 333, steps = 4;
  const float scale = 7.5f;
  auto w0 = ref::random_floats(n, 4, -2.0f, 2.0f);
  Tensor w(test_device(), Shape{n}), ws(test_device(), Shape{n}), g(test_device(), Shape{n});
  w.upload(w0);
  ws.upload(w0);
  ops::Adam adam(test_device(), hp);
  adam.add(w, g);
  adam.add(ws, g, false, scale);
  EXPECT_THROW(adam.add(ws, g, false, -1.0f), Error);
  Sequence seq(test_device());
  adam.record(seq);
  CpuAdam plain{hp.lr, hp.beta1, hp.beta2, hp.eps, hp.weight_decay};
  CpuAdam scaled{hp.lr * scale, hp.beta1, hp.beta2, hp.eps, hp.weight_decay};
  std::vector<double> wr(w0.begin(), w0.end()), wsr = wr;
  for (int s = 0; s < steps; ++s) {
    auto gs = ref::random_floats(n, 40 + s, -1.0f, 1.0f);
    g.upload(gs);
    adam.next_step();
    seq.submit();
    const std::vector<double> gd(gs.begin(), gs.end());
    plain.step(wr, gd);
    scaled.step(wsr, gd);
  }
  const auto got = w.download(), got_s = ws.download();
  double worst = 0, worst_s = 0, moved = 0, moved_s = 0;
  for (int i = 0; i < n; ++i) {
    worst = std::max(worst, std::abs(got[i] - wr[i]) / hp.lr);
    worst_s = std::max(worst_s, std::abs(got_s[i] - wsr[i]) / (hp.lr * scale));
    moved = std::max(moved, std::abs(wr[i] - w0[i]));
    moved_s = std::max(moved_s, std::abs(wsr[i] - w0[i]));
  }
  EXPECT_LT(worst, 1e-2);
  EXPECT_LT(worst_s, 1e-2);
  EXPECT_GT(moved_s, 0.9 * scale * moved) << "the scaled parameter must move about scale times as far";
}
