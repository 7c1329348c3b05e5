// Occluders and whole-image augmentations for synthetic training images (pipeline/synth_augment.h): an
// occluder covers the image and clears the targets under it and nowhere else; a zoom and shift move the
// targets with the image; colour and blur leave the targets alone.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "pipeline/synth_augment.h"

using namespace dpod::render;
namespace fs = std::filesystem;

namespace {

// A folder with one 100x80 photograph (green) and one instance: the square [20, 60) x [20, 60) px.
fs::path occluder_folder() {
  const fs::path dir = fs::temp_directory_path() / ("dpod_occluders_" + std::to_string(::getpid()));
  fs::create_directories(dir / "images");
  fs::create_directories(dir / "labels");
  cv::Mat img(80, 100, CV_8UC3, cv::Scalar(0, 200, 0));  // BGR: green
  cv::imwrite((dir / "images" / "a.png").string(), img);
  std::ofstream(dir / "labels" / "a.txt")
      << "5 " << 20 / 99.0 << " " << 20 / 79.0 << " " << 59 / 99.0 << " " << 20 / 79.0 << " " << 59 / 99.0
      << " " << 59 / 79.0 << " " << 20 / 99.0 << " " << 59 / 79.0 << "\n"
      << "7 0.5 0.5 0.51 0.5 0.51 0.51\n";                            // too small: left out
  std::ofstream(dir / "labels" / "orphan.txt") << "1 0 0 1 0 1 1\n";  // no photograph
  return dir;
}

}  // namespace

TEST(SynthAugment, OccluderCoversImageAndClearsTargetsUnderIt) {
  const fs::path dir = occluder_folder();
  OccluderLibrary lib(dir.string());
  ASSERT_EQ(lib.size(), 1u);
  cv::Mat rgb(60, 80, CV_32FC3, cv::Scalar(0.5f, 0.5f, 0.5f)), mask(60, 80, CV_32F, cv::Scalar(3.0f)),
      u = mask.clone();
  OccluderDraw d;
  d.size_px = 20, d.cx = 40, d.cy = 30;  // a 20x20 square centred at (40, 30): x, y in [30, 50) x [20, 40)
  lib.paste(d, rgb, {&mask, &u});
  int covered = 0;
  for (int y = 0; y < 60; ++y)
    for (int x = 0; x < 80; ++x) {
      const bool inside = x >= 31 && x < 49 && y >= 21 && y < 39,
                 outside = x < 29 || x > 51 || y < 19 || y > 41;
      const cv::Vec3f c = rgb.at<cv::Vec3f>(y, x);
      const bool green = c[1] > 0.7f && c[0] < 0.1f;
      if (inside) EXPECT_TRUE(green && mask.at<float>(y, x) == 0 && u.at<float>(y, x) == 0) << x << "," << y;
      if (outside)
        EXPECT_TRUE(!green && mask.at<float>(y, x) == 3 && u.at<float>(y, x) == 3) << x << "," << y;
      // Wherever the image shows the occluder the targets say background, and only there.
      EXPECT_EQ(green, mask.at<float>(y, x) == 0) << x << "," << y;
      covered += green;
    }
  EXPECT_GT(covered, 18 * 18);
  fs::remove_all(dir);
  EXPECT_THROW(OccluderLibrary("/no/such/folder"), std::invalid_argument);
}

TEST(SynthAugment, ZoomAndShiftMoveTheTargetsWithTheImage) {
  cv::Mat rgb(48, 64, CV_32FC3, cv::Scalar(0, 0, 0)), mask(48, 64, CV_32F, cv::Scalar(0));
  cv::rectangle(rgb, cv::Rect(20, 10, 12, 9), cv::Scalar(1, 1, 1), cv::FILLED);
  cv::rectangle(mask, cv::Rect(20, 10, 12, 9), cv::Scalar(2), cv::FILLED);
  ImageAugment a;
  a.zoom = 1.3f, a.shift_x = 5, a.shift_y = -3;
  apply_augment(a, rgb, {&mask});
  int agree = 0, disagree = 0, object = 0;
  for (int y = 0; y < 48; ++y)
    for (int x = 0; x < 64; ++x) {
      const float g = rgb.at<cv::Vec3f>(y, x)[0];
      if (g > 0.05f && g < 0.95f) continue;  // the interpolated edge
      const bool bright = g >= 0.95f, labelled = mask.at<float>(y, x) == 2;
      (bright == labelled ? agree : disagree)++;
      object += labelled;
    }
  EXPECT_EQ(disagree, 0);
  EXPECT_GT(object, int(12 * 9 * 1.3 * 1.3 * 0.8));  // the object grew with the zoom
  // The box moved: its centre was at (25.5, 14), now (c + 1.3 (25.5 - c) + shift).
  cv::Moments m = cv::moments(mask == 2, true);
  EXPECT_NEAR(m.m10 / m.m00, 31.5 + 1.3 * (25.5 - 31.5) + 5, 1.0);
  EXPECT_NEAR(m.m01 / m.m00, 23.5 + 1.3 * (14 - 23.5) - 3, 1.0);
}

TEST(SynthAugment, ColourAndBlurLeaveTheTargets) {
  cv::Mat rgb(40, 50, CV_32FC3), mask(40, 50, CV_32F);
  cv::randu(rgb, 0.0, 1.0);
  cv::randu(mask, 0.0, 9.0);
  const cv::Mat before = rgb.clone(), mask_before = mask.clone();
  ImageAugment a;
  a.hue = 0.25f, a.blur_sigma = 1.0f, a.motion_length = 6, a.motion_angle = 0.7f;
  apply_augment(a, rgb, {&mask});
  EXPECT_EQ(cv::norm(mask, mask_before, cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(rgb, before, cv::NORM_L1), 0.05 * 40 * 50 * 3);
  double lo, hi;
  cv::minMaxLoc(rgb.reshape(1), &lo, &hi);
  EXPECT_GE(lo, 0.0);
  EXPECT_LE(hi, 1.0);
  // A quarter turn of hue maps pure red to (about) chartreuse: green up, red down.
  cv::Mat red(1, 1, CV_32FC3, cv::Scalar(1, 0, 0)), none;
  ImageAugment h;
  h.hue = 0.25f;
  apply_augment(h, red, {});
  const cv::Vec3f c = red.at<cv::Vec3f>(0, 0);
  EXPECT_NEAR(c[0], 0.5f, 0.02f);
  EXPECT_NEAR(c[1], 1.0f, 0.02f);
  EXPECT_NEAR(c[2], 0.0f, 0.02f);
}
