// Softmax cross-entropy: the gradient against finite differences of a double reference (grad_check.h), the
// U/V label masking, the DPOD mask weights, and ONNX's node tests test_sce_* from Debian's libonnx-testdata
// (SoftmaxCrossEntropyLoss; the _expanded variants are the same cases as graphs of other operators and are
// skipped). One line per case, then "N passed, N failed, N skipped" as the operator conformance test.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>

#include "support/grad_check.h"
#include "support/reference_ops.h"
#include "runtime/ops/loss.h"
#include "support/onnx_data.h"
#include "support/test_device.h"

namespace fs = std::filesystem;
using namespace dpod::vk;
using grad::Vec;

namespace {

Tensor make(const Shape& s, const std::vector<float>& v) {
  Tensor t(test_device(), s);
  t.upload(v);
  return t;
}

std::vector<int> random_labels(size_t n, int classes, uint32_t seed, int ignore, double ignore_share) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> cls(0, classes - 1);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<int> v(n);
  for (auto& l : v) l = u(rng) < ignore_share ? ignore : cls(rng);
  return v;
}

}  // namespace

TEST(LossSoftmaxCrossEntropy, GradientMatchesFiniteDifferences) {
  struct Case {
    const char* name;
    ops::Reduction reduction;
    bool weights, ignore;
    int ref_reduction;
  };
  const Case cases[] = {{"mean, class weights, ignore_index", ops::Reduction::kMean, true, true, 2},
                        {"mean", ops::Reduction::kMean, false, false, 2},
                        {"sum, ignore_index", ops::Reduction::kSum, false, true, 1},
                        {"none (gradient of the sum)", ops::Reduction::kNone, true, false, 0}};
  const int N = 2, C = 5, H = 7, W = 9, P = H * W, kIgnore = -100;
  const float kScale = 0.7f;  // grad_scale: the loss's weight in a sum of losses
  uint32_t seed = 100;
  for (const auto& c : cases) {
    const Shape zs{N, C, H, W};
    auto z = ref::random_floats(zs.numel(), seed++, -3.0f, 3.0f);
    auto labels = random_labels(static_cast<size_t>(N) * P, C, seed++, kIgnore, c.ignore ? 0.3 : 0.0);
    std::vector<float> w =
        c.weights ? std::vector<float>{0.2f, 1.0f, 1.5f, 0.7f, 2.0f} : std::vector<float>{};
    ops::CrossEntropyParams p{c.reduction, c.ignore ? std::optional<int32_t>(kIgnore) : std::nullopt, w};
    ops::SoftmaxCrossEntropy ce(test_device(), C, p);
    Tensor zt = make(zs, z), lt(test_device(), Shape{N, H, W}), dz(test_device(), zs);
    ops::upload_labels(lt, std::vector<int32_t>(labels.begin(), labels.end()));
    Tensor loss(test_device(), ce.loss_shape(zs)), logp(test_device(), zs);
    Sequence seq(test_device());
    ce.record_forward(seq, zt, lt, loss, &logp);
    ce.record_backward(seq, zt, lt, dz, kScale);
    seq.submit();
    const Vec Z = ref::to_double(z), Wd = ref::to_double(w);
    Vec per_pixel(static_cast<size_t>(N) * P);
    double want = grad::cross_entropy(N, C, P, Z, labels, Wd, kIgnore, c.ref_reduction, &per_pixel);
    if (c.reduction == ops::Reduction::kNone) {
      EXPECT_LT(ref::bound_ratio(loss.download(), per_pixel, 1e-5, 1e-6), 1.0) << c.name;
    } else {
      EXPECT_NEAR(loss.download()[0], want, 1e-5 * std::abs(want)) << c.name;
    }
    Vec g = grad::numeric(
        [&](const Vec& v) {
          return kScale * grad::cross_entropy(N, C, P, v, labels, Wd, kIgnore, c.ref_reduction);
        },
        Z);
    double e = grad::rel_error(dz.download(), g);
    std::printf("[grad] softmax cross-entropy 2x5x7x9 %-34s dlogits %.2e\n", c.name, e);
    EXPECT_LT(e, 1e-4) << c.name;
  }
}

