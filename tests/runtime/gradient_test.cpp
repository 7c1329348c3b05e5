// Gradient checks of every backward layer against central finite differences of a double-precision
// reference forward (reference_ops.h, grad_check.h) on random inputs of odd sizes. Each test takes the scalar
// L = sum(r * f(x)) for a random upstream gradient r, runs the device backward with dy = r, and compares each
// gradient with dL/d(input) by finite differences. The error is max |device - fd| / max |fd|
// (grad::rel_error) and must stay below kBound = 1e-4: fp32 sums of at most a few hundred terms stay near
// 1e-6, while a wrong index, weight or missing term gives errors of order 1 (GradCheck.DetectsAWrongGradient
// shows the measure catches a single wrong entry).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>

#include "runtime/ops/backward.h"
#include "runtime/ops/batchnorm_train.h"
#include "runtime/ops/conv2d_backward.h"
#include "runtime/ops/elementwise.h"
#include "runtime/ops/tensor_ops.h"
#include "support/grad_check.h"
#include "support/reference_ops.h"
#include "support/test_device.h"

using namespace dpod::vk;
using grad::Vec;

namespace {

constexpr double kBound = 1e-4;

Tensor make(const Shape& s, const std::vector<float>& v) {
  Tensor t(test_device(), s);
  t.upload(v);
  return t;
}
Tensor filled(const Shape& s, float value) {
  return make(s, std::vector<float>(static_cast<size_t>(s.numel()), value));
}
Vec d(const std::vector<float>& v) {
  return ref::to_double(v);
}

struct ConvCase {
  const char* name;
  ref::ConvSpec s;
};

}  // namespace

TEST(GradCheck, DetectsAWrongGradient) {
  Vec want = d(ref::random_floats(50, 1));
  std::vector<float> got(want.begin(), want.end());
  EXPECT_LT(grad::rel_error(got, want), 1e-6);
  got[17] += 0.01f;  // one entry off by 1% of the largest: must fail the bound
  EXPECT_GT(grad::rel_error(got, want), kBound);
}

