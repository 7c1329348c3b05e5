// The refiner's input preparation and use: the crop shader against a double-precision reference of the
// same area-filtered bilinear sampling, the rendering at the estimate lining up with the crop, and the
// untrained refiner returning its input poses through the whole pipeline (crop, render, network, pose).
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <filesystem>
#include <random>

#include "pipeline/refiner.h"
#include "pipeline/refiner_train.h"
#include "pipeline/settings_version.h"
#include "support/test_meshes.h"
#include "tiny_refiner.h"

using namespace dpod;
using namespace dpod::render;

namespace {

double ref_texel(const std::vector<float>& img, int b, int c, int H, int W, int x, int y) {
  if (x < 0 || y < 0 || x >= W || y >= H) return 0;
  return img[((static_cast<size_t>(b) * 3 + c) * H + y) * W + x];
}

double ref_bilinear(const std::vector<float>& img, int b, int c, int H, int W, double fx, double fy) {
  const double x0 = std::floor(fx), y0 = std::floor(fy), ax = fx - x0, ay = fy - y0;
  const int xi = int(x0), yi = int(y0);
  const double top =
      (1 - ax) * ref_texel(img, b, c, H, W, xi, yi) + ax * ref_texel(img, b, c, H, W, xi + 1, yi);
  const double bot =
      (1 - ax) * ref_texel(img, b, c, H, W, xi, yi + 1) + ax * ref_texel(img, b, c, H, W, xi + 1, yi + 1);
  return (1 - ay) * top + ay * bot;
}

// The untrained refiner of a plane (it returns its input poses exactly).
struct UntrainedPlane {
  vk::Device& dev = test::device();
  Renderer renderer{dev};
  Mesh mesh = test::plane(80.f, 6);
  RefinerModel model = test::tiny_refiner(mesh);
  Refiner refiner{dev, renderer, model, {mesh}};
};

}  // namespace

TEST(Refiner, CropMatchesReference) {
  auto& dev = test::device();
  const int B = 2, H = 37, W = 53, S = 16;
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(0, 1);
  std::vector<float> img(static_cast<size_t>(B) * 3 * H * W);
  for (auto& v : img) v = u(rng);
  vk::Tensor images(dev, {B, 3, H, W});
  images.upload(img);
  // Upscaling, one-to-one, downscaling with 3 and 8 taps, partly outside the image.
  const std::vector<float> crops = {0, 10.3f, 5.7f,  0.7f, 1, -4.2f, 20.1f, 1.0f,
                                    1, 3.5f,  2.25f, 2.5f, 0, -30.f, -10.f, 7.6f};
  const int N = 4;
  vk::Tensor cp(dev, {N, 4}), out(dev, {N, 3, S, S});
  cp.upload(crops);
  vk::Sequence seq(dev);
  record_crops(seq, images, cp, out);
  seq.submit();
  const auto got = out.download();
  double worst = 0;
  for (int n = 0; n < N; ++n) {
    const int b = int(crops[4 * n]);
    const double x0 = crops[4 * n + 1], y0 = crops[4 * n + 2], step = crops[4 * n + 3];
    const int taps = std::clamp(int(std::ceil(step - 1e-3)), 1, 8);
    for (int c = 0; c < 3; ++c)
      for (int y = 0; y < S; ++y)
        for (int x = 0; x < S; ++x) {
          double v = 0;
          for (int j = 0; j < taps; ++j)
            for (int i = 0; i < taps; ++i)
              v += ref_bilinear(img, b, c, H, W, x0 + x * step + ((i + 0.5) / taps - 0.5) * step,
                                y0 + y * step + ((j + 0.5) / taps - 0.5) * step);
          v /= taps * taps;
          worst = std::max(worst, std::abs(v - got[((static_cast<size_t>(n) * 3 + c) * S + y) * S + x]));
        }
  }
  EXPECT_LT(worst, 1e-5);
}