// Smoothed targets (the U/V heads' option): a double reference that builds q over all classes from the
// (circular or plain) distance to the label, truncated at ceil(3 sigma) and normalised; loss and gradient
// against it and its finite differences, labels near both ends so that wrapping and renormalising matter.
double smoothed_cross_entropy(int N, int C, int P, const Vec& z, const std::vector<int>& labels, int ignore,
                              double sigma, bool circular) {
  const int R = static_cast<int>(std::ceil(3 * sigma));
  double sl = 0, count = 0;
  for (int n = 0; n < N; ++n)
    for (int p = 0; p < P; ++p) {
      const int y = labels[static_cast<size_t>(n) * P + p];
      if (y == ignore) continue;
      double m = -INFINITY, s = 0;
      for (int c = 0; c < C; ++c) m = std::max(m, z[(static_cast<size_t>(n) * C + c) * P + p]);
      for (int c = 0; c < C; ++c) s += std::exp(z[(static_cast<size_t>(n) * C + c) * P + p] - m);
      std::vector<double> q(C, 0.0);
      double norm = 0;
      for (int c = 0; c < C; ++c) {
        int d = std::abs(c - y);
        if (circular) d = std::min(d, C - d);
        if (d <= R) norm += q[c] = std::exp(-d * d / (2 * sigma * sigma));
      }
      for (int c = 0; c < C; ++c)
        sl += q[c] / norm * (m + std::log(s) - z[(static_cast<size_t>(n) * C + c) * P + p]);
      count += 1;
    }
  return count > 0 ? sl / count : 0.0;
}

TEST(LossSoftmaxCrossEntropy, SmoothedTargetsMatchReference) {
  const int N = 2, C = 37, H = 3, W = 5, P = H * W, kIgnore = -100;
  for (bool circular : {true, false}) {
    const Shape zs{N, C, H, W};
    auto z = ref::random_floats(zs.numel(), circular ? 7 : 8, -2.0f, 2.0f);
    auto labels = random_labels(static_cast<size_t>(N) * P, C, 9, kIgnore, 0.2);
    labels[0] = 0, labels[1] = C - 1, labels[2] = 1, labels[3] = C - 2;  // the ends: wrap or renormalise
    ops::CrossEntropyParams p;
    p.ignore_index = kIgnore;
    p.label_sigma = 2.5f;
    p.circular = circular;
    ops::SoftmaxCrossEntropy ce(test_device(), C, p);
    Tensor zt = make(zs, z), lt(test_device(), Shape{N, H, W}), dz(test_device(), zs),
           loss(test_device(), Shape{1});
    ops::upload_labels(lt, std::vector<int32_t>(labels.begin(), labels.end()));
    Sequence seq(test_device());
    ce.record_forward(seq, zt, lt, loss);
    ce.record_backward(seq, zt, lt, dz, 1.0f);
    seq.submit();
    const Vec Z = ref::to_double(z);
    const double want = smoothed_cross_entropy(N, C, P, Z, labels, kIgnore, 2.5, circular);
    EXPECT_NEAR(loss.download()[0], want, 1e-5 * std::abs(want)) << (circular ? "circular" : "plain");
    Vec g = grad::numeric(
        [&](const Vec& v) { return smoothed_cross_entropy(N, C, P, v, labels, kIgnore, 2.5, circular); }, Z);
    const double e = grad::rel_error(dz.download(), g);
    std::printf("[grad] smoothed cross-entropy 2x37x3x5 %s dlogits %.2e\n",
                circular ? "circular" : "plain   ", e);
    EXPECT_LT(e, 1e-4);
  }
  // sigma = 0 is the one-hot loss exactly.
  const Shape zs{N, C, H, W};
  auto z = ref::random_floats(zs.numel(), 21, -2.0f, 2.0f);
  auto labels = random_labels(static_cast<size_t>(N) * P, C, 22, kIgnore, 0.2);
  ops::CrossEntropyParams p;
  p.ignore_index = kIgnore;
  ops::SoftmaxCrossEntropy ce(test_device(), C, p);
  Tensor zt = make(zs, z), lt(test_device(), Shape{N, H, W}), loss(test_device(), Shape{1});
  ops::upload_labels(lt, std::vector<int32_t>(labels.begin(), labels.end()));
  Sequence seq(test_device());
  ce.record_forward(seq, zt, lt, loss);
  seq.submit();
  const double want = grad::cross_entropy(N, C, P, ref::to_double(z), labels, {}, kIgnore, 2);
  EXPECT_NEAR(loss.download()[0], want, 1e-5 * std::abs(want));
}

