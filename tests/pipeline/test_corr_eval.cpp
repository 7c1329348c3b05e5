// The correspondence evaluation behind `dpod eval-corr`: the metric code on ground truth fed back as the
// prediction (IoU 1, every instance detected, errors within the table's quantisation), an untrained tiny
// network through the synthetic path (finite numbers, IoU well below 1), input checks, and the BOP path on
// two LM-O images (skipped without DPOD_SHARED).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "pipeline/corr_eval.h"
#include "pipeline/architectures.h"
#include "support/test_meshes.h"
#include "two_objects.h"

namespace fs = std::filesystem;

namespace dpod::render {
namespace {

using test::device;

struct Fixture : test::TwoObjects {
  Fixture()
      : TwoObjects(
            {{test::sphere(40.f, 3), 1, "sphere", 80}, {test::ellipsoid(55, 30, 25), 2, "ellipsoid", 110}},
            96, 64) {}
};

TEST(CorrEval, TrainingSettingsGiveTheGeneratorConfig) {
  Fixture fx;
  EXPECT_EQ(fx.config.width, 96);
  EXPECT_EQ(fx.config.height, 64);
  EXPECT_EQ(fx.config.max_objects, 2);
  EXPECT_EQ(training_input_size(fx.model), std::make_pair(96, 64));
  DetectorModel bare = fx.model;
  bare.network.metadata.erase("training");
  EXPECT_THROW(training_input_size(bare), std::runtime_error);
}

// view_scale 2: the training images are the centre windows of views twice the size, so a point projects
// to its pixel in LineMOD's K scaled to the larger view, less the window's offset; the renders show the
// objects about twice as large (four times the mask pixels), and the detector runs at twice the size.
TEST(CorrEval, ViewScaleTrainsOnWindowsOfALargerView) {
  Fixture fx;
  DetectorModel scaled = fx.model;
  scaled.network.metadata["training"]["view_scale"] = 2.0;
  EXPECT_EQ(detector_input_size(fx.model), std::make_pair(96, 64));
  EXPECT_EQ(detector_input_size(scaled), std::make_pair(192, 128));
  SynthConfig sc = training_synth_config(scaled);
  ASSERT_TRUE(sc.K.has_value());
  EXPECT_FALSE(fx.config.K.has_value());
  const Eigen::Vector3d X(31.0, -17.0, 640.0);  // mm, camera frame
  const Camera lm;  // LineMOD's 640x480 intrinsics, scaled by hand to the 192x128 view
  const double u_view = lm.fx * 192 / 640 * X.x() / X.z() + lm.cx * 192 / 640;
  const double v_view = lm.fy * 128 / 480 * X.y() / X.z() + lm.cy * 128 / 480;
  const Eigen::Vector3d p = *sc.K * X;
  EXPECT_NEAR(p.x() / p.z(), u_view - 48, 1e-9);
  EXPECT_NEAR(p.y() / p.z(), v_view - 32, 1e-9);

  sc.min_distance = fx.config.min_distance, sc.max_distance = fx.config.max_distance;
  double pixels[2] = {0, 0};
  for (int k = 0; k < 2; ++k) {
    SyntheticGenerator gen(device(), fx.renderer, fx.synth, k ? sc : fx.config, 5);
    for (float m : gen.next_batch(8).mask.download()) pixels[k] += m > 0;
  }
  EXPECT_GT(pixels[0], 0);
  EXPECT_GT(pixels[1], 2.5 * pixels[0]) << pixels[0] << " mask pixels at scale 1, " << pixels[1] << " at 2";
}

// Ground truth as the prediction: the metric itself, independent of any training.
TEST(CorrEval, PerfectPredictorScoresPerfectly) {
  Fixture fx;
  SyntheticGenerator gen(device(), fx.renderer, fx.synth, fx.config, 11);
  CorrAccumulator acc(fx.model.objects);
  size_t agree = 0, total = 0;
  for (int round = 0; round < 2; ++round) {
    SynthBatch b = gen.next_batch(4);
    const std::vector<float> mask = b.mask.download();
    for (int i = 0; i < 4; ++i) {
      std::vector<Object> objs;
      std::vector<GtInstance> inst;
      for (size_t k = 0; k < b.info[i].instances.size(); ++k) {
        const SynthInstance& si = b.info[i].instances[k];
        objs.push_back({fx.synth[si.object].mesh, si.R, si.t, si.class_id, uint16_t(k + 1)});
        inst.push_back({si.class_id, true});
      }
      const GtMaps gt = render_gt_maps(fx.renderer, b.camera, objs, 2);
      ASSERT_EQ(gt.cls.size(), cv::Size(48, 32));
      // The re-render is the generator's mask, sampled as the training labels are.
      for (int y = 0; y < 32; ++y)
        for (int x = 0; x < 48; ++x, ++total)
          agree += gt.cls.at<int>(y, x) == int(mask[(size_t(i) * 64 + 2 * y) * 96 + 2 * x] + 0.5f);
      acc.add(gt, inst, HeadMaps{gt.cls, gt.u, gt.v});
    }
  }
  EXPECT_GE(double(agree), 0.999 * double(total));
  const CorrReport r = acc.report();
  ASSERT_EQ(r.objects.size(), 2u);
  EXPECT_EQ(r.images, 8u);
  for (const auto& s : r.objects) {
    SCOPED_TRACE(s.name);
    ASSERT_GT(s.gt_px, 0);
    EXPECT_EQ(s.iou, 1.0);
    EXPECT_GT(s.instances, 0);
    EXPECT_EQ(s.detection_rate, 1.0);
    EXPECT_EQ(s.invalid_cells, 0);
    EXPECT_EQ(s.error.count, size_t(s.intersection));
    // One table cell spans about pi * diameter / 256 along the equator of the bounding sphere.
    const double cell = M_PI * s.diameter / 256;
    EXPECT_LT(s.error.median, cell);
    EXPECT_LT(s.error.mean, cell);
    EXPECT_LT(s.error.max, 4 * cell);
  }
  EXPECT_EQ(r.all.iou, 1.0);
  const std::string table = format_corr_table(r);
  EXPECT_NE(table.find("ellipsoid"), std::string::npos);
  EXPECT_EQ(corr_report_json(r)["objects"].size(), 2u);
}

TEST(CorrEval, UntrainedNetworkGivesFiniteNumbersAndLowIou) {
  Fixture fx;
  const CorrReport r = eval_corr_synthetic(device(), fx.renderer, fx.model, fx.synth, fx.config, 6, 1000004);
  ASSERT_EQ(r.objects.size(), 2u);
  EXPECT_EQ(r.images, 6u);
  EXPECT_GT(r.all.instances, 0);
  for (const auto& s : r.objects) {
    SCOPED_TRACE(s.name);
    EXPECT_GT(s.gt_px, 0);
    EXPECT_TRUE(std::isfinite(s.iou));
    EXPECT_GE(s.iou, 0.0);
    EXPECT_LT(s.iou, 0.5);
    EXPECT_GE(s.detected, 0);
    EXPECT_LE(s.detected, s.instances);
    if (s.error.count > 0) {
      EXPECT_TRUE(std::isfinite(s.error.mean) && std::isfinite(s.error.median) && std::isfinite(s.error.std));
      EXPECT_GE(s.error.mean, 0.0);
    }
  }
  EXPECT_LT(r.all.iou, 0.5);
  const auto j = corr_report_json(r);
  EXPECT_EQ(j["images"], 6);
  EXPECT_EQ(j["objects"].size(), 2u);
}

TEST(CorrEval, MismatchedMapsAreRejected) {
  Fixture fx;
  CorrAccumulator acc(fx.model.objects);
  GtMaps gt;
  gt.cls = gt.u = gt.v = gt.instance = cv::Mat::zeros(4, 4, CV_32S);
  gt.xyz = cv::Mat::zeros(4, 4, CV_32FC3);
  HeadMaps wrong{cv::Mat::zeros(4, 5, CV_32S), cv::Mat::zeros(4, 5, CV_32S), cv::Mat::zeros(4, 5, CV_32S)};
  EXPECT_THROW(acc.add(gt, {}, wrong), std::invalid_argument);
  HeadMaps bytes{cv::Mat::zeros(4, 4, CV_8U), cv::Mat::zeros(4, 4, CV_8U), cv::Mat::zeros(4, 4, CV_8U)};
  EXPECT_THROW(acc.add(gt, {}, bytes), std::invalid_argument);
  EXPECT_NO_THROW(acc.add(gt, {}, HeadMaps{gt.cls, gt.u, gt.v}));
  EXPECT_TRUE(std::isnan(acc.report().objects[0].iou));  // neither in the GT nor predicted
}

fs::path lmo() {
  return test::lmo_dir();
}

// The BOP path on two LM-O images with an untrained two-object model (obj 1 and 5; empty tables, so every
// agreeing pixel counts as an invalid cell): shapes and instance counts.
TEST(CorrEval, LmoPathCountsTheModelledInstances) {
  if (lmo().empty()) GTEST_SKIP() << "needs DPOD_SHARED with datasets/lmo";
  Fixture fx;
  fx.model.objects[0].obj_id = 1, fx.model.objects[1].obj_id = 5;
  for (auto& o : fx.model.objects) o.table = pose::CorrespondenceTable::empty();
  EvalSelection sel;
  sel.max_images = 2;
  const auto images = load_eval_images(lmo().string(), 2, sel);
  ASSERT_EQ(images.size(), 2u);
  int expected = 0;
  for (const auto& im : images)
    for (size_t k = 0; k < im.gts.size(); ++k)
      expected += im.evaluated[k] && (im.gts[k].obj_id == 1 || im.gts[k].obj_id == 5);
  ModelCache models(fx.renderer, (lmo() / "models").string());
  const CorrReport r = eval_corr_bop(device(), fx.renderer, fx.model, models, images);
  ASSERT_EQ(r.objects.size(), 2u);
  EXPECT_EQ(r.images, 2u);
  EXPECT_EQ(r.all.instances + r.all.skipped, expected);
  EXPECT_GT(r.all.gt_px, 0);
  EXPECT_TRUE(std::isfinite(r.all.iou));
  EXPECT_LT(r.all.iou, 0.5);
  EXPECT_EQ(r.all.error.count, 0u);
  EXPECT_EQ(r.all.invalid_cells, r.all.intersection);
}

TEST(CorrEval, DetectorCorrespondencesAreLookedUpAtTheirHeadPixel) {
  // Input 8x6 at stride 2 (head 4x3) of a 16x12 original (s = 0.5): head pixel (hx, hy) is input pixel
  // (2 hx, 2 hy) and original pixel ((2 hx + 0.5) / 0.5 - 0.5) = 4 hx + 0.5, as the detector maps it.
  GtMaps gt;
  gt.instance = cv::Mat::zeros(3, 4, CV_32S);
  gt.xyz = cv::Mat::zeros(3, 4, CV_32FC3);
  gt.instance.at<int>(2, 1) = 1;
  gt.xyz.at<cv::Vec3f>(2, 1) = {10, 20, 30};
  gt.instance.at<int>(0, 3) = 2;  // another instance
  pose::Correspondences c;
  c.add({4.5f, 8.5f}, {13, 24, 30});  // head (1, 2): 5 mm off
  c.add({12.5f, 0.5f}, {0, 0, 0});    // head (3, 0): instance 2
  c.add({0.5f, 0.5f}, {0, 0, 0});     // head (0, 0): background
  c.add({40.5f, 0.5f}, {0, 0, 0});    // outside the maps
  CorrespondenceCheck out;
  check_correspondences(gt, 1, c, 0.5, 0.5, 2, out);
  ASSERT_EQ(out.errors.size(), 1u);
  EXPECT_NEAR(out.errors[0], 5.0, 1e-6);
  EXPECT_EQ(out.off_instance, 3);
  // With the mapping of another scale, the same pixels land elsewhere: nothing is on instance 1.
  CorrespondenceCheck wrong;
  check_correspondences(gt, 1, c, 1.0, 1.0, 2, wrong);
  EXPECT_TRUE(wrong.errors.empty());
}

}  // namespace
}  // namespace dpod::render