TEST(Refiner, RenderingAtTheEstimateAlignsWithTheCrop) {
  // The object rendered into the full image and cropped must match the object rendered with the crop's
  // intrinsics: same silhouette up to resampling at the edges.
  auto& dev = test::device();
  Renderer renderer(dev);
  const Mesh mesh = test::sphere(40.f);
  const RefinerModel model = test::tiny_refiner(mesh);
  Refiner refiner(dev, renderer, model, {mesh});
  Camera cam;
  Object obj;
  obj.mesh = renderer.upload(mesh);
  obj.t = Eigen::Vector3d(-60, 35, 600);
  RenderOptions opt;
  opt.tensors = true;
  Frame f = renderer.render(cam, {obj}, opt);
  RefineItem item;
  item.K = cam.K();
  item.t = obj.t;
  refiner.prepare(f.device->rgb, {item});
  const auto a = refiner.graph().input("image").download(), b = refiner.graph().input("render").download();
  ASSERT_EQ(a.size(), b.size());
  int differ = 0, lit = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    lit += b[i] > 0.05f;
    differ += std::abs(a[i] - b[i]) > 0.25f;
  }
  EXPECT_GT(lit, int(a.size() / 6));      // the sphere fills a good part of the crop
  EXPECT_LT(differ, int(a.size() / 20));  // and both inputs agree but on the silhouette's edge
}

TEST(Refiner, UntrainedReturnsItsInputPoses) {
  UntrainedPlane p;
  Renderer& renderer = p.renderer;
  const Mesh& mesh = p.mesh;
  const RefinerModel& model = p.model;
  Refiner& refiner = p.refiner;
  Camera cam;
  Object obj;
  obj.mesh = renderer.upload(mesh);
  obj.R = Eigen::AngleAxisd(0.4, Eigen::Vector3d(1, 0, 0)).toRotationMatrix();
  obj.t = Eigen::Vector3d(20, -10, 700);
  RenderOptions opt;
  opt.tensors = true;
  Frame f = renderer.render(cam, {obj}, opt);
  std::mt19937_64 rng(4);
  std::vector<RefineItem> items(3);
  for (auto& it : items) {
    it.K = cam.K();
    pose::perturb_pose(obj.R, obj.t, model.objects[0].centre, 15, 0.1, rng, it.R, it.t);
  }
  // Estimates the refiner cannot take are kept as they are, without an exception: the object behind the
  // camera, its centre on the camera's plane, a pose that is not finite.
  items.resize(6, items[0]);
  items[3].t.z() = -700;
  items[4].t.z() = -(items[4].R * model.objects[0].centre).z();
  items[5].t.x() = std::nan("");
  const auto before = items;
  ASSERT_NO_THROW(refiner.refine(f.device->rgb, items, 2));
  for (size_t i = 0; i < items.size(); ++i) {
    EXPECT_EQ(items[i].iterations_done, i < 3 ? 2 : 0) << i;
    EXPECT_LT((items[i].R - before[i].R).cwiseAbs().maxCoeff(), 1e-9);
    if (i != 5) {
      EXPECT_LT((items[i].t - before[i].t).cwiseAbs().maxCoeff(), 1e-6);
    }
  }
}

TEST(Refiner, FilesKeepTheirRotationCorrection) {
  // New refiners turn the rotation about the centre in camera axes; a file from before that key existed
  // (no "rotation" in its config) corrects the absolute quaternion as it was trained to; others are refused.
  UntrainedPlane p;
  EXPECT_EQ(p.model.config().rotation, "delta");
  EXPECT_EQ(p.refiner.rotation_correction(), pose::RotationCorrection::kCentreDelta);
  RefinerModel old = p.model;
  old.network.metadata["config"].erase("rotation");
  const RefinerModel loaded = refiner_model_from(refiner_description(old), "old refiner");
  EXPECT_EQ(loaded.config().rotation, "absolute");
  Refiner r(p.dev, p.renderer, loaded, {p.mesh});
  EXPECT_EQ(r.rotation_correction(), pose::RotationCorrection::kAbsolute);
  RefinerModel bad = p.model;
  bad.network.metadata["config"]["rotation"] = "euler";
  EXPECT_THROW(Refiner(p.dev, p.renderer, bad, {p.mesh}), std::runtime_error);
}