TEST(LossSoftmaxCrossEntropy, MaskLabelsAndMaskWeights) {
  // U/V labels count only on object pixels: background pixels become ignore_index and add nothing.
  const int N = 1, C = 256, P = 11;
  const std::vector<int32_t> uv = {5, 17, 255, 0, 128, 9, 200, 33, 1, 77, 250};
  const std::vector<int32_t> mask = {0, 1, 1, 0, 2, 0, 0, 3, 1, 0, 1};
  Tensor ut(test_device(), Shape{N, P}), mt(test_device(), Shape{N, P}), masked(test_device(), Shape{N, P});
  ops::upload_labels(ut, uv);
  ops::upload_labels(mt, mask);
  auto z = ref::random_floats(static_cast<size_t>(N) * C * P, 7, -2.0f, 2.0f);
  Tensor zt = make(Shape{N, C, P}, z), loss(test_device(), Shape{1});
  ops::SoftmaxCrossEntropy ce(test_device(), C, {ops::Reduction::kMean, -1, {}});
  Sequence seq(test_device());
  ops::record_mask_labels(seq, ut, mt, -1, masked);
  ce.record_forward(seq, zt, masked, loss);
  seq.submit();
  auto got = ops::download_labels(masked);
  std::vector<int> want(P);
  for (int i = 0; i < P; ++i) want[i] = mask[i] != 0 ? uv[i] : -1;
  EXPECT_EQ(std::vector<int>(got.begin(), got.end()), want);
  double ref_loss = grad::cross_entropy(N, C, P, ref::to_double(z), want, {}, -1, 2);
  EXPECT_NEAR(loss.download()[0], ref_loss, 1e-5 * ref_loss);
  EXPECT_EQ(ops::mask_class_weights(4, 0.1f), (std::vector<float>{0.1f, 1.0f, 1.0f, 1.0f}));
}

