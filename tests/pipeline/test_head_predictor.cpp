// The head predictor (pipeline/head_predictor.h): the U and V heads run on the mask's object pixels only
// must give exactly the classes of the heads run on every pixel there, and 0 elsewhere; heads that are not
// per-pixel chains run densely.
#include <gtest/gtest.h>

#include <random>

#include "pipeline/head_predictor.h"
#include "pipeline/architectures.h"
#include "support/test_meshes.h"

namespace dpod::render {
namespace {

using test::device;

net::Description tiny_dpod(int head_width) {
  net::DpodNetConfig c = net::DpodNetConfig::from_preset("small", 3);
  c.width_base = 8;
  c.height = 48, c.width = 80;
  c.head_width = head_width;
  return net::dpod_network(c, 7);
}

vk::Tensor random_images(int n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  std::vector<float> v(size_t(n) * 3 * 48 * 80);
  for (float& x : v) x = u(rng);
  vk::Tensor t(device(), vk::Shape{n, 3, 48, 80});
  t.upload(v);
  return t;
}

void expect_sparse_equals_dense(const net::Description& d) {
  HeadPredictor sparse(device(), d, true), dense(device(), d, false);
  ASSERT_TRUE(sparse.sparse());
  ASSERT_FALSE(dense.sparse());
  // Two batches of different sizes and pixel counts: the chains' pixel buckets change between calls.
  for (auto [n, seed] : {std::pair{2, 3u}, std::pair{1, 4u}, std::pair{3, 5u}}) {
    const vk::Tensor images = random_images(n, seed);
    const std::vector<HeadMaps> s = sparse.predict(images), e = dense.predict(images);
    ASSERT_EQ(s.size(), size_t(n));
    ASSERT_EQ(e.size(), size_t(n));
    int64_t object = 0, background = 0;
    for (int i = 0; i < n; ++i) {
      ASSERT_EQ(s[i].cls.size(), cv::Size(40, 24));
      for (int y = 0; y < 24; ++y)
        for (int x = 0; x < 40; ++x) {
          ASSERT_EQ(s[i].cls.at<int>(y, x), e[i].cls.at<int>(y, x));
          if (s[i].cls.at<int>(y, x) != 0) {
            ++object;
            ASSERT_EQ(s[i].u.at<int>(y, x), e[i].u.at<int>(y, x))
                << "image " << i << " (" << x << ", " << y << ")";
            ASSERT_EQ(s[i].v.at<int>(y, x), e[i].v.at<int>(y, x))
                << "image " << i << " (" << x << ", " << y << ")";
          } else {
            ++background;
            ASSERT_EQ(s[i].u.at<int>(y, x), 0);
            ASSERT_EQ(s[i].v.at<int>(y, x), 0);
          }
        }
    }
    // The comparison means something only with pixels of both kinds.
    EXPECT_GT(object, 20);
    EXPECT_GT(background, 20);
  }
}

TEST(HeadPredictor, SparseHeadsEqualDenseHeads) {
  expect_sparse_equals_dense(tiny_dpod(0));
}

TEST(HeadPredictor, SparseHeadsWithHiddenLayerEqualDenseHeads) {
  expect_sparse_equals_dense(tiny_dpod(12));
}

TEST(HeadPredictor, HeadsThatAreNotPerPixelRunDensely) {
  net::Description d = tiny_dpod(12);
  // A 3x3 hidden layer in the U head mixes neighbouring pixels: that head cannot run on gathered pixels.
  for (auto& l : d.layers)
    if (l.name == "u_hidden") {
      l.params["kernel"] = 3, l.params["pad"] = 1;
      auto& w = l.weights["weight"];
      w.resize(w.size() * 9, 0.01f);
    }
  HeadPredictor p(device(), d, true);
  EXPECT_FALSE(p.sparse());
  const std::vector<HeadMaps> m = p.predict(random_images(1, 9));
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m[0].u.size(), cv::Size(40, 24));
}

}  // namespace
}  // namespace dpod::render