TEST(GradConv2d, InputWeightAndBiasMatchFiniteDifferences) {
  const ConvCase cases[] = {
      {"2x3x7x9 k3 s1 p1", {2, 3, 7, 9, 4, 3, 3, 1, 1, 1, 1, 1, 1}},
      {"1x5x11x13 k3 s2 pads 1,0,2,1 d2", {1, 5, 11, 13, 6, 3, 3, 2, 2, 1, 0, 2, 1, 2, 2}},
      {"2x4x7x9 k5x3 s2x1 pads 2,1,2,1 g2", {2, 4, 7, 9, 6, 5, 3, 2, 1, 2, 1, 2, 1, 1, 1, 2}},
      {"2x3x7x9 k1 s1", {2, 3, 7, 9, 5, 1, 1}},
      // Full and partial blocks of the strided input gradient (4 channels x 4 pixels of one phase).
      {"1x9x9x11 k3 s2 p1", {1, 9, 9, 11, 5, 3, 3, 2, 2, 1, 1, 1, 1}},
      {"2x6x10x14 k3 s3 pads 1,2,0,1", {2, 6, 10, 14, 4, 3, 3, 3, 3, 1, 2, 0, 1}},
      // Depthwise (groups = channels: shaders/depthwise_conv.comp, depthwise_grad_input.comp): MobileNet's
      // stride 1 and stride 2 with TensorFlow's asymmetric SAME pads, and a dilated one.
      {"2x5x9x11 depthwise k3 s1 p1", {2, 5, 9, 11, 5, 3, 3, 1, 1, 1, 1, 1, 1, 1, 1, 5}},
      {"2x6x9x11 depthwise k3 s2 pads 0,0,1,1", {2, 6, 9, 11, 6, 3, 3, 2, 2, 0, 0, 1, 1, 1, 1, 6}},
      {"1x3x10x7 depthwise k3 s2 p2 d2", {1, 3, 10, 7, 3, 3, 3, 2, 2, 2, 2, 2, 2, 2, 2, 3}},
      // Rows wide enough for the in-bounds segment paths of the depthwise forward and weight-gradient
      // shaders.
      {"2x3x5x37 depthwise k3 s1 p1", {2, 3, 5, 37, 3, 3, 3, 1, 1, 1, 1, 1, 1, 1, 1, 3}},
      {"1x4x6x41 depthwise k3 s2 pads 0,0,1,1", {1, 4, 6, 41, 4, 3, 3, 2, 2, 0, 0, 1, 1, 1, 1, 4}},
      // 256 blocks of 4 output pixels per channel: the weight gradient's 64-lane workgroups (the cases above
      // take the 16-lane ones of small maps).
      {"1x2x64x16 depthwise k3 s1 p1", {1, 2, 64, 16, 2, 3, 3, 1, 1, 1, 1, 1, 1, 1, 1, 2}},
  };
  uint32_t seed = 10;
  for (const auto& c : cases) {
    const ref::ConvSpec& s = c.s;
    ops::Conv2dParams p;
    p.in_channels = s.C, p.out_channels = s.K, p.kernel_h = s.kh, p.kernel_w = s.kw;
    p.stride_h = s.sh, p.stride_w = s.sw, p.pad_top = s.pt, p.pad_left = s.pl, p.pad_bottom = s.pb,
    p.pad_right = s.pr, p.dilation_h = s.dh, p.dilation_w = s.dw, p.groups = s.groups;
    ops::Conv2dTrain conv(test_device(), p);
    const Shape xs{s.N, s.C, s.H, s.W}, ys{s.N, s.K, s.OH(), s.OW()};
    ASSERT_EQ(conv.output_shape(xs), ys) << c.name;
    auto x = ref::random_floats(xs.numel(), seed++),
         w = ref::random_floats(conv.weight_shape().numel(), seed++), b = ref::random_floats(s.K, seed++),
         r = ref::random_floats(ys.numel(), seed++);
    Tensor xt = make(xs, x), wt = make(conv.weight_shape(), w), bt = make(Shape{s.K}, b), rt = make(ys, r);
    Tensor yt(test_device(), ys), dx(test_device(), xs), dw(test_device(), conv.weight_shape()),
        db(test_device(), Shape{s.K});
    Sequence seq(test_device());
    conv.record_forward(seq, xt, wt, &bt, yt);
    conv.record_input_grad(seq, rt, wt, dx);
    conv.record_weight_grad(seq, xt, rt, dw);
    conv.record_bias_grad(seq, rt, db);
    seq.submit();
    const Vec X = d(x), Wd = d(w), B = d(b), R = d(r);
    EXPECT_LT(ref::bound_ratio(yt.download(), ref::conv2d(s, X, Wd, B, false), 1e-5, 1e-5), 1.0) << c.name;
    Vec gx = grad::numeric([&](const Vec& v) { return grad::dot(R, ref::conv2d(s, v, Wd, B, false)); }, X);
    Vec gw = grad::numeric([&](const Vec& v) { return grad::dot(R, ref::conv2d(s, X, v, B, false)); }, Wd);
    Vec gb = grad::numeric([&](const Vec& v) { return grad::dot(R, ref::conv2d(s, X, Wd, v, false)); }, B);
    double ex = grad::rel_error(dx.download(), gx), ew = grad::rel_error(dw.download(), gw),
           eb = grad::rel_error(db.download(), gb);
    std::printf("[grad] conv2d %-34s dx %.2e  dw %.2e  db %.2e\n", c.name, ex, ew, eb);
    EXPECT_LT(ex, kBound) << c.name;
    EXPECT_LT(ew, kBound) << c.name;
    EXPECT_LT(eb, kBound) << c.name;
  }
}

