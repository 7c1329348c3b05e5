// Decoding of ID / U / V maps into per-instance correspondences, and the whole pose block on images
// rendered here from a planar object with a known (u, v) coding.
#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include "pose/decode.h"
#include "pose/estimate.h"
#include "pose/metrics.h"
#include "pose/synthetic.h"

using namespace dpod::pose;

namespace {

// Table for a 100 x 100 mm plate at z = 0: u codes x, v codes y, 256 classes each. Cells with u == 7 are
// invalid so that decoding must drop them.
CorrespondenceTable plate_table() {
  CorrespondenceTable t = CorrespondenceTable::empty(256);
  for (int u = 0; u < 256; ++u)
    for (int v = 0; v < 256; ++v)
      if (u != 7) t.set(u, v, Eigen::Vector3f(-50 + (u + 0.5f) * 100 / 256, -50 + (v + 0.5f) * 100 / 256, 0));
  return t;
}

// Ray-casts the plate under (R, t) into mask / U / V, as the DPOD network would ideally predict them.
void render_plate(const Eigen::Matrix3d& K, const Eigen::Matrix3d& R, const Eigen::Vector3d& t, int cls,
                  cv::Mat& mask, cv::Mat& U, cv::Mat& V) {
  const Eigen::Matrix3d Kinv = K.inverse();
  const Eigen::Vector3d n = R.col(2);
  for (int y = 0; y < mask.rows; ++y)
    for (int x = 0; x < mask.cols; ++x) {
      const Eigen::Vector3d d = Kinv * Eigen::Vector3d(x, y, 1);
      const double lambda = n.dot(t) / n.dot(d);
      if (!(lambda > 0)) continue;
      const Eigen::Vector3d q = R.transpose() * (lambda * d - t);
      if (std::abs(q.x()) >= 50 || std::abs(q.y()) >= 50) continue;
      mask.at<uint8_t>(y, x) = uint8_t(cls);
      U.at<uint8_t>(y, x) = uint8_t(std::clamp(int((q.x() + 50) / 100 * 256), 0, 255));
      V.at<uint8_t>(y, x) = uint8_t(std::clamp(int((q.y() + 50) / 100 * 256), 0, 255));
    }
}

}  // namespace

TEST(Decode, TwoInstancesOfOneClassGiveTwoRegions) {
  cv::Mat mask(30, 40, CV_8U, cv::Scalar(0)), U(30, 40, CV_8U, cv::Scalar(0)),
      V(30, 40, CV_8U, cv::Scalar(0));
  mask(cv::Rect(2, 2, 10, 6)).setTo(2);    // instance A of class 2: 60 px
  mask(cv::Rect(20, 10, 8, 10)).setTo(2);  // instance B of class 2: 80 px
  mask(cv::Rect(2, 20, 5, 2)).setTo(2);    // 10 px of class 2: below min_region_px
  mask(cv::Rect(30, 0, 9, 9)).setTo(4);    // class 4 has no table
  for (int y = 0; y < 30; ++y)
    for (int x = 0; x < 40; ++x) U.at<uint8_t>(y, x) = uint8_t(x), V.at<uint8_t>(y, x) = uint8_t(y);
  U(cv::Rect(20, 10, 1, 10)).setTo(7);  // one column of B decodes to invalid cells
  TableSet tables;
  tables[2] = plate_table();
  DecodeOptions opt;
  opt.min_region_px = 50;
  const std::vector<Region> regions = decode_regions(mask, U, V, tables, opt);
  ASSERT_EQ(regions.size(), 2u);
  const Region& a = regions[0].bbox.x < regions[1].bbox.x ? regions[0] : regions[1];
  const Region& b = regions[0].bbox.x < regions[1].bbox.x ? regions[1] : regions[0];
  EXPECT_EQ(a.class_id, 2);
  EXPECT_EQ(a.area, 60);
  EXPECT_EQ(a.bbox, cv::Rect(2, 2, 10, 6));
  EXPECT_EQ(a.dropped, 6);  // its column x = 7 has u = 7
  EXPECT_EQ(a.correspondences.size(), 54u);
  EXPECT_EQ(b.area, 80);
  EXPECT_EQ(b.dropped, 10);
  EXPECT_EQ(b.correspondences.size(), 70u);
  // Each correspondence is its pixel and the table's point for that pixel's (u, v) = (x, y).
  for (size_t i = 0; i < b.correspondences.size(); ++i) {
    const Eigen::Vector2f px = b.correspondences.pixels[i];
    EXPECT_TRUE(px.x() >= 21 && px.x() < 28 && px.y() >= 10 && px.y() < 20);
    EXPECT_EQ(b.correspondences.points[i], *tables[2].lookup(int(px.x()), int(px.y())));
  }
  // With maps at half resolution the pixels and boxes are in image coordinates.
  opt.pixel_scale = 2;
  const std::vector<Region> half = decode_regions(mask, U, V, tables, opt);
  ASSERT_EQ(half.size(), 2u);
  EXPECT_EQ(half[0].bbox.width, 2 * regions[0].bbox.width);
  EXPECT_FLOAT_EQ(half[0].correspondences.pixels[0].x(), 2 * regions[0].correspondences.pixels[0].x() + 0.5f);
  // Maps rendered with pixel centres at i + 0.5 (BOP's renderers) shift every correspondence by half a pixel.
  opt.pixel_scale = 1;
  opt.pixel_centre = 0.5;
  const std::vector<Region> bop = decode_regions(mask, U, V, tables, opt);
  ASSERT_EQ(bop.size(), 2u);
  EXPECT_EQ(bop[0].correspondences.pixels[3],
            regions[0].correspondences.pixels[3] + Eigen::Vector2f(0.5f, 0.5f));
}

