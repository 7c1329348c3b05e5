// Every forward layer against the double-precision CPU reference (reference_ops.h) on random inputs with odd
// sizes. Bounds: |gpu - ref| <= atol + rtol * |ref| with rtol = 1e-4 and atol = 1e-4 for accumulating layers
// (convolution, GEMM; fp32 sums of up to ~1000 terms of magnitude <= 1), 1e-6 for exact layers.
#include <gtest/gtest.h>

#include "runtime/ops/backward.h"
#include "runtime/ops/conv2d.h"
#include "runtime/ops/elementwise.h"
#include "runtime/ops/gemm.h"
#include "runtime/ops/pooling.h"
#include "runtime/ops/tensor_ops.h"
#include "support/reference_ops.h"
#include "support/test_device.h"

using namespace dpod::vk;

namespace {

Tensor make(Device& d, Shape s, const std::vector<float>& v) {
  Tensor t(d, std::move(s));
  t.upload(v);
  return t;
}

struct ConvCase {
  ref::ConvSpec s;
  bool bias, relu;
};

// gtest prints parameters; without this it dumps the struct's bytes.
void PrintTo(const ConvCase& c, std::ostream* os) {
  const auto& s = c.s;
  *os << s.N << "x" << s.C << "x" << s.H << "x" << s.W << " -> " << s.K << ", kernel " << s.kh << "x" << s.kw
      << ", stride " << s.sh << "x" << s.sw << ", dilation " << s.dh << "x" << s.dw << ", groups " << s.groups
      << (c.bias ? ", bias" : "") << (c.relu ? ", relu" : "");
}

class ConvTest : public ::testing::TestWithParam<ConvCase> {};

TEST_P(ConvTest, MatchesDoubleReference) {
  Device& dev = test_device();
  const auto& c = GetParam();
  const auto& s = c.s;
  auto x = ref::random_floats(static_cast<size_t>(s.N) * s.C * s.H * s.W, 1);
  auto w = ref::random_floats(static_cast<size_t>(s.K) * (s.C / s.groups) * s.kh * s.kw, 2);
  auto b = c.bias ? ref::random_floats(s.K, 3) : std::vector<float>{};
  ops::Conv2dParams p{s.C, s.K, s.kh, s.kw, s.sh, s.sw, s.pt, s.pl, s.pb, s.pr, s.dh, s.dw, s.groups, c.relu};
  ops::Conv2d conv(dev, p, w, b);
  Tensor xt = make(dev, {s.N, s.C, s.H, s.W}, x);
  Shape os = conv.output_shape(xt.shape());
  ASSERT_EQ(os, (Shape{s.N, s.K, s.OH(), s.OW()}));
  Tensor yt(dev, os);
  Sequence seq(dev);
  conv.record(seq, xt, yt);
  seq.submit();
  auto want = ref::conv2d(s, ref::to_double(x), ref::to_double(w), ref::to_double(b), c.relu);
  EXPECT_LE(ref::bound_ratio(yt.download(), want, 1e-4, 1e-4), 1.0);
}

INSTANTIATE_TEST_SUITE_P(
    OddSizes, ConvTest,
    ::testing::Values(
        ConvCase{{1, 3, 13, 17, 5, 3, 3, 1, 1, 1, 1, 1, 1}, true, false},
        ConvCase{{2, 37, 31, 29, 19, 3, 3, 2, 2, 1, 1, 1, 1, 2, 2}, true, true},
        ConvCase{{1, 7, 9, 11, 33, 1, 1}, false, false},
        ConvCase{{2, 3, 23, 21, 13, 7, 7, 2, 2, 3, 3, 3, 3}, true, true},
        ConvCase{{1, 12, 15, 13, 12, 3, 3, 1, 1, 1, 1, 1, 1, 1, 1, 12}, true, false},  // depthwise
        // Depthwise rows wide enough for depthwise_conv.comp's in-bounds segment path, with
        // stride 2 and MobileNet's asymmetric pads, and dilation 2 with a stride along x only.
        ConvCase{{2, 5, 9, 43, 5, 3, 3, 1, 1, 1, 1, 1, 1, 1, 1, 5}, true, true},
        ConvCase{{1, 7, 17, 45, 7, 3, 3, 2, 2, 0, 0, 1, 1, 1, 1, 7}, false, false},
        ConvCase{{1, 4, 12, 40, 4, 3, 3, 1, 2, 2, 2, 2, 2, 2, 2, 4}, true, false},
        ConvCase{{1, 6, 11, 10, 9, 3, 2, 1, 2, 0, 1, 2, 0, 1, 1, 3}, false, false},  // groups, asym
        ConvCase{{3, 64, 9, 7, 67, 3, 3, 1, 1, 1, 1, 1, 1}, true, false},
        // 1x1 with W % 4 == 0: the vector-load path of conv2d_sg; 40 = one full + one partial block
        ConvCase{{2, 9, 6, 12, 40, 1, 1}, true, true}, ConvCase{{1, 16, 5, 20, 32, 1, 1}, false, false}),
    [](const ::testing::TestParamInfo<ConvCase>& info) {
      const auto& s = info.param.s;
      return "n" + std::to_string(s.N) + "c" + std::to_string(s.C) + "h" + std::to_string(s.H) + "w" +
             std::to_string(s.W) + "k" + std::to_string(s.K) + "_" + std::to_string(s.kh) + "x" +
             std::to_string(s.kw) + "s" + std::to_string(s.sh) + "d" + std::to_string(s.dh) + "g" +
             std::to_string(s.groups);
    });

TEST(Layers, MaxPoolMatchesReference) {
  Device& dev = test_device();
  const int N = 2, C = 5, H = 13, W = 17;
  auto x = ref::random_floats(N * C * H * W, 4);
  ops::MaxPool2d mp(dev, ops::MaxPoolParams{3, 3, 2, 2, 1, 1, 1, 1});
  Tensor xt = make(dev, {N, C, H, W}, x);
  Shape os = mp.output_shape(xt.shape());
  ASSERT_EQ(os, (Shape{N, C, 7, 9}));
  Tensor yt(dev, os);
  Sequence seq(dev);
  mp.record(seq, xt, yt);
  seq.submit();
  EXPECT_LE(
      ref::bound_ratio(yt.download(), ref::maxpool(N, C, H, W, 3, 2, 1, 7, 9, ref::to_double(x)), 0, 1e-7),
      1.0);
}

TEST(Layers, BilinearUpsampleByTwoMatchesReference) {
  Device& dev = test_device();
  const int N = 2, C = 3, H = 13, W = 17;
  auto x = ref::random_floats(N * C * H * W, 5);
  ops::ResizeBilinear up(dev, 2.0f, 2.0f);
  Tensor xt = make(dev, {N, C, H, W}, x);
  Tensor yt(dev, up.output_shape(xt.shape()));
  ASSERT_EQ(yt.shape(), (Shape{N, C, 26, 34}));
  Sequence seq(dev);
  up.record(seq, xt, yt);
  seq.submit();
  auto want = ref::resize_bilinear(N * C, H, W, 26, 34, 2.0, 2.0, ref::to_double(x));
  EXPECT_LE(ref::bound_ratio(yt.download(), want, 1e-6, 1e-6), 1.0);
}

TEST(Layers, ConcatAddReluAvgPoolMatchReference) {
  Device& dev = test_device();
  const int N = 2, H = 7, W = 9, C1 = 3, C2 = 5;
  auto a = ref::random_floats(N * C1 * H * W, 6), b = ref::random_floats(N * C2 * H * W, 7);
  Tensor at = make(dev, {N, C1, H, W}, a), bt = make(dev, {N, C2, H, W}, b);
  ops::Concat cat(dev, 1);
  Tensor ct(dev, cat.output_shape({at.shape(), bt.shape()}));
  ASSERT_EQ(ct.shape(), (Shape{N, C1 + C2, H, W}));
  auto r = ref::random_floats(N * (C1 + C2) * H * W, 8);
  Tensor rt = make(dev, ct.shape(), r), st(dev, ct.shape()), gt(dev, {N, C1 + C2, 1, 1});
  auto bias = ref::random_floats(W, 9);
  Tensor bias_t = make(dev, {W}, bias), bt2(dev, ct.shape());
  Sequence seq(dev);
  cat.record(seq, {&at, &bt}, ct);
  ops::Add(dev, true).record(seq, ct, rt, st);  // residual + ReLU
  ops::Add(dev).record(seq, st, bias_t, bt2);   // broadcast over the last axis
  ops::GlobalAvgPool(dev).record(seq, bt2, gt);
  seq.submit();
  ref::Vec cat_ref, sum_ref, bc_ref, gap_ref;
  for (int n = 0; n < N; ++n) {
    for (int i = 0; i < C1 * H * W; ++i) cat_ref.push_back(a[n * C1 * H * W + i]);
    for (int i = 0; i < C2 * H * W; ++i) cat_ref.push_back(b[n * C2 * H * W + i]);
  }
  for (size_t i = 0; i < cat_ref.size(); ++i) sum_ref.push_back(std::max(cat_ref[i] + r[i], 0.0));
  for (size_t i = 0; i < sum_ref.size(); ++i) bc_ref.push_back(sum_ref[i] + bias[i % W]);
  for (int nc = 0; nc < N * (C1 + C2); ++nc) {
    double s = 0;
    for (int i = 0; i < H * W; ++i) s += bc_ref[nc * H * W + i];
    gap_ref.push_back(s / (H * W));
  }
  EXPECT_LE(ref::bound_ratio(ct.download(), cat_ref, 0, 1e-7), 1.0);
  EXPECT_LE(ref::bound_ratio(st.download(), sum_ref, 1e-6, 1e-6), 1.0);
  EXPECT_LE(ref::bound_ratio(bt2.download(), bc_ref, 1e-6, 1e-6), 1.0);
  EXPECT_LE(ref::bound_ratio(gt.download(), gap_ref, 1e-5, 1e-6), 1.0);
}

// The elementwise shaders work on whole vec4s (shaders/vec4_elementwise.glsl): sizes that end part-way
// through a vec4, a single float, and the accumulating gradients, each against the same arithmetic on the
// CPU.
TEST(Layers, ElementwiseOpsOverVec4sMatchTheCpuAtEverySize) {
  Device& dev = test_device();
  for (const int64_t n : {1, 3, 5, 8, 4097}) {
    SCOPED_TRACE(n);
    auto x = ref::random_floats(size_t(n), 40, -8, 8), b = ref::random_floats(size_t(n), 41, -3, 3),
         g = ref::random_floats(size_t(n), 42), acc0 = ref::random_floats(size_t(n), 43);
    Tensor xt = make(dev, {n}, x), bt = make(dev, {n}, b), gt = make(dev, {n}, g);
    Tensor relu(dev, {n}), clip(dev, {n}), sum(dev, {n}), sum_relu(dev, {n});
    Tensor drelu = make(dev, {n}, acc0), dclip = make(dev, {n}, acc0), dacc = make(dev, {n}, acc0);
    Tensor inplace = make(dev, {n}, x);
    Sequence seq(dev);
    ops::Relu(dev).record(seq, xt, relu);
    ops::Relu(dev).record(seq, inplace, inplace);
    ops::Clip(dev, 0.0f, 6.0f).record(seq, xt, clip);
    ops::Add(dev).record(seq, xt, bt, sum);
    ops::Add(dev, true).record(seq, xt, bt, sum_relu);
    ops::ReluBackward(dev).record(seq, relu, gt, drelu, true);
    ops::ClipBackward(dev, 0.0f, 6.0f).record(seq, clip, gt, dclip, true);
    ops::record_accumulate(seq, gt, dacc, true, 0.5f);
    seq.submit();
    std::vector<float> want_relu(n), want_clip(n), want_sum(n), want_sum_relu(n), want_drelu(n),
        want_dclip(n), want_dacc(n);
    for (int64_t i = 0; i < n; ++i) {
      want_relu[i] = std::max(x[i], 0.0f);
      want_clip[i] = std::min(std::max(x[i], 0.0f), 6.0f);
      want_sum[i] = x[i] + b[i];
      want_sum_relu[i] = std::max(x[i] + b[i], 0.0f);
      want_drelu[i] = acc0[i] + (want_relu[i] > 0 ? g[i] : 0.0f);
      want_dclip[i] = acc0[i] + (want_clip[i] > 0 && want_clip[i] < 6 ? g[i] : 0.0f);
      want_dacc[i] = acc0[i] + 0.5f * g[i];
    }
    EXPECT_EQ(relu.download(), want_relu);
    EXPECT_EQ(inplace.download(), want_relu);
    EXPECT_EQ(clip.download(), want_clip);
    EXPECT_EQ(sum.download(), want_sum);
    EXPECT_EQ(sum_relu.download(), want_sum_relu);
    EXPECT_EQ(drelu.download(), want_drelu);
    EXPECT_EQ(dclip.download(), want_dclip);
    EXPECT_EQ(dacc.download(), want_dacc);
  }
}

// Planes of 55 floats (one per invocation) and of 24 (four per invocation, batchnorm.comp's VEC4).
TEST(Layers, BatchNormAndReluMatchReference) {
  for (const int H : {5, 4}) {
    Device& dev = test_device();
    const int N = 2, C = 7, W = H == 5 ? 11 : 6;
    auto x = ref::random_floats(N * C * H * W, 10, -3, 3);
    auto sc = ref::random_floats(C, 11), bi = ref::random_floats(C, 12), mu = ref::random_floats(C, 13);
    auto var = ref::random_floats(C, 14, 0.1f, 2.0f);
    ops::BatchNorm bn(dev, sc, bi, mu, var, 1e-5f);
    Tensor xt = make(dev, {N, C, H, W}, x), yt(dev, xt.shape()), zt(dev, xt.shape());
    Sequence seq(dev);
    bn.record(seq, xt, yt);
    ops::Relu(dev).record(seq, yt, zt);
    seq.submit();
    ref::Vec want, relu;
    for (int i = 0; i < N * C * H * W; ++i) {
      int c = (i / (H * W)) % C;
      double v = (x[i] - mu[c]) / std::sqrt(static_cast<double>(var[c]) + 1e-5) * sc[c] + bi[c];
      want.push_back(v);
      relu.push_back(std::max(v, 0.0));
    }
    EXPECT_LE(ref::bound_ratio(yt.download(), want, 1e-5, 1e-5), 1.0) << H << "x" << W;
    EXPECT_LE(ref::bound_ratio(zt.download(), relu, 1e-5, 1e-5), 1.0) << H << "x" << W;
  }
}

TEST(Layers, GemmAndFullyConnectedMatchReference) {
  Device& dev = test_device();
  const int M = 37, N = 29, K = 41;
  for (bool ta : {false, true})
    for (bool tb : {false, true}) {
      auto a = ref::random_floats(M * K, 15), b = ref::random_floats(K * N, 16),
           c = ref::random_floats(N, 17);
      ops::Gemm g(dev, ops::GemmParams{ta, tb, 0.7f, 1.3f, false});
      Tensor at = make(dev, ta ? Shape{K, M} : Shape{M, K}, a),
             bt = make(dev, tb ? Shape{N, K} : Shape{K, N}, b);
      Tensor ct = make(dev, {N}, c), yt(dev, {M, N});
      Sequence seq(dev);
      g.record(seq, at, bt, &ct, yt);
      seq.submit();
      auto cd = ref::to_double(c);
      auto want = ref::gemm(M, N, K, ref::to_double(a), ta, ref::to_double(b), tb, &cd, 1, N, 0.7, 1.3);
      EXPECT_LE(ref::bound_ratio(yt.download(), want, 1e-4, 1e-4), 1.0)
          << "transA " << ta << " transB " << tb;
    }
  const int B = 3, IN = 53, OUT = 19;
  auto x = ref::random_floats(B * IN, 18), w = ref::random_floats(OUT * IN, 19),
       bias = ref::random_floats(OUT, 20);
  ops::FullyConnected fc(dev, IN, OUT, w, bias);
  Tensor xt = make(dev, {B, IN, 1, 1}, x), yt(dev, {B, OUT});
  Sequence seq(dev);
  fc.record(seq, xt, yt);
  seq.submit();
  auto bd = ref::to_double(bias);
  auto want = ref::gemm(B, OUT, IN, ref::to_double(x), false, ref::to_double(w), true, &bd, 1, OUT, 1.0, 1.0);
  EXPECT_LE(ref::bound_ratio(yt.download(), want, 1e-4, 1e-4), 1.0);
}

TEST(Layers, SoftmaxAndArgmaxOverChannels) {
  Device& dev = test_device();
  const int N = 2, C = 37, H = 5, W = 7;
  auto x = ref::random_floats(N * C * H * W, 21, -20, 20);
  Tensor xt = make(dev, {N, C, H, W}, x), yt(dev, xt.shape());
  ops::Argmax am(dev, 1, false);
  Tensor it(dev, am.output_shape(xt.shape()));
  ASSERT_EQ(it.shape(), (Shape{N, H, W}));
  Sequence seq(dev);
  ops::Softmax(dev, 1).record(seq, xt, yt);
  am.record(seq, xt, it);
  seq.submit();
  EXPECT_LE(
      ref::bound_ratio(yt.download(), ref::softmax_channels(N, C, H * W, ref::to_double(x)), 1e-5, 1e-7),
      1.0);
  auto idx = ops::Argmax::download_indices(it);
  for (int n = 0; n < N; ++n)
    for (int p = 0; p < H * W; ++p) {
      int best = 0;
      for (int c = 1; c < C; ++c)
        if (x[(n * C + c) * H * W + p] > x[(n * C + best) * H * W + p]) best = c;
      ASSERT_EQ(idx[n * H * W + p], best) << "pixel " << p;
    }
}

TEST(Layers, ShapeMismatchesAreRejectedWithTheShapes) {
  Device& dev = test_device();
  ops::Conv2d conv(dev, ops::Conv2dParams{4, 8, 3, 3}, std::vector<float>(8 * 4 * 9, 0.f), {});
  Tensor wrong(dev, {1, 3, 9, 9});
  try {
    conv.output_shape(wrong.shape());
    FAIL() << "a 3-channel input was accepted by a 4-channel convolution";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("1x3x9x9"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ops::Conv2d(dev, ops::Conv2dParams{4, 8, 3, 3}, std::vector<float>(10, 0.f), {}), Error);
  Tensor a(dev, {2, 3}), b(dev, {4});
  EXPECT_THROW(ops::Add::output_shape(a.shape(), b.shape()), Error);
}

}  // namespace
