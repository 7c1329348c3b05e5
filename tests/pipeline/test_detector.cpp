// The detector pipeline (pipeline/detector.h): an untrained tiny network on a synthetic image gives a
// well-formed result; ground-truth head maps in place of the network's (a perfect network) give correct
// poses, also when the image the poses refer to is larger than the network input; the drawing helpers; and
// the objects' symmetries in the model file.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "pose/metrics.h"
#include "pipeline/detector.h"
#include "pipeline/architectures.h"
#include "support/test_meshes.h"
#include "two_objects.h"

namespace dpod::render {
namespace {

using test::device;

struct Fixture : test::TwoObjects {
  Fixture()
      : TwoObjects(
            {{test::ellipsoid(40, 35, 30), 1, "round", 80}, {test::ellipsoid(55, 30, 25), 5, "long", 110}},
            192, 128) {}
};

// The first image of a batch as 8-bit BGR.
cv::Mat to_bgr(const SynthBatch& b) {
  const std::vector<float> v = b.image.download();
  const int H = b.camera.height, W = b.camera.width;
  cv::Mat m(H, W, CV_8UC3);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x)
      for (int c = 0; c < 3; ++c)
        m.at<cv::Vec3b>(y, x)[2 - c] =
            uint8_t(std::clamp(v[(size_t(c) * H + y) * W + x], 0.f, 1.f) * 255 + 0.5f);
  return m;
}

// The maps a perfect network would give for the first image of a batch (instance k + 1 is its k-th object).
// The GT maps of the batch's first image, seen by `camera` (default: the batch's own).
GtMaps gt_maps(Fixture& fx, const SynthBatch& b, int stride, const Camera* camera = nullptr) {
  std::vector<Object> objs;
  for (size_t k = 0; k < b.info[0].instances.size(); ++k) {
    const SynthInstance& si = b.info[0].instances[k];
    objs.push_back({fx.synth[si.object].mesh, si.R, si.t, si.class_id, uint16_t(k + 1)});
  }
  return render_gt_maps(fx.renderer, camera ? *camera : b.camera, objs, stride);
}

void expect_well_formed(const DetectionResult& r, const Detector& det) {
  EXPECT_EQ(r.maps.cls.size(), cv::Size(det.input_width() / 2, det.input_height() / 2));
  EXPECT_EQ(r.maps.cls.type(), CV_32S);
  EXPECT_LE(int(r.instances.size()), r.regions);
  for (const auto& d : r.instances) {
    EXPECT_TRUE(d.pose.obj_id == 1 || d.pose.obj_id == 5) << d.pose.obj_id;
    EXPECT_GE(d.pose.confidence, 0.0);
    EXPECT_LE(d.pose.confidence, 1.0);
    EXPECT_TRUE(d.pose.R.allFinite() && d.pose.t.allFinite());
    EXPECT_NEAR((d.pose.R.transpose() * d.pose.R - Eigen::Matrix3d::Identity()).norm(), 0, 1e-6);
    EXPECT_EQ(d.correspondences.size(), size_t(d.pose.correspondences));
  }
  for (size_t i = 1; i < r.instances.size(); ++i)
    EXPECT_LE(r.instances[i - 1].pose.obj_id, r.instances[i].pose.obj_id);
  EXPECT_GE(r.times.upload, 0);
  EXPECT_GE(r.times.network, 0);
  EXPECT_GE(r.times.decode, 0);
  EXPECT_GE(r.times.pnp, 0);
}

TEST(Detector, UntrainedNetworkGivesAWellFormedResult) {
  Fixture fx;
  Detector det(device(), fx.model);
  EXPECT_EQ(det.input_width(), 192);
  EXPECT_EQ(det.stride(), 2);
  SyntheticGenerator gen(device(), fx.renderer, fx.synth, fx.config, 5);
  const SynthBatch b = gen.next_batch(1);
  const cv::Mat bgr = to_bgr(b);
  const DetectionResult r = det.detect(bgr, b.camera.K());
  expect_well_formed(r, det);
  EXPECT_GT(r.times.network, 0);
  // Another size than the network's: resized, K scaled; the same image again gives the same maps.
  cv::Mat big;
  cv::resize(bgr, big, cv::Size(384, 256));
  const DetectionResult r2 = det.detect(big, scale_intrinsics(b.camera.K(), 2, 2));
  expect_well_formed(r2, det);
  EXPECT_DOUBLE_EQ(r2.scale_x, 0.5);
  const DetectionResult r3 = det.detect(bgr, b.camera.K());
  EXPECT_EQ(cv::countNonZero(r3.maps.cls != r.maps.cls), 0);
  EXPECT_THROW(det.detect(cv::Mat(), b.camera.K()), std::invalid_argument);
  EXPECT_THROW(det.detect(cv::Mat::zeros(64, 96, CV_8UC1), b.camera.K()), std::invalid_argument);
}

// A model trained with view_scale 2 runs its network at twice the training size (its input layer
// recorded the training size): the maps are of the larger input, and a photograph of that size is not
// resized.
TEST(Detector, ViewScaleRunsTheNetworkAtTheLargerSize) {
  Fixture fx;
  fx.model.network.metadata["training"]["view_scale"] = 2.0;
  ASSERT_EQ(fx.model.network.layers[0].params["shape"][3], 192);  // the network file records 192x128
  Detector det(device(), fx.model);
  EXPECT_EQ(det.input_width(), 384);
  EXPECT_EQ(det.input_height(), 256);
  SyntheticGenerator gen(device(), fx.renderer, fx.synth, fx.config, 5);
  const SynthBatch b = gen.next_batch(1);
  cv::Mat big;
  cv::resize(to_bgr(b), big, cv::Size(384, 256));
  const DetectionResult r = det.detect(big, scale_intrinsics(b.camera.K(), 2, 2));
  expect_well_formed(r, det);
  EXPECT_EQ(r.maps.cls.size(), cv::Size(192, 128));
  EXPECT_DOUBLE_EQ(r.scale_x, 1);
}

// Ground-truth maps, sampled as the training labels are, in place of the network's output.
TEST(Detector, PerfectMapsGiveCorrectPoses) {
  Fixture fx;
  Detector det(device(), fx.model);
  SyntheticGenerator gen(device(), fx.renderer, fx.synth, fx.config, 21);
  int checked = 0;
  for (int round = 0; round < 4; ++round) {
    const SynthBatch b = gen.next_batch(1);
    const GtMaps gt = gt_maps(fx, b, det.stride());
    // Poses for the network-size image and for one twice as large (K scaled): the same poses.
    for (double scale : {1.0, 2.0}) {
      SCOPED_TRACE("round " + std::to_string(round) + ", scale " + std::to_string(scale));
      const cv::Size size(int(b.camera.width * scale), int(b.camera.height * scale));
      const DetectionResult r = det.detect_from_maps(HeadMaps{gt.cls, gt.u, gt.v},
                                                     scale_intrinsics(b.camera.K(), scale, scale), size);
      expect_well_formed(r, det);
      for (size_t k = 0; k < b.info[0].instances.size(); ++k) {
        const SynthInstance& si = b.info[0].instances[k];
        if (cv::countNonZero(gt.instance == int(k + 1)) < 150) continue;  // too occluded to be sure
        const ModelObject& o = fx.model.objects[si.object];
        double best = 1e30;  // the object may appear twice: the closest of its detections
        for (const auto& d : r.instances)
          if (d.pose.obj_id == o.obj_id) {
            std::vector<Eigen::Vector3f> pts;
            for (size_t i = 0; i < o.table.points.size(); i += 7)
              if (o.table.valid[i]) pts.push_back(o.table.points[i]);
            best = std::min(best, pose::add_error(d.pose.R, d.pose.t, si.R, si.t, pts));
            EXPECT_GT(d.pose.confidence, 0.5);
          }
        EXPECT_LT(best, 0.1 * o.diameter) << o.name;
        ++checked;
      }
      // eval --model's correspondence check: a region's correspondences, looked up at their head pixels in
      // the GT maps, lie on one instance and next to its surface (the table's cell size). A wrong pixel
      // mapping (e.g. at scale 2) would put them on other pixels.
      // The same at every pixel of the image the poses are for (eval --zoom's check, whose correspondences
      // are finer than these heads): GT rendered at that size, the pixels looked up as they are.
      const Camera full =
          Camera::from_K(scale_intrinsics(b.camera.K(), scale, scale), size.width, size.height);
      const GtMaps fine = gt_maps(fx, b, 1, &full);
      for (const auto& d : r.instances) {
        CorrespondenceCheck best, best_fine;
        for (size_t k = 0; k < b.info[0].instances.size(); ++k) {
          CorrespondenceCheck c, f;
          check_correspondences(gt, int(k + 1), d.correspondences, r.scale_x, r.scale_y, det.stride(), c);
          check_correspondences(fine, int(k + 1), d.correspondences, 1, 1, 1, f);
          if (c.errors.size() > best.errors.size()) best = c;
          if (f.errors.size() > best_fine.errors.size()) best_fine = f;
        }
        ASSERT_GT(d.correspondences.size(), 0u);
        EXPECT_GT(best.errors.size(), 0.9 * double(d.correspondences.size()));
        EXPECT_LT(pose::error_stats(best.errors).median, 5.0);
        EXPECT_GT(best_fine.errors.size(), 0.9 * double(d.correspondences.size()));
        EXPECT_LT(pose::error_stats(best_fine.errors).median, 5.0);
      }
    }
  }
  EXPECT_GT(checked, 2);
}

// threshold_head_px: the RANSAC threshold in head pixels, converted to the image's pixels. With perfect maps
// for an image twice the input size (a head pixel is 4 px there), 1 head pixel is exactly a 4 px threshold,
// and a 1 px threshold keeps fewer of the correspondences when (u, v) are off by a few classes (~1 px each).
TEST(Detector, ThresholdInHeadPixels) {
  Fixture fx;
  Detector plain(device(), fx.model);
  EXPECT_DOUBLE_EQ(plain.head_pixel_px({192, 128}), 2.0);
  EXPECT_DOUBLE_EQ(plain.head_pixel_px({384, 256}), 4.0);
  EXPECT_DOUBLE_EQ(plain.head_pixel_px({384, 128}), 4.0);  // the larger side
  DetectorOptions head, four, one;
  head.threshold_head_px = 1, head.ransac.threshold_px = 1;  // overridden
  four.ransac.threshold_px = 4, one.ransac.threshold_px = 1;
  Detector by_head(device(), fx.model, head), by_four(device(), fx.model, four),
      by_one(device(), fx.model, one);
  SyntheticGenerator gen(device(), fx.renderer, fx.synth, fx.config, 23);
  double head_conf = 0, one_conf = 0;
  int compared = 0;
  for (int round = 0; round < 3; ++round) {
    const SynthBatch b = gen.next_batch(1);
    GtMaps gt = gt_maps(fx, b, plain.stride());
    cv::RNG rng(round + 1);
    for (cv::Mat* m : {&gt.u, &gt.v})
      for (int y = 0; y < m->rows; ++y)
        for (int x = 0; x < m->cols; ++x)
          if (gt.cls.at<int>(y, x) > 0)
            m->at<int>(y, x) = std::clamp(m->at<int>(y, x) + rng.uniform(-4, 5), 0, 255);
    const Eigen::Matrix3d K2 = scale_intrinsics(b.camera.K(), 2, 2);
    const cv::Size size(2 * b.camera.width, 2 * b.camera.height);
    const auto run = [&](const Detector& d) {
      return d.detect_from_maps(HeadMaps{gt.cls, gt.u, gt.v}, K2, size);
    };
    const DetectionResult rh = run(by_head), r4 = run(by_four), r1 = run(by_one);
    ASSERT_EQ(rh.instances.size(), r4.instances.size());
    ASSERT_EQ(rh.instances.size(), r1.instances.size());
    for (size_t i = 0; i < rh.instances.size(); ++i) {
      EXPECT_EQ(rh.instances[i].pose.inliers, r4.instances[i].pose.inliers);
      EXPECT_DOUBLE_EQ(rh.instances[i].pose.confidence, r4.instances[i].pose.confidence);
      head_conf += rh.instances[i].pose.confidence, one_conf += r1.instances[i].pose.confidence;
      ++compared;
    }
  }
  ASSERT_GT(compared, 1);
  EXPECT_GT(head_conf, one_conf + 0.1 * compared) << head_conf / compared << " vs " << one_conf / compared;
}

TEST(Detector, WrongMapsAreRejected) {
  Fixture fx;
  Detector det(device(), fx.model);
  const cv::Mat z = cv::Mat::zeros(64, 96, CV_32S), small = cv::Mat::zeros(10, 10, CV_32S);
  EXPECT_NO_THROW(det.detect_from_maps(HeadMaps{z, z, z}, Eigen::Matrix3d::Identity(), cv::Size(192, 128)));
  EXPECT_THROW(det.detect_from_maps(HeadMaps{small, small, small}, Eigen::Matrix3d::Identity(), {192, 128}),
               std::invalid_argument);
  const cv::Mat b8 = cv::Mat::zeros(64, 96, CV_8U);
  EXPECT_THROW(det.detect_from_maps(HeadMaps{b8, b8, b8}, Eigen::Matrix3d::Identity(), {192, 128}),
               std::invalid_argument);
}

TEST(Detector, BoxCornersAndDrawing) {
  Fixture fx;
  const auto c = table_box_corners(fx.model.objects[1].table);
  ASSERT_EQ(c.size(), 8u);
  EXPECT_NEAR(c[7].x() - c[0].x(), 110, 2);  // 2 * 55 mm
  EXPECT_NEAR(c[7].y() - c[0].y(), 60, 2);
  EXPECT_TRUE(table_box_corners(pose::CorrespondenceTable::empty()).empty());
  cv::Mat img = cv::Mat::zeros(128, 192, CV_8UC3);
  Eigen::Matrix3d K;
  K << 170, 0, 96, 0, 170, 64, 0, 0, 1;
  draw_box(img, c, Eigen::Matrix3d::Identity(), Eigen::Vector3d(0, 0, 400), K, cv::Scalar(255, 0, 0));
  EXPECT_GT(cv::countNonZero(img.reshape(1)), 50);
  const cv::Mat cls = (cv::Mat_<int>(2, 2) << 0, 1, 2, 0);
  const cv::Mat vis = colour_classes(cls, cv::Size(20, 20));
  EXPECT_EQ(vis.size(), cv::Size(20, 20));
  EXPECT_EQ(vis.at<cv::Vec3b>(0, 0), cv::Vec3b(0, 0, 0));
  EXPECT_NE(vis.at<cv::Vec3b>(0, 19), cv::Vec3b(0, 0, 0));
  EXPECT_EQ(class_map_image(cls, cls, cv::Size(20, 20)).type(), CV_8UC3);
}

// A model's objects keep BOP's discrete symmetries through the model file's description, and a symmetry
// that is not 4 x 4 is refused, naming the object.
TEST(Detector, ModelKeepsTheObjectsSymmetries) {
  DetectorModel m;
  for (int k = 0; k < 2; ++k) {
    ModelObject o;
    o.class_id = k + 1, o.obj_id = 10 + k, o.diameter = 100, o.symmetric = k == 0;
    o.table = pose::CorrespondenceTable::empty(4);
    m.objects.push_back(o);
  }
  Eigen::Matrix4d S = Eigen::Matrix4d::Identity();
  S.topLeftCorner<2, 2>() = -Eigen::Matrix2d::Identity();
  S(0, 3) = 0.25, S(1, 3) = 0.75, S(3, 0) = 0;
  m.objects[0].symmetries = {S, S.transpose()};
  const DetectorModel back = detector_model_from(detector_description(m), "model");
  ASSERT_EQ(back.objects.size(), 2u);
  ASSERT_EQ(back.objects[0].symmetries.size(), 2u);
  EXPECT_EQ(back.objects[0].symmetries[0], S);
  EXPECT_EQ(back.objects[0].symmetries[1], S.transpose());
  EXPECT_TRUE(back.objects[1].symmetries.empty());

  net::Description d = detector_description(m);
  d.metadata["objects"][0]["symmetries_discrete"][0].erase(15);
  try {
    detector_model_from(d, "model");
    FAIL() << "a 15-number symmetry was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("object 10 is not 4x4"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace dpod::render