// Stride 1 and stride 2 (the zero-inserted path: its spread dy and its scratch are reused by the second
// and third call of one sequence).
TEST(GradConv2d, AccumulateAddsToTheExistingGradient) {
  for (int stride : {1, 2}) {
    ops::Conv2dParams p;
    p.in_channels = 3, p.out_channels = 4, p.pad_top = p.pad_left = p.pad_bottom = p.pad_right = 1;
    p.stride_h = p.stride_w = stride;
    ops::Conv2dTrain conv(test_device(), p);
    const Shape xs{2, 3, 7, 9}, ys = conv.output_shape(xs);
    Tensor xt = make(xs, ref::random_floats(xs.numel(), 3)),
           wt = make(conv.weight_shape(), ref::random_floats(108, 4));
    Tensor rt = make(ys, ref::random_floats(ys.numel(), 5));
    Tensor once(test_device(), xs), twice = filled(xs, 0.0f), dw = filled(conv.weight_shape(), 0.0f),
                                    dw_once(test_device(), conv.weight_shape());
    Sequence seq(test_device());
    conv.record_input_grad(seq, rt, wt, once);
    conv.record_input_grad(seq, rt, wt, twice, true);
    conv.record_input_grad(seq, rt, wt, twice, true);
    conv.record_weight_grad(seq, xt, rt, dw_once);
    conv.record_weight_grad(seq, xt, rt, dw, true);
    conv.record_weight_grad(seq, xt, rt, dw, true);
    seq.submit();
    auto a = once.download(), b = twice.download(), c = dw_once.download(), e = dw.download();
    for (size_t i = 0; i < a.size(); ++i) ASSERT_NEAR(b[i], 2 * a[i], 1e-5 * (1 + std::abs(a[i]))) << stride;
    for (size_t i = 0; i < c.size(); ++i) ASSERT_NEAR(e[i], 2 * c[i], 1e-5 * (1 + std::abs(c[i]))) << stride;
  }
}

// The bias gradient's per-channel sum (ops::record_channel_sum, channel_sum.comp) against a double-precision
// sum, with and without accumulate and alpha, from one pixel per plane (a fully connected layer's) to a U/V
// head's 8192 gathered pixels, and planes shorter and longer than the workgroup.
// Batches of two sizes in turn (stride 2 and accumulating, so both scratch slots, spread dy and the
// gradient to add, are used): each slot keeps one tensor per shape rather than one more per switch, and
// each shape's gradient is what it was the first time.
TEST(GradConv2d, AlternatingShapesReuseTheirScratch) {
  ops::Conv2dParams p;
  p.in_channels = 3, p.out_channels = 4, p.pad_top = p.pad_left = p.pad_bottom = p.pad_right = 1;
  p.stride_h = p.stride_w = 2;
  ops::Conv2dTrain conv(test_device(), p);
  const Tensor wt = make(conv.weight_shape(), ref::random_floats(108, 4));
  std::vector<float> first[2];
  for (int round = 0; round < 8; ++round) {
    const Shape xs{2 + round % 2, 3, 7, 9}, ys = conv.output_shape(xs);
    const Tensor rt = make(ys, ref::random_floats(ys.numel(), 5));
    Tensor dx = filled(xs, 0.0f);
    Sequence seq(test_device());
    conv.record_input_grad(seq, rt, wt, dx, true);
    seq.submit();
    const std::vector<float> got = dx.download();
    if (round < 2)
      first[round] = got;
    else
      EXPECT_EQ(got, first[round % 2]) << "round " << round;
  }
  // 2 slots x 2 shapes on the fast path; the plain one (DPOD_TRAIN_PLAIN=1) needs no scratch.
  EXPECT_LE(conv.scratch_tensors(), 4u);
}

