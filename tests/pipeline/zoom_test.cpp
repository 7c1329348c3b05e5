// The zoom stage's geometry: a crop of the original image is an exact pinhole camera (K' = A K), its
// pixels map back to the original ones, and the cropped picture holds the original's colours at those
// pixels; a model not trained on crops is refused as a zoom model.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <random>

#include "pipeline/zoom.h"

namespace dpod::render {
namespace {

Eigen::Matrix3d lmo_K() {
  Eigen::Matrix3d K;
  K << 572.4114, 0, 325.2611, 0, 573.57043, 242.04899, 0, 0, 1;
  return K;
}

TEST(Zoom, CropIsAPinholeCameraThatMapsBack) {
  const Eigen::Matrix3d K = lmo_K();
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  for (const cv::Rect box : {cv::Rect(100, 80, 41, 63), cv::Rect(500, 300, 120, 90), cv::Rect(0, 0, 7, 5)}) {
    const CropWindow w = crop_window(box, 2.2, 128, 96);
    EXPECT_NEAR(w.scale, 96 / (2.2 * std::max(box.width, box.height)), 1e-12);
    const Eigen::Matrix3d Kc = crop_intrinsics(K, w);
    // The box's centre lands on the crop's centre.
    const Eigen::Vector2f c = uncrop_pixel({63.5f, 47.5f}, w);
    EXPECT_NEAR(c.x(), box.x + 0.5 * box.width - 0.5, 1e-3);
    EXPECT_NEAR(c.y(), box.y + 0.5 * box.height - 0.5, 1e-3);
    for (int i = 0; i < 20; ++i) {
      const Eigen::Vector3d X(200 * u(rng), 150 * u(rng), 900 + 300 * u(rng));
      const Eigen::Vector3d p = K * X, q = Kc * X;
      const Eigen::Vector2d orig = p.hnormalized(), crop = q.hnormalized();
      EXPECT_NEAR(crop.x(), w.scale * (orig.x() - w.x0), 1e-9);
      EXPECT_NEAR(crop.y(), w.scale * (orig.y() - w.y0), 1e-9);
      const Eigen::Vector2f back = uncrop_pixel(crop.cast<float>(), w);
      EXPECT_NEAR(back.x(), orig.x(), 1e-3);
      EXPECT_NEAR(back.y(), orig.y(), 1e-3);
    }
  }
  EXPECT_THROW(crop_window(cv::Rect(0, 0, 10, 10), 0, 128, 128), std::invalid_argument);
  EXPECT_THROW(crop_window(cv::Rect(0, 0, 10, 10), 2, 0, 128), std::invalid_argument);
}

// A smooth picture (channels linear in x and y, so bilinear sampling is exact) cropped and magnified: each
// crop pixel has the colour of its original pixel.
TEST(Zoom, CropImageSamplesTheOriginalAtTheMappedPixels) {
  cv::Mat bgr(480, 640, CV_8UC3);
  for (int y = 0; y < bgr.rows; ++y)
    for (int x = 0; x < bgr.cols; ++x)
      bgr.at<cv::Vec3b>(y, x) = cv::Vec3b(uchar(x * 255 / 639), uchar(y * 255 / 479), uchar((x + y) / 5));
  const CropWindow w = crop_window(cv::Rect(301, 177, 60, 45), 1.5, 128, 128);
  ASSERT_GT(w.scale, 1);
  const cv::Mat c = crop_image(bgr, w, 128, 128);
  ASSERT_EQ(c.size(), cv::Size(128, 128));
  ASSERT_EQ(c.type(), CV_8UC3);
  for (int y = 0; y < 128; y += 9)
    for (int x = 0; x < 128; x += 7) {
      const Eigen::Vector2f p = uncrop_pixel({float(x), float(y)}, w);
      const cv::Vec3b v = c.at<cv::Vec3b>(y, x);
      EXPECT_NEAR(v[0], p.x() * 255 / 639, 1.5) << x << "," << y;
      EXPECT_NEAR(v[1], p.y() * 255 / 479, 1.5) << x << "," << y;
      EXPECT_NEAR(v[2], (p.x() + p.y()) / 5, 1.5) << x << "," << y;
    }
  // Shrinking (a large box): still the same picture, smoothed.
  const CropWindow s = crop_window(cv::Rect(100, 50, 300, 280), 1.2, 128, 128);
  ASSERT_LT(s.scale, 0.8);
  const cv::Mat cs = crop_image(bgr, s, 128, 128);
  const Eigen::Vector2f p = uncrop_pixel({64, 64}, s);
  EXPECT_NEAR(cs.at<cv::Vec3b>(64, 64)[0], p.x() * 255 / 639, 2.5);
  EXPECT_THROW(crop_image(cv::Mat(), w, 128, 128), std::invalid_argument);
}

TEST(Zoom, ContextFollowsTheTrainedFillAndNeedsACropModel) {
  DetectorModel m;
  m.network.metadata["training"] = {{"size", {128, 128}}, {"fill", {0.4, 0.8}}};
  EXPECT_NEAR(zoom_context(m), 1 / (0.7 * 0.6), 1e-12);
  m.network.metadata["training"].erase("fill");
  try {
    zoom_context(m);
    FAIL() << "a model without crops was taken as a zoom model";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("--fill"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace dpod::render
