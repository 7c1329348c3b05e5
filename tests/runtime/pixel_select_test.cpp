// Selection, gathering and scattering of object pixels for the U/V heads in training
// (runtime/ops/pixel_select.h), against direct CPU bookkeeping on random labels of odd sizes.
#include <gtest/gtest.h>

#include <random>

#include "support/reference_ops.h"
#include "runtime/ops/loss.h"
#include "runtime/ops/pixel_select.h"
#include "support/test_device.h"

using namespace dpod;

namespace {
constexpr int32_t kIgnore = -1;

std::vector<int32_t> random_labels(size_t n, double counted, uint32_t seed) {
  std::mt19937 rng(seed);
  std::bernoulli_distribution is_object(counted);
  std::vector<int32_t> l(n);
  for (auto& v : l) v = is_object(rng) ? int32_t(rng() % 256) : kIgnore;
  return l;
}
}  // namespace

TEST(PixelSelect, SelectsCountedPixelsInRasterOrderSpreadEvenly) {
  auto& dev = test_device();
  const int N = 3, H = 13, W = 29, total = N * H * W;  // 1131 pixels
  const auto lu = random_labels(total, 0.3, 5), lv = random_labels(total, 1.0, 6);
  std::vector<int> counted;  // flat indices whose u label counts
  for (int i = 0; i < total; ++i)
    if (lu[i] != kIgnore) counted.push_back(i);
  const int T = int(counted.size());
  vk::Tensor tu(dev, {N, H, W}), tv(dev, {N, H, W});
  vk::ops::upload_labels(tu, lu);
  vk::ops::upload_labels(tv, lv);
  for (int M : {T + 57, T, 101, 1}) {
    vk::Tensor idx(dev, {M}), ou(dev, {M}), ov(dev, {M});
    vk::Sequence seq(dev);
    vk::ops::record_select_pixels(seq, tu, tv, 256, kIgnore, idx, ou, ov);
    seq.submit();
    const auto got = vk::ops::download_labels(idx), gu = vk::ops::download_labels(ou),
               gv = vk::ops::download_labels(ov);
    std::vector<int> ranks;  // rank among the counted pixels of each selected one, in slot order
    for (int j = 0; j < M; ++j) {
      if (got[j] < 0) {
        EXPECT_EQ(gu[j], kIgnore);
        EXPECT_EQ(gv[j], kIgnore);
        continue;
      }
      ASSERT_LT(got[j], total);
      EXPECT_EQ(gu[j], lu[got[j]]) << "slot " << j;
      EXPECT_EQ(gv[j], lv[got[j]]) << "slot " << j;
      auto it = std::lower_bound(counted.begin(), counted.end(), got[j]);
      ASSERT_TRUE(it != counted.end() && *it == got[j]) << "pixel " << got[j] << " does not count";
      ranks.push_back(int(it - counted.begin()));
    }
    for (size_t k = 1; k < ranks.size(); ++k) ASSERT_LT(ranks[k - 1], ranks[k]) << "not in raster order";
    if (M >= T) {
      EXPECT_EQ(int(ranks.size()), T) << "M " << M;
    } else {
      EXPECT_LE(int(ranks.size()), M);
      EXPECT_GE(int(ranks.size()), M - 1) << "M " << M;
      const int gap = (T + M - 1) / M + 1;  // even spread: no long run of counted pixels left out
      for (size_t k = 1; k < ranks.size(); ++k) EXPECT_LE(ranks[k] - ranks[k - 1], gap) << "M " << M;
    }
  }
}

TEST(PixelSelect, GatherAndScatterMoveColumnsBothWays) {
  auto& dev = test_device();
  const int N = 2, C = 5, H = 7, W = 9, P = H * W, M = 23;
  const auto lu = random_labels(size_t(N) * P, 0.25, 8);
  vk::Tensor tu(dev, {N, H, W}), idx(dev, {M}), ou(dev, {M}), ov(dev, {M});
  vk::ops::upload_labels(tu, lu);
  const auto x = ref::random_floats(size_t(N) * C * P, 9, -1.f, 1.f);
  const auto g = ref::random_floats(size_t(C) * M, 10, -1.f, 1.f);
  const auto d0 = ref::random_floats(x.size(), 11, -1.f, 1.f);
  vk::Tensor tx(dev, {N, C, H, W}), tg(dev, {1, C, 1, M}), gathered(dev, {1, C, 1, M}), dacc(dev, {N, C, H, W}),
      dnew(dev, {N, C, H, W});
  tx.upload(x);
  tg.upload(g);
  dacc.upload(d0);
  dnew.upload(d0);  // overwritten: the scatter without accumulate zeroes it first
  vk::Sequence seq(dev);
  vk::ops::record_select_pixels(seq, tu, tu, 256, kIgnore, idx, ou, ov);
  vk::ops::record_gather_pixels(seq, tx, idx, gathered);
  vk::ops::record_scatter_pixels(seq, tg, idx, dacc, true);
  vk::ops::record_scatter_pixels(seq, tg, idx, dnew, false);
  seq.submit();
  const auto sel = vk::ops::download_labels(idx);
  const auto gx = gathered.download(), da = dacc.download(), dn = dnew.download();
  std::vector<float> want_a = d0, want_n(x.size(), 0.f);
  for (int j = 0; j < M; ++j)
    for (int c = 0; c < C; ++c) {
      const float expect = sel[j] < 0 ? 0.f : x[(size_t(sel[j] / P) * C + c) * P + sel[j] % P];
      EXPECT_EQ(gx[size_t(c) * M + j], expect) << "slot " << j << " channel " << c;
      if (sel[j] < 0) continue;
      const size_t k = (size_t(sel[j] / P) * C + c) * P + sel[j] % P;
      want_a[k] += g[size_t(c) * M + j];
      want_n[k] += g[size_t(c) * M + j];
    }
  for (size_t k = 0; k < x.size(); ++k) {
    EXPECT_FLOAT_EQ(da[k], want_a[k]) << k;
    EXPECT_FLOAT_EQ(dn[k], want_n[k]) << k;
  }
}