TEST(ChannelSum, MatchesADoubleSum) {
  struct Case {
    Shape s;
    bool accumulate;
    float alpha;
  };
  const Case cases[] = {{{3, 5, 7, 9}, false, 1.0f},      {{2, 7, 4, 5}, false, 1.0f},
                        {{1, 256, 1, 8192}, false, 1.0f}, {{3, 6, 1, 1}, true, 0.5f},
                        {{2, 3, 12, 12}, true, -2.0f},    {{1, 9, 1, 8190}, true, 1.0f},
                        {{5, 4, 3, 4}, false, 0.25f}};
  uint32_t seed = 40;
  for (const Case& c : cases) {
    const int64_t N = c.s.n(), C = c.s.c(), HW = c.s.h() * c.s.w();
    const auto x = ref::random_floats(c.s.numel(), seed++), old = ref::random_floats(C, seed++);
    Tensor xt = make(c.s, x), out = make(Shape{C}, old);
    Sequence seq(test_device());
    ops::record_channel_sum(seq, xt, out, c.accumulate, c.alpha);
    seq.submit();
    const auto got = out.download();
    for (int64_t k = 0; k < C; ++k) {
      double sum = 0, mag = 0;
      for (int64_t n = 0; n < N; ++n)
        for (int64_t i = 0; i < HW; ++i) {
          sum += x[size_t((n * C + k) * HW + i)];
          mag += std::abs(x[size_t((n * C + k) * HW + i)]);
        }
      const double want = (c.accumulate ? old[size_t(k)] : 0.0) + c.alpha * sum;
      ASSERT_NEAR(got[size_t(k)], want, 1e-5 * (1 + std::abs(c.alpha) * mag))
          << c.s.str() << " channel " << k;
    }
  }
}

// Planes of 63 floats run batchnorm.comp / bn_grad_input.comp one float per invocation, planes of 24 and
// 40 four at a time (VEC4), the last with accumulate: dx added to what is there.
TEST(GradBatchNorm, TrainingForwardRunningStatsAndBackward) {
  struct Case {
    int N, H, W;
    bool accumulate;
  };
  for (const Case& k : {Case{2, 7, 9, false}, Case{2, 4, 6, false}, Case{3, 5, 8, true}}) {
    const int N = k.N, C = 3, H = k.H, W = k.W, HW = H * W;
    const float eps = 1e-5f, momentum = 0.1f;
    const Shape xs{N, C, H, W};
    const std::string name = xs.str() + (k.accumulate ? " accumulate" : "");
    auto x = ref::random_floats(xs.numel(), 20, -2.0f, 3.0f), gamma = ref::random_floats(C, 21, 0.5f, 1.5f),
         beta = ref::random_floats(C, 22), r = ref::random_floats(xs.numel(), 23),
         dx0 = ref::random_floats(xs.numel(), 24);
    std::vector<float> rm0 = {0.1f, -0.2f, 0.3f}, rv0 = {1.0f, 0.5f, 2.0f};
    Tensor xt = make(xs, x), gt = make(Shape{C}, gamma), bt = make(Shape{C}, beta), rt = make(xs, r);
    Tensor rm = make(Shape{C}, rm0), rv = make(Shape{C}, rv0), dx = make(xs, dx0);
    const auto dg0 = ref::random_floats(C, 25), db0 = ref::random_floats(C, 26);
    Tensor yt(test_device(), xs), dg = make(Shape{C}, dg0), dbt = make(Shape{C}, db0);
    ops::BatchNormTrain bn(test_device(), C, eps, momentum);
    Sequence seq(test_device());
    bn.record_forward(seq, xt, gt, bt, rm, rv, yt);
    bn.record_backward(seq, xt, rt, gt, dx, dg, dbt, k.accumulate);
    seq.submit();
    const Vec X = d(x), G = d(gamma), B = d(beta), R = d(r);
    Vec mean(C), var(C);
    Vec y = grad::batchnorm_train(N, C, HW, X, G, B, eps, &mean, &var);
    EXPECT_LT(ref::bound_ratio(yt.download(), y, 1e-4, 1e-5), 1.0) << name;
    // Running statistics as PyTorch: (1 - momentum) * old + momentum * batch, unbiased variance.
    Vec want_rm(C), want_rv(C);
    for (int c = 0; c < C; ++c) {
      want_rm[c] = (1 - momentum) * rm0[c] + momentum * mean[c];
      want_rv[c] = (1 - momentum) * rv0[c] + momentum * var[c] * (N * HW) / (N * HW - 1.0);
    }
    EXPECT_LT(ref::bound_ratio(rm.download(), want_rm, 1e-5, 1e-6), 1.0) << name;
    EXPECT_LT(ref::bound_ratio(rv.download(), want_rv, 1e-5, 1e-6), 1.0) << name;
    Vec gx = grad::numeric(
        [&](const Vec& v) { return grad::dot(R, grad::batchnorm_train(N, C, HW, v, G, B, eps)); }, X);
    Vec gg = grad::numeric(
        [&](const Vec& v) { return grad::dot(R, grad::batchnorm_train(N, C, HW, X, v, B, eps)); }, G);
    Vec gb = grad::numeric(
        [&](const Vec& v) { return grad::dot(R, grad::batchnorm_train(N, C, HW, X, G, v, eps)); }, B);
    if (k.accumulate) {
      for (size_t i = 0; i < gx.size(); ++i) gx[i] += dx0[i];
      for (int c = 0; c < C; ++c) gg[c] += dg0[c], gb[c] += db0[c];
    }
    double ex = grad::rel_error(dx.download(), gx), eg = grad::rel_error(dg.download(), gg),
           eb = grad::rel_error(dbt.download(), gb);
    std::printf("[grad] batchnorm (training) %-22s dx %.2e  dgamma %.2e  dbeta %.2e\n", name.c_str(), ex, eg,
                eb);
    EXPECT_LT(ex, kBound) << name;
    EXPECT_LT(eg, kBound) << name;
    EXPECT_LT(eb, kBound) << name;
  }
}