TEST(Refiner, EvaluationOfTheUntrainedRefinerSeesNoChange) {
  // evaluate_refiner on held-out synthetic crops: the untrained refiner returns its input, so every
  // iteration's column equals the initial one; the initial rotation errors come from the prior (uniform
  // angles in [0, rot_deg]), so their median lies inside it.
  UntrainedPlane p;
  RefinerTrainConfig cfg;
  cfg.batch = 4, cfg.rot_deg = 10, cfg.trans_frac = 0.05;
  cfg.synth.width = 160, cfg.synth.height = 120, cfg.synth.max_objects = 1;
  const RefinerEvalReport r = evaluate_refiner(p.refiner, {p.mesh}, p.model, cfg, 9, 77, 2);
  ASSERT_EQ(r.all.instances, 9);
  ASSERT_EQ(r.all.correct.size(), 3u);
  ASSERT_EQ(r.all.median_rot_deg.size(), 3u);
  for (size_t k = 1; k < 3; ++k) {
    EXPECT_EQ(r.all.correct[k], r.all.correct[0]);
    EXPECT_NEAR(r.all.median_add_mm[k], r.all.median_add_mm[0], 1e-3);
    EXPECT_NEAR(r.all.median_rot_deg[k], r.all.median_rot_deg[0], 1e-4);
  }
  EXPECT_GT(r.all.median_rot_deg[0], 0.5);
  EXPECT_LE(r.all.median_rot_deg[0], 10.0 + 1e-9);
  EXPECT_GT(r.all.median_add_mm[0], 0.0);
  const std::string table = format_refiner_eval(r, p.model);
  EXPECT_NE(table.find("median rotation error deg (initial, 1, 2)"), std::string::npos) << table;
}

TEST(Refiner, TrainingStepsLowerTheLoss) {
  // 25 Adam steps on one batch of one object: the loss on that batch must fall clearly below both its
  // start and the initial poses' loss (the untrained network returns the initial poses, so both start
  // equal), with the rotation head on the spatial map and on the pooled features. Measured: 0.62 -> 0.33
  // and 0.31; the spatial head (more weights, and its own batch norm) needs more than the 15 steps the pooled
  // one did (0.73 of the start after 15).
  auto& dev = test::device();
  Renderer renderer(dev);
  const Mesh mesh = test::plane(80.f, 6);
  for (const char* input : {"spatial", "pooled"}) {
    const RefinerModel model = test::tiny_refiner(mesh, input);
    RefinerTrainConfig cfg;
    cfg.batch = 4;
    cfg.points = 500;
    cfg.synth.width = 160, cfg.synth.height = 120;
    cfg.synth.max_objects = 1;
    vk::ops::AdamParams adam;
    adam.lr = 1e-3f;
    RefinerTrainer trainer(dev, renderer, model, {mesh}, cfg, 5, adam);
    const RefinerBatchLoss start = trainer.evaluate(0);
    EXPECT_NEAR(start.loss, start.initial_loss, 1e-6) << input;
    EXPECT_GT(start.loss, 0.05) << input;  // the prior moves the plane by a good part of its size
    RefinerBatchLoss last;
    for (int i = 0; i < 25; ++i) last = trainer.step(0);
    const RefinerBatchLoss end = trainer.evaluate(0);
    EXPECT_LT(end.loss, 0.7 * start.loss) << input << ": start " << start.loss << ", last step " << last.loss;
  }
}

