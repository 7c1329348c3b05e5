// A short training run on the device: a tiny network built from the training layers
//   conv3x3(3->8)-BN-ReLU -> maxpool 2x2 -> conv3x3(8->8)-ReLU -> upsample x2 -> concat with the first ReLU
//   -> conv1x1(16->4) -> per-pixel softmax cross-entropy (background class down-weighted, as DPOD's mask
//   loss)
// trained with Adam on one fixed batch. The labels are a function of the input pixel (the signs of two input
// channels), so the network can fit them; the loss must fall below half of the first step's loss within 30
// steps. The forward, backward and optimizer step are recorded once into one sequence and submitted per step.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>

#include "support/reference_ops.h"
#include "runtime/ops/adam.h"
#include "runtime/ops/backward.h"
#include "runtime/ops/batchnorm_train.h"
#include "runtime/ops/conv2d_backward.h"
#include "runtime/ops/elementwise.h"
#include "runtime/ops/loss.h"
#include "runtime/ops/tensor_ops.h"
#include "support/test_device.h"

using namespace dpod::vk;

namespace {

Device& dev() {
  return test_device();
}

// A parameter with its gradient, initialised uniformly in +-scale.
struct Param {
  Tensor w, g;
  Param(const Shape& s, float scale, uint32_t seed) : w(dev(), s), g(dev(), s) {
    auto v = ref::random_floats(s.numel(), seed, -scale, scale);
    w.upload(v);
  }
  Param(const Shape& s, float value) : w(dev(), s), g(dev(), s) {
    w.upload(std::vector<float>(static_cast<size_t>(s.numel()), value));
  }
};

ops::Conv2dParams conv_params(int in, int out, int k) {
  ops::Conv2dParams p;
  p.in_channels = in, p.out_channels = out, p.kernel_h = p.kernel_w = k;
  p.pad_top = p.pad_left = p.pad_bottom = p.pad_right = k / 2;
  return p;
}

}  // namespace