TEST(GradRelu, MatchesFiniteDifferences) {
  const Shape xs{2, 3, 7, 9};
  auto x = ref::random_floats(xs.numel(), 30), r = ref::random_floats(xs.numel(), 31);
  Tensor xt = make(xs, x), rt = make(xs, r), yt(test_device(), xs), dx(test_device(), xs);
  Sequence seq(test_device());
  ops::Relu(test_device()).record(seq, xt, yt);
  ops::ReluBackward(test_device()).record(seq, yt, rt, dx);
  seq.submit();
  const Vec R = d(r);
  Vec g = grad::numeric(
      [&](const Vec& v) {
        double s = 0;
        for (size_t i = 0; i < v.size(); ++i) s += R[i] * std::max(v[i], 0.0);
        return s;
      },
      d(x));
  double e = grad::rel_error(dx.download(), g);
  std::printf("[grad] relu 2x3x7x9                             dx %.2e\n", e);
  EXPECT_LT(e, kBound);
}

TEST(GradMaxPool, MatchesFiniteDifferences) {
  struct Case {
    const char* name;
    Shape xs;
    ops::MaxPoolParams p;
  };
  const Case cases[] = {
      {"2x3x7x9 k2 s2", {2, 3, 7, 9}, {2, 2, 2, 2}},
      {"1x5x11x13 k3 s2 p1 (overlapping)", {1, 5, 11, 13}, {3, 3, 2, 2, 1, 1, 1, 1}},
      {"2x3x7x9 k3x2 s2 d2x1 ceil", {2, 3, 7, 9}, {3, 2, 2, 2, 0, 0, 0, 0, 2, 1, true}},
  };
  uint32_t seed = 40;
  for (const auto& c : cases) {
    ops::MaxPool2dTrain pool(test_device(), c.p);
    const Shape ys = pool.output_shape(c.xs);
    auto x = ref::random_floats(c.xs.numel(), seed++), r = ref::random_floats(ys.numel(), seed++);
    // dx starts random: the backward must overwrite it; a second backward then adds to it.
    const auto dx0 = ref::random_floats(c.xs.numel(), seed++);
    Tensor xt = make(c.xs, x), rt = make(ys, r), yt(test_device(), ys), dx = make(c.xs, dx0),
           dx2 = make(c.xs, dx0);
    Sequence seq(test_device());
    pool.record_forward(seq, xt, yt);
    pool.record_backward(seq, rt, dx);
    pool.record_backward(seq, rt, dx2, true);
    seq.submit();
    const int NC = static_cast<int>(c.xs.n() * c.xs.c()), H = static_cast<int>(c.xs.h()),
              W = static_cast<int>(c.xs.w());
    grad::Pool gp{c.p.kernel_h,
                  c.p.kernel_w,
                  c.p.stride_h,
                  c.p.stride_w,
                  c.p.pad_top,
                  c.p.pad_left,
                  c.p.dilation_h,
                  c.p.dilation_w,
                  static_cast<int>(ys.h()),
                  static_cast<int>(ys.w())};
    const Vec R = d(r);
    EXPECT_LT(ref::bound_ratio(yt.download(), grad::maxpool(NC, H, W, gp, d(x)), 0, 1e-7), 1.0) << c.name;
    Vec g = grad::numeric([&](const Vec& v) { return grad::dot(R, grad::maxpool(NC, H, W, gp, v)); }, d(x));
    double e = grad::rel_error(dx.download(), g);
    Vec g2 = g;
    for (size_t i = 0; i < g2.size(); ++i) g2[i] += dx0[i];
    double e2 = grad::rel_error(dx2.download(), g2);
    std::printf("[grad] maxpool %-33s dx %.2e  accumulated %.2e\n", c.name, e, e2);
    EXPECT_LT(e, kBound) << c.name;
    EXPECT_LT(e2, kBound) << c.name;
  }
}

