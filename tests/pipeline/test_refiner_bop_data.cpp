// The refiner's real-image training data (pipeline/refiner_bop_data.h) on a small BOP dataset written here
// from renders with known poses: which instances and images it draws (visibility, --images and
// --skip-images as dpod eval splits them), that the batch holds the images as read (or jittered,
// reproducibly), that the crop at a GT pose lines up with the rendering there (the dataset's K reaches the
// refiner), and that a few training steps on it lower the loss.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "plane_dataset.h"
#include "pipeline/refiner_bop_data.h"
#include "pipeline/refiner_train.h"
#include "support/test_meshes.h"
#include "tiny_refiner.h"

using namespace dpod;
using namespace dpod::render;
namespace fs = std::filesystem;

using test::kH;
using test::kW;
using test::PlaneDataset;
using test::small_camera;

namespace {

// The dataset's object is obj 3; obj 4 below is unknown to the refiner.
RefinerModel plane_model(const Mesh& mesh, int crop = 32) {
  return test::tiny_refiner(mesh, "spatial", 3, crop);
}

}  // namespace

TEST(RefinerBopData, DrawsTheVisibleInstancesOfKnownObjectsWithTheirImages) {
  PlaneDataset d;
  const RefinerModel model = plane_model(d.mesh);
  BopRefinerData data(d.dev, d.source(), model.objects);
  EXPECT_EQ(data.image_count(), 5u);
  EXPECT_EQ(data.instance_count(), 4u);  // obj 4 is unknown; image 4's plane has visib_fract 0.2 < 0.3
  std::mt19937_64 rng(3);
  const RefinerSample s = data.sample(12, 0, 0, rng);  // no prior: the initial poses are the GT poses
  ASSERT_EQ(s.items.size(), 12u);
  const auto host = data.images().download();
  const auto& shape = data.images().shape();
  ASSERT_EQ(shape[1], 3);
  ASSERT_EQ(shape[2], kH);
  ASSERT_EQ(shape[3], kW);
  std::set<int> seen;
  for (size_t n = 0; n < s.items.size(); ++n) {
    const RefineItem& it = s.items[n];
    EXPECT_EQ(it.object, 0);
    EXPECT_LT((it.R - s.R[n]).norm(), 1e-9);
    EXPECT_LT((it.t - s.t[n]).norm(), 1e-9);
    EXPECT_LT((it.K - small_camera().K()).norm(), 1e-9);
    const int im = d.image_of(s.R[n], s.t[n]);
    ASSERT_GE(im, 0);
    ASSERT_LT(im, 4);  // never the barely visible one
    seen.insert(im);
    // The item's slice of the batch is its image as read, RGB in [0, 1].
    ASSERT_LT(it.image, shape[0]);
    double err = 0;
    for (int y = 0; y < kH; y += 7)
      for (int x = 0; x < kW; x += 5)
        for (int c = 0; c < 3; ++c) {
          const double want = d.bgr[size_t(im)].at<cv::Vec3b>(y, x)[2 - c] / 255.0;
          err = std::max(err, std::abs(host[((size_t(it.image) * 3 + c) * kH + y) * kW + x] - want));
        }
    EXPECT_LT(err, 1e-6) << "item " << n;
  }
  EXPECT_EQ(seen.size(), 4u);  // 12 draws from 4 instances: all of them (probability > 0.9)
}

TEST(RefinerBopData, SplitsTheImagesAsEvalDoes) {
  PlaneDataset d;
  const RefinerModel model = plane_model(d.mesh);
  BopTrainingSource train = d.source(), held_out = d.source();
  train.max_images = 2;
  held_out.skip_images = 2;
  BopRefinerData a(d.dev, train, model.objects), b(d.dev, held_out, model.objects);
  ASSERT_EQ(a.image_count(), 2u);
  ASSERT_EQ(b.image_count(), 3u);
  EXPECT_EQ(a.eval_images()[0].im_id, 10);
  EXPECT_EQ(a.eval_images()[1].im_id, 17);
  EXPECT_EQ(b.eval_images()[0].im_id, 24);
  // dpod eval --skip-images reads the same selection
  EvalSelection sel;
  sel.skip_images = 2;
  const auto eval = load_eval_images(d.dir.string(), 1, sel);
  ASSERT_EQ(eval.size(), 3u);
  EXPECT_EQ(eval.front().im_id, 24);
  // Nothing to draw: a clear error, not an empty batch.
  BopTrainingSource none = d.source();
  none.skip_images = 5;
  EXPECT_THROW(BopRefinerData(d.dev, none, model.objects), std::runtime_error);
  none = d.source();
  none.min_visib = 0.95;
  EXPECT_THROW(BopRefinerData(d.dev, none, model.objects), std::runtime_error);
}

TEST(RefinerBopData, JitterIsReproducibleAndStaysNearTheImage) {
  PlaneDataset d;
  std::vector<float> plain, j1, j2, j3;
  append_rgb(d.bgr[0], plain, nullptr);
  std::mt19937_64 r1(5), r2(5), r3(6);
  append_rgb(d.bgr[0], j1, &r1);
  append_rgb(d.bgr[0], j2, &r2);
  append_rgb(d.bgr[0], j3, &r3);
  ASSERT_EQ(j1.size(), plain.size());
  EXPECT_EQ(j1, j2);  // the same draw for the same state: resumed training sees the same data
  EXPECT_NE(j1, j3);
  double mean_diff = 0;
  for (size_t i = 0; i < plain.size(); ++i) {
    ASSERT_GE(j1[i], 0.f);
    ASSERT_LE(j1[i], 1.f);
    mean_diff += std::abs(j1[i] - plain[i]);
  }
  mean_diff /= plain.size();
  EXPECT_GT(mean_diff, 1e-3);  // it does change the image
  EXPECT_LT(mean_diff, 0.2);   // but stays close to it
}