TEST(TrainTinyNetwork, AdamLowersThePerPixelCrossEntropy) {
  const int N = 2, H = 12, W = 16, C1 = 8, K = 4;
  const Shape xs{N, 3, H, W}, f1{N, C1, H, W}, f2{N, C1, H / 2, W / 2}, cat{N, 2 * C1, H, W}, zs{N, K, H, W};
  // Input and labels: class = [x0 > 0] + 2 [x1 > 0] per pixel.
  auto x = ref::random_floats(xs.numel(), 1);
  std::vector<int32_t> labels(static_cast<size_t>(N) * H * W);
  for (int n = 0; n < N; ++n)
    for (int p = 0; p < H * W; ++p)
      labels[static_cast<size_t>(n) * H * W + p] =
          (x[(n * 3 + 0) * H * W + p] > 0 ? 1 : 0) + (x[(n * 3 + 1) * H * W + p] > 0 ? 2 : 0);
  Tensor xt(dev(), xs), lt(dev(), Shape{N, H, W});
  xt.upload(x);
  ops::upload_labels(lt, labels);

  // Layers and parameters (uniform init with bound 1 / sqrt(fan_in), as PyTorch's default).
  ops::Conv2dTrain conv1(dev(), conv_params(3, C1, 3)), conv2(dev(), conv_params(C1, C1, 3)),
      conv3(dev(), conv_params(2 * C1, K, 1));
  ops::BatchNormTrain bn1(dev(), C1);
  ops::MaxPool2dTrain pool(dev(), ops::MaxPoolParams{});
  ops::Relu relu(dev());
  ops::ReluBackward relu_b(dev());
  ops::ResizeBilinear up(dev(), 2.0f, 2.0f);
  ops::ResizeBilinearBackward up_b(dev(), 2.0f, 2.0f);
  ops::Concat concat(dev(), 1);
  ops::ConcatBackward concat_b(dev(), 1);
  ops::SoftmaxCrossEntropy ce(dev(), K,
                              {ops::Reduction::kMean, std::nullopt, ops::mask_class_weights(K, 0.5f)});
  Param w1(conv1.weight_shape(), 1 / std::sqrt(27.0f), 11), b1(Shape{C1}, 0.0f), gamma(Shape{C1}, 1.0f),
      beta(Shape{C1}, 0.0f), w2(conv2.weight_shape(), 1 / std::sqrt(72.0f), 12), b2(Shape{C1}, 0.0f),
      w3(conv3.weight_shape(), 1 / std::sqrt(16.0f), 13), b3(Shape{K}, 0.0f);
  Tensor run_mean(dev(), Shape{C1}), run_var(dev(), Shape{C1});
  run_mean.upload(std::vector<float>(C1, 0.0f));
  run_var.upload(std::vector<float>(C1, 1.0f));

  // Activations and their gradients.
  Tensor a1(dev(), f1), n1(dev(), f1), r1(dev(), f1), p1(dev(), f2), a2(dev(), f2), r2(dev(), f2),
      u(dev(), f1), c(dev(), cat), z(dev(), zs), loss(dev(), Shape{1});
  Tensor dz(dev(), zs), dc(dev(), cat), du(dev(), f1), dr1(dev(), f1), dr2(dev(), f2), da2(dev(), f2),
      dp1(dev(), f2), dn1(dev(), f1), da1(dev(), f1);

  // Adam with DPOD's betas, eps and weight decay; a larger learning rate than DPOD's 3e-4 so that 30 steps
  // make visible progress on this tiny problem.
  ops::AdamParams hp;
  hp.lr = 1e-2f;
  ops::Adam adam(dev(), hp);
  for (Param* p : {&w1, &b1, &gamma, &beta, &w2, &b2, &w3, &b3}) adam.add(p->w, p->g);

  Sequence seq(dev());
  // Forward.
  conv1.record_forward(seq, xt, w1.w, &b1.w, a1);
  bn1.record_forward(seq, a1, gamma.w, beta.w, run_mean, run_var, n1);
  relu.record(seq, n1, r1);
  pool.record_forward(seq, r1, p1);
  conv2.record_forward(seq, p1, w2.w, &b2.w, a2);
  relu.record(seq, a2, r2);
  up.record(seq, r2, u);
  concat.record(seq, {&u, &r1}, c);
  conv3.record_forward(seq, c, w3.w, &b3.w, z);
  ce.record_forward(seq, z, lt, loss);
  // Backward. r1 feeds both the pool and the concat: the second of its gradients accumulates.
  ce.record_backward(seq, z, lt, dz);
  conv3.record_input_grad(seq, dz, w3.w, dc);
  conv3.record_weight_grad(seq, c, dz, w3.g);
  conv3.record_bias_grad(seq, dz, b3.g);
  concat_b.record(seq, dc, {&du, &dr1});
  up_b.record(seq, du, dr2);
  relu_b.record(seq, r2, dr2, da2);
  conv2.record_input_grad(seq, da2, w2.w, dp1);
  conv2.record_weight_grad(seq, p1, da2, w2.g);
  conv2.record_bias_grad(seq, da2, b2.g);
  pool.record_backward(seq, dp1, dr1, /*accumulate=*/true);
  relu_b.record(seq, r1, dr1, dn1);
  bn1.record_backward(seq, a1, dn1, gamma.w, da1, gamma.g, beta.g);
  conv1.record_weight_grad(seq, xt, da1, w1.g);
  conv1.record_bias_grad(seq, da1, b1.g);
  // Update.
  adam.record(seq);

  const int kSteps = 30;
  std::vector<float> losses;
  auto t0 = std::chrono::steady_clock::now();
  for (int s = 0; s < kSteps; ++s) {
    adam.next_step();
    seq.submit();
    losses.push_back(loss.download()[0]);  // the loss before this step's update
  }
  double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("[train] %zu dispatches per step, %d steps in %.2f s; loss", seq.dispatch_count(), kSteps,
              secs);
  for (int s = 0; s < kSteps; s += 5) std::printf(" %d: %.4f", s + 1, losses[s]);
  std::printf(" %d: %.4f\n", kSteps, losses.back());
  ASSERT_TRUE(std::isfinite(losses.back()));
  EXPECT_LT(losses.back(), 0.5f * losses.front());
  // The running statistics moved from their initial values (BN in training mode updates them every step).
  auto rv = run_var.download();
  EXPECT_NE(rv[0], 1.0f);
}