TEST(Refiner, TrainConfigKeepsTheDistanceRange) {
  // The generator's camera-to-object range is part of the recorded training settings (train-refiner
  // --distance), so eval-refiner and --resume draw from the same range; a model recorded before it was
  // recorded reads the generator's default.
  RefinerTrainConfig cfg;
  cfg.synth.min_distance = 350, cfg.synth.max_distance = 600;
  cfg.synth.width = 160, cfg.synth.height = 128;
  const RefinerTrainConfig back = RefinerTrainConfig::from_json(cfg.to_json());
  EXPECT_EQ(back.synth.min_distance, 350.f);
  EXPECT_EQ(back.synth.max_distance, 600.f);
  EXPECT_EQ(back.synth.width, 160);
  nlohmann::json old = cfg.to_json();
  old.erase("distance");
  const RefinerTrainConfig defaults = RefinerTrainConfig::from_json(old);
  EXPECT_EQ(defaults.synth.min_distance, SynthConfig{}.min_distance);
  EXPECT_EQ(defaults.synth.max_distance, SynthConfig{}.max_distance);
}

TEST(Refiner, TrainConfigRefusesANewerSchema) {
  nlohmann::json j = RefinerTrainConfig{}.to_json();
  EXPECT_EQ(j.at("settings_version"), kSettingsVersion);
  j["settings_version"] = kSettingsVersion + 1;
  EXPECT_THROW(RefinerTrainConfig::from_json(j), std::runtime_error);
  j.erase("settings_version");  // a model from before versioning
  EXPECT_NO_THROW(RefinerTrainConfig::from_json(j));
}

TEST(Refiner, TrainConfigRefusesFewImagesPerBatch) {
  RefinerTrainConfig c;
  c.batch = 8, c.crops_per_image = 1;
  EXPECT_NO_THROW(c.validate());
  c.batch = 64, c.crops_per_image = 8;  // 8 images per batch
  EXPECT_NO_THROW(c.validate());
  c.batch = 8;  // 1 image per batch: batch statistics of one image's crops
  EXPECT_THROW(c.validate(), std::invalid_argument);
  c.batch = 32, c.crops_per_image = 5;  // 6 images per batch
  EXPECT_THROW(c.validate(), std::invalid_argument);
  c.crops_per_image = 40;  // more crops than the batch
  EXPECT_THROW(c.validate(), std::invalid_argument);
}

TEST(Refiner, ShippedSpatialRefinerTurnsTheRotation) {
  // The shipped refiners on held-out synthetic crops of their own training prior, with the bias probe
  // (which removes whatever the network says regardless of the image): the bundled one, with the rotation
  // head of older files (absolute correction from pooled features), leaves the median rotation error where
  // it was; the spatial delta head lowers it. Measured on these 40 crops: 6.510 -> 6.508 and 6.510 -> 5.881
  // degrees (one iteration).
  namespace fs = std::filesystem;
  const fs::path assets = fs::path(__FILE__).parent_path() / ".." / ".." / "assets";
  if (!fs::exists(assets / "demo-refiner-spatial.dpod"))
    GTEST_SKIP() << "no " << assets << " (source tree not beside the test)";
  auto& dev = test::device();
  Renderer renderer(dev);
  std::vector<double> change;
  for (const char* file : {"demo-refiner.dpod", "demo-refiner-spatial.dpod"}) {
    const RefinerModel model = load_refiner_model((assets / file).string());
    const auto meshes = load_refiner_meshes(model);
    Refiner refiner(dev, renderer, model, meshes);
    const RefinerTrainConfig cfg = RefinerTrainConfig::from_json(model.network.metadata.at("training"));
    const RefinerEvalReport r = evaluate_refiner(refiner, meshes, model, cfg, 40, 1000006, 1);
    ASSERT_EQ(r.all.median_rot_deg.size(), 2u);
    change.push_back(r.all.median_rot_deg[1] - r.all.median_rot_deg[0]);
    EXPECT_GT(r.all.correct[1], r.all.correct[0]) << file;  // both refine the position
  }
  EXPECT_LT(std::abs(change[0]), 0.05) << "the bundled refiner's rotation head";
  EXPECT_LT(change[1], -0.3) << "the spatial refiner's rotation head";
}