TEST(RefinerBopData, CropAtTheGtPoseAlignsWithTheRendering) {
  // The dataset's intrinsics and image reach the refiner's crop: at the GT pose the rendered plane and the
  // plane in the cropped image cover the same pixels (as Refiner.RenderingAtTheEstimateAlignsWithTheCrop
  // for synthetic frames). A wrong K or a flipped channel order would not.
  PlaneDataset d;
  const RefinerModel model = plane_model(d.mesh, 64);
  Refiner refiner(d.dev, d.renderer, model, {d.mesh});
  BopRefinerData data(d.dev, d.source(), model.objects);
  std::mt19937_64 rng(4);
  const RefinerSample s = data.sample(4, 0, 0, rng);
  // Background (0.45, 0.5, 0.55) in the image, black in the rendering: the overlap of the object's pixels.
  auto overlap = [&](const std::vector<RefineItem>& items) {
    refiner.prepare(data.images(), items);
    const auto img = refiner.graph().input("image").download();
    const auto ren = refiner.graph().input("render").download();
    EXPECT_EQ(img.size(), ren.size());
    const size_t plane = img.size() / (items.size() * 3);
    int both = 0, either = 0;
    for (size_t n = 0; n < items.size(); ++n)
      for (size_t p = 0; p < plane; ++p) {
        const float* a = &img[n * 3 * plane + p];
        const bool in_image =
            std::abs(a[0] - 0.45f) + std::abs(a[plane] - 0.5f) + std::abs(a[2 * plane] - 0.55f) > 0.1f;
        const bool in_render = ren[n * 3 * plane + p] + ren[n * 3 * plane + plane + p] > 0.05f;
        both += in_image && in_render;
        either += in_image || in_render;
      }
    EXPECT_GT(either, int(plane / 2) * int(items.size()) / 4);  // the tilted plane covers about a fifth
    return double(both) / either;
  };
  const double at_gt = overlap(s.items);
  EXPECT_GT(at_gt, 0.9);
  // The control: an estimate 4 mm to the side (about 3 crop pixels), crop and rendering moving with it.
  std::vector<RefineItem> moved = s.items;
  for (auto& it : moved) it.t.x() += 4;
  const double off = overlap(moved);
  EXPECT_LT(off, at_gt - 0.05);
  std::printf("overlap at the GT pose %.3f, 4 mm off %.3f\n", at_gt, off);
}

TEST(RefinerBopData, TrainingStepsOnTheDatasetLowerTheLoss) {
  PlaneDataset d;
  const RefinerModel model = plane_model(d.mesh);
  RefinerTrainConfig cfg;
  cfg.batch = 4;
  cfg.points = 500;
  cfg.bop = d.source();
  cfg.bop.jitter = true;
  // The recorded settings bring the source back on resume.
  const RefinerTrainConfig back = RefinerTrainConfig::from_json(cfg.to_json());
  EXPECT_EQ(back.bop.dataset, cfg.bop.dataset);
  EXPECT_TRUE(back.bop.jitter);
  EXPECT_FALSE(RefinerTrainConfig::from_json(RefinerTrainConfig{}.to_json()).bop.enabled());
  vk::ops::AdamParams adam;
  adam.lr = 1e-3f;
  RefinerTrainer trainer(d.dev, d.renderer, model, {d.mesh}, cfg, 5, adam);
  ASSERT_NE(trainer.bop_data(), nullptr);
  const RefinerBatchLoss start = trainer.evaluate(0);
  EXPECT_NEAR(start.loss, start.initial_loss, 1e-6);  // the untrained refiner returns its input
  EXPECT_GT(start.loss, 0.05);
  for (int i = 0; i < 25; ++i) trainer.step(0);
  const RefinerBatchLoss end = trainer.evaluate(0);
  EXPECT_LT(end.loss, 0.7 * start.loss) << "start " << start.loss;
  EXPECT_NEAR(end.initial_loss, start.initial_loss, 1e-9);  // step 0's data each time
}

TEST(RefinerBopData, EvaluationOnTheDatasetMeasuresAgainstItsGt) {
  // evaluate_refiner on the dataset's instances (eval-refiner --dataset): with no prior the initial poses
  // are the GT ones (every instance correct, zero error); with a prior the errors come from it; the
  // untrained refiner keeps them in every iteration.
  PlaneDataset d;
  const RefinerModel model = plane_model(d.mesh);
  Refiner refiner(d.dev, d.renderer, model, {d.mesh});
  RefinerTrainConfig cfg;
  cfg.batch = 3;
  cfg.bop = d.source();
  cfg.bop.jitter = true;  // evaluation reads the images as they are whatever training did
  cfg.rot_deg = 0, cfg.trans_frac = 0;
  RefinerEvalReport r = evaluate_refiner(refiner, {d.mesh}, model, cfg, 7, 3, 1);
  ASSERT_EQ(r.all.instances, 7);
  EXPECT_EQ(r.all.correct[0], 7);
  EXPECT_LT(r.all.median_add_mm[0], 1e-6);
  cfg.rot_deg = 10, cfg.trans_frac = 0.05;
  r = evaluate_refiner(refiner, {d.mesh}, model, cfg, 7, 3, 1);
  EXPECT_GT(r.all.median_rot_deg[0], 0.5);
  EXPECT_LE(r.all.median_rot_deg[0], 10.0 + 1e-9);
  EXPECT_NEAR(r.all.median_rot_deg[1], r.all.median_rot_deg[0], 1e-4);
  EXPECT_EQ(r.all.correct[1], r.all.correct[0]);
}