TEST(GradResizeBilinear, MatchesFiniteDifferences) {
  struct Case {
    const char* name;
    Shape xs;
    float sh, sw;
  };
  const Case cases[] = {
      {"2x3x7x9 x2", {2, 3, 7, 9}, 2.0f, 2.0f},
      {"1x5x11x13 x2", {1, 5, 11, 13}, 2.0f, 2.0f},
      {"1x2x1x6 x2 (one row)", {1, 2, 1, 6}, 2.0f, 2.0f},
      {"1x1x2x1 x2 (one column)", {1, 1, 2, 1}, 2.0f, 2.0f},
      {"1x2x5x7 x3 by x1.5", {1, 2, 5, 7}, 3.0f, 1.5f},
  };
  uint32_t seed = 50;
  for (const auto& c : cases) {
    ops::ResizeBilinear fwd(test_device(), c.sh, c.sw);
    const Shape ys = fwd.output_shape(c.xs);
    auto x = ref::random_floats(c.xs.numel(), seed++), r = ref::random_floats(ys.numel(), seed++);
    Tensor rt = make(ys, r), dx(test_device(), c.xs);
    Sequence seq(test_device());
    ops::ResizeBilinearBackward(test_device(), c.sh, c.sw).record(seq, rt, dx);
    seq.submit();
    const int NC = static_cast<int>(c.xs.n() * c.xs.c());
    const int H = static_cast<int>(c.xs.h()), W = static_cast<int>(c.xs.w());
    const int OH = static_cast<int>(ys.h()), OW = static_cast<int>(ys.w());
    const Vec R = d(r);
    Vec g = grad::numeric(
        [&](const Vec& v) { return grad::dot(R, ref::resize_bilinear(NC, H, W, OH, OW, c.sh, c.sw, v)); },
        d(x));
    double e = grad::rel_error(dx.download(), g);
    std::printf("[grad] resize_bilinear %-25s dx %.2e\n", c.name, e);
    EXPECT_LT(e, kBound) << c.name;
  }
}