namespace {

const char* kNodeData = "/usr/share/libonnx-testdata/data/node";

struct Outcome {
  int kind;  // 0 passed, 1 failed, 2 skipped
  std::string detail;
};

// Runs one test_sce_* case: a single SoftmaxCrossEntropyLoss node (scores, labels[, weights]) -> loss[,
// log_prob].
Outcome run_sce_case(const fs::path& dir) {
  try {
    const onnx::ModelProto model = onnx_data::read_model((dir / "model.onnx").string());
    if (model.graph().node_size() != 1 || model.graph().node(0).op_type() != "SoftmaxCrossEntropyLoss")
      return {2, "not a single SoftmaxCrossEntropyLoss node"};
    const onnx::NodeProto& node = model.graph().node(0);
    const std::string red = onnx_data::attr_string(node, "reduction", "mean");
    ops::CrossEntropyParams p;
    p.reduction = red == "none"  ? ops::Reduction::kNone
                  : red == "sum" ? ops::Reduction::kSum
                                 : ops::Reduction::kMean;
    if (onnx_data::attr(node, "ignore_index"))
      p.ignore_index = static_cast<int32_t>(onnx_data::attr_int(node, "ignore_index", 0));
    double worst = 0;
    int sets = 0;
    for (auto& e : fs::directory_iterator(dir)) {
      if (!e.is_directory() || e.path().filename().string().rfind("test_data_set_", 0) != 0) continue;
      ++sets;
      auto scores = onnx_data::read_tensor((e.path() / "input_0.pb").string());
      auto labels = onnx_data::read_tensor((e.path() / "input_1.pb").string());
      const bool has_w = node.input_size() > 2 && !node.input(2).empty();
      if (has_w) p.class_weights = onnx_data::read_tensor((e.path() / "input_2.pb").string()).floats;
      if (scores.floats.empty() || labels.ints.empty()) return {2, "unexpected input types"};
      const int C = static_cast<int>(scores.dims[1]);
      ops::SoftmaxCrossEntropy ce(test_device(), C, p);
      Tensor zt = make(Shape(scores.dims), scores.floats), lt(test_device(), Shape(labels.dims));
      ops::upload_labels(lt, std::vector<int32_t>(labels.ints.begin(), labels.ints.end()));
      Tensor loss(test_device(), ce.loss_shape(zt.shape())), logp(test_device(), zt.shape());
      const bool want_logp = node.output_size() > 1;
      Sequence seq(test_device());
      ce.record_forward(seq, zt, lt, loss, want_logp ? &logp : nullptr);
      seq.submit();
      for (int o = 0; o < node.output_size(); ++o) {
        auto expected = onnx_data::read_tensor((e.path() / ("output_" + std::to_string(o) + ".pb")).string());
        auto got = (o == 0 ? loss : logp).download();
        if (static_cast<int64_t>(got.size()) != std::max<int64_t>(expected.numel(), 1))
          return {1, "output " + std::to_string(o) + " size mismatch"};
        for (size_t i = 0; i < got.size(); ++i) {
          double err = std::abs(got[i] - expected.floats[i]) / (1e-4 + 1e-3 * std::abs(expected.floats[i]));
          if (!std::isfinite(got[i])) err = 1e9;
          worst = std::max(worst, err);
        }
      }
    }
    if (sets == 0) return {2, "no test data"};
    char buf[64];
    std::snprintf(buf, sizeof buf, "largest error %.3g of the bound", worst);
    return {worst <= 1.0 ? 0 : 1, buf};
  } catch (const std::exception& e) {
    return {1, e.what()};
  }
}

}  // namespace

TEST(LossOnnxConformance, SoftmaxCrossEntropyNodeTests) {
  if (!fs::exists(kNodeData)) GTEST_SKIP() << "libonnx-testdata is not installed (" << kNodeData << ")";
  std::vector<fs::path> dirs;
  for (auto& e : fs::directory_iterator(kNodeData)) {
    std::string n = e.path().filename().string();
    if (n.rfind("test_sce_", 0) == 0) dirs.push_back(e.path());
  }
  std::sort(dirs.begin(), dirs.end());
  int counts[3] = {0, 0, 0};
  for (const auto& dir : dirs) {
    std::string name = dir.filename().string();
    Outcome r = name.find("_expanded") != std::string::npos
                    ? Outcome{2, "expanded graph (the same case through other operators)"}
                    : run_sce_case(dir);
    ++counts[r.kind];
    static const char* kinds[] = {"passed", "FAILED", "skipped"};
    std::printf("[sce] %-55s %s (%s)\n", name.c_str(), kinds[r.kind], r.detail.c_str());
    EXPECT_NE(r.kind, 1) << name << ": " << r.detail;
  }
  std::printf("[sce] %d passed, %d failed, %d skipped\n", counts[0], counts[1], counts[2]);
  EXPECT_GE(counts[0], 30);
}