TEST(Decode, RejectsMismatchedInputs) {
  cv::Mat mask(10, 10, CV_8U, cv::Scalar(0)), U(10, 10, CV_8U), V(10, 11, CV_8U);
  EXPECT_THROW(decode_regions(mask, U, V, {}), std::invalid_argument);
  cv::Mat Vf(10, 10, CV_32F);
  EXPECT_THROW(decode_regions(mask, U, Vf, {}), std::invalid_argument);
  cv::Mat maskf(10, 10, CV_32F);
  EXPECT_THROW(decode_regions(maskf, U, U, {}), std::invalid_argument);
}

TEST(EstimatePoses, RecoversTwoInstancesAndAThirdObjectFromRenderedMaps) {
  const Eigen::Matrix3d K = linemod_camera();
  cv::Mat mask(480, 640, CV_32S, cv::Scalar(0)), U(480, 640, CV_8U, cv::Scalar(0)),
      V(480, 640, CV_8U, cv::Scalar(0));
  cv::Mat mask8(480, 640, CV_8U, cv::Scalar(0));
  struct Truth {
    int cls;
    Eigen::Matrix3d R;
    Eigen::Vector3d t;
  };
  const std::vector<Truth> truth = {
      {3,
       Eigen::AngleAxisd(0.5, Eigen::Vector3d(1, 0.3, 0).normalized()).toRotationMatrix(),
       {-150, -60, 800}},
      {3,
       Eigen::AngleAxisd(2.5, Eigen::Vector3d(0.2, 1, 0.4).normalized()).toRotationMatrix(),
       {120, 40, 900}},
      {5,
       Eigen::AngleAxisd(0.7, Eigen::Vector3d(-1, 1, 0.1).normalized()).toRotationMatrix(),
       {0, 150, 1000}},
  };
  for (const auto& tr : truth) render_plate(K, tr.R, tr.t, tr.cls, mask8, U, V);
  mask8.convertTo(mask, CV_32S);  // the int mask path
  TableSet tables;
  tables[3] = plate_table();
  tables[5] = plate_table();
  EstimateOptions opt;
  opt.class_to_obj_id = {{3, 9}, {5, 12}};
  const std::vector<Detection> dets = estimate_poses(mask, U, V, tables, K, opt);
  ASSERT_EQ(dets.size(), 3u);
  EXPECT_EQ(dets[0].obj_id, 9);
  EXPECT_EQ(dets[1].obj_id, 9);
  EXPECT_EQ(dets[2].obj_id, 12);
  EXPECT_EQ(dets[2].class_id, 5);
  EXPECT_GE(dets[0].confidence, dets[1].confidence);
  // Every truth is matched by exactly one detection of its object, within the table's 0.4 mm quantisation.
  for (const auto& tr : truth) {
    int matches = 0;
    for (const auto& d : dets) {
      if (d.class_id != tr.cls || translation_error_mm(d.t, tr.t) > 50) continue;
      ++matches;
      EXPECT_LT(rotation_error_deg(d.R, tr.R), 0.5);
      EXPECT_LT(translation_error_mm(d.t, tr.t), 3.0);
      EXPECT_GT(d.confidence, 0.8);
      EXPECT_GT(d.correspondences, 1000);
      // The box contains the projected plate centre.
      const Eigen::Vector2d c = (K * tr.t).hnormalized();
      EXPECT_TRUE(d.bbox.contains(cv::Point(int(c.x()), int(c.y()))));
    }
    EXPECT_EQ(matches, 1);
  }
  // The 8-bit mask gives the same detections.
  const std::vector<Detection> dets8 = estimate_poses(mask8, U, V, tables, K, opt);
  ASSERT_EQ(dets8.size(), dets.size());
  for (size_t i = 0; i < dets.size(); ++i) EXPECT_EQ(dets8[i].t, dets[i].t);
}