TEST(GradConcat, SplitsTheGradient) {
  const int N = 2, H = 7, W = 9;
  const int ch[3] = {2, 3, 1};
  const Shape ys{N, 6, H, W};
  auto r = ref::random_floats(ys.numel(), 60);
  Tensor rt = make(ys, r);
  std::vector<Tensor> dxs;
  for (int c : ch) dxs.emplace_back(test_device(), Shape{N, c, H, W});
  Sequence seq(test_device());
  ops::ConcatBackward(test_device(), 1).record(seq, rt, {&dxs[0], &dxs[1], &dxs[2]});
  seq.submit();
  // The concatenation is linear and each input's cells map to one output cell: dL/dx_k is r at that cell.
  int offset = 0;
  double worst = 0;
  for (int k = 0; k < 3; ++k) {
    Vec want(static_cast<size_t>(N) * ch[k] * H * W);
    for (int n = 0; n < N; ++n)
      for (int c = 0; c < ch[k]; ++c)
        for (int p = 0; p < H * W; ++p)
          want[(static_cast<size_t>(n) * ch[k] + c) * H * W + p] =
              r[(static_cast<size_t>(n) * 6 + offset + c) * H * W + p];
    worst = std::max(worst, grad::rel_error(dxs[k].download(), want));
    offset += ch[k];
  }
  std::printf("[grad] concat 2x{2,3,1}x7x9 axis 1              dx %.2e\n", worst);
  EXPECT_EQ(worst, 0.0);
}

TEST(GradAdd, BroadcastInputsSumOverTheBroadcastAxes) {
  const Shape as{2, 3, 7, 9};
  const Shape bshapes[] = {{2, 3, 7, 9}, {1, 3, 1, 1}, {3, 1, 1}, {1, 1, 7, 9}, {2, 1, 7, 1}};
  uint32_t seed = 70;
  for (const Shape& bs : bshapes) {
    auto a = ref::random_floats(as.numel(), seed++), b = ref::random_floats(bs.numel(), seed++);
    auto r = ref::random_floats(as.numel(), seed++);
    Tensor rt = make(as, r), da(test_device(), as), db(test_device(), bs);
    Sequence seq(test_device());
    ops::AddBackward(test_device()).record(seq, rt, &da, &db);
    seq.submit();
    // Reference forward: b indexed through its broadcast strides (aligned to the right).
    std::vector<int64_t> bd(4, 1);
    for (size_t i = 0; i < bs.rank(); ++i) bd[4 - bs.rank() + i] = bs.dims[i];
    auto fwd = [&](const Vec& A, const Vec& B) {
      Vec y(A.size());
      for (int64_t n = 0; n < 2; ++n)
        for (int64_t c = 0; c < 3; ++c)
          for (int64_t h = 0; h < 7; ++h)
            for (int64_t w = 0; w < 9; ++w) {
              int64_t bi =
                  (((bd[0] == 1 ? 0 : n) * bd[1] + (bd[1] == 1 ? 0 : c)) * bd[2] + (bd[2] == 1 ? 0 : h)) *
                      bd[3] +
                  (bd[3] == 1 ? 0 : w);
              int64_t i = ((n * 3 + c) * 7 + h) * 9 + w;
              y[i] = A[i] + B[bi];
            }
      return y;
    };
    const Vec A = d(a), B = d(b), R = d(r);
    Vec ga = grad::numeric([&](const Vec& v) { return grad::dot(R, fwd(v, B)); }, A);
    Vec gb = grad::numeric([&](const Vec& v) { return grad::dot(R, fwd(A, v)); }, B);
    double ea = grad::rel_error(da.download(), ga), eb = grad::rel_error(db.download(), gb);
    std::printf("[grad] add 2x3x7x9 + %-27s da %.2e  db %.2e\n", bs.str().c_str(), ea, eb);
    EXPECT_LT(ea, kBound) << bs.str();
    EXPECT_LT(eb, kBound) << bs.str();
  }
}

TEST(GradGlobalAvgPool, MatchesFiniteDifferences) {
  const Shape xs{2, 5, 7, 9}, ys{2, 5, 1, 1};
  auto x = ref::random_floats(xs.numel(), 80), r = ref::random_floats(ys.numel(), 81);
  Tensor rt = make(ys, r), dx = filled(xs, 0.5f);
  Sequence seq(test_device());
  ops::GlobalAvgPoolBackward(test_device()).record(seq, rt, dx, /*accumulate=*/true);
  seq.submit();
  const Vec R = d(r);
  Vec g = grad::numeric(
      [&](const Vec& v) {
        double s = 0;
        for (int nc = 0; nc < 10; ++nc) {
          double m = 0;
          for (int p = 0; p < 63; ++p) m += v[static_cast<size_t>(nc) * 63 + p];
          s += R[nc] * m / 63;
        }
        return s;
      },
      d(x));
  for (double& v : g) v += 0.5;  // accumulated onto 0.5
  double e = grad::rel_error(dx.download(), g);
  std::printf("[grad] global_avgpool 2x5x7x9 (accumulate)      dx %.2e\n", e);
  EXPECT_LT(e, kBound);
}

TEST(GradFullyConnected, InputWeightAndBiasMatchFiniteDifferences) {
  const int N = 3, IN = 13, OUT = 7;
  for (bool spatial : {false, true}) {
    const Shape xs = spatial ? Shape{N, IN, 1, 1} : Shape{N, IN};
    auto x = ref::random_floats(N * IN, 90), w = ref::random_floats(OUT * IN, 91),
         b = ref::random_floats(OUT, 92), r = ref::random_floats(N * OUT, 93);
    Tensor xt = make(xs, x), wt = make(Shape{OUT, IN}, w), bt = make(Shape{OUT}, b),
           rt = make(Shape{N, OUT}, r);
    Tensor yt(test_device(), Shape{N, OUT}), dx(test_device(), xs), dw = filled(Shape{OUT, IN}, 0.25f),
                                                                    db(test_device(), Shape{OUT});
    ops::FullyConnectedTrain fc(test_device(), IN, OUT);
    Sequence seq(test_device());
    fc.record_forward(seq, xt, wt, &bt, yt);
    fc.record_backward(seq, xt, rt, wt, &dx, nullptr, &db);
    fc.record_backward(seq, xt, rt, wt, nullptr, &dw, nullptr, /*accumulate=*/true);  // onto 0.25
    seq.submit();
    auto fwd = [&](const Vec& X, const Vec& Wd, const Vec& B) {
      return ref::gemm(N, OUT, IN, X, false, Wd, true, &B, 1, OUT, 1.0, 1.0);
    };
    const Vec X = d(x), Wd = d(w), B = d(b), R = d(r);
    EXPECT_LT(ref::bound_ratio(yt.download(), fwd(X, Wd, B), 1e-5, 1e-5), 1.0);
    Vec gx = grad::numeric([&](const Vec& v) { return grad::dot(R, fwd(v, Wd, B)); }, X);
    Vec gw = grad::numeric([&](const Vec& v) { return grad::dot(R, fwd(X, v, B)); }, Wd);
    Vec gb = grad::numeric([&](const Vec& v) { return grad::dot(R, fwd(X, Wd, v)); }, B);
    for (double& v : gw) v += 0.25;
    double ex = grad::rel_error(dx.download(), gx), ew = grad::rel_error(dw.download(), gw),
           eb = grad::rel_error(db.download(), gb);
    std::printf("[grad] fully_connected 3x13 -> 7 %-17s dx %.2e  dw %.2e  db %.2e\n",
                spatial ? "(Nx13x1x1)" : "", ex, ew, eb);
    EXPECT_LT(ex, kBound);
    EXPECT_LT(ew, kBound);
    EXPECT_LT(eb, kBound);
  }
}
