// The evaluation pieces behind `dpod eval`: instance selection from scene_gt_info / BOP19 targets, the
// evaluation models, and the oracle correspondence source through the pose block on the first LM-O images
// (skipped without DPOD_SHARED).
#include <gtest/gtest.h>

#include <filesystem>

#include "pipeline/bop_eval.h"
#include "support/test_meshes.h"

namespace fs = std::filesystem;

namespace dpod::render {
namespace {

using test::device;

fs::path lmo() { return test::lmo_dir(); }

TEST(BopEval, TargetsParse) {
  EXPECT_EQ(parse_eval_targets("all"), EvalTargets::All);
  EXPECT_EQ(parse_eval_targets("bop19"), EvalTargets::Bop19);
  EXPECT_THROW(parse_eval_targets("bop"), std::invalid_argument);
}

TEST(BopEval, InstancesNeedOneCorrespondenceListPerGt) {
  EvalImage im;
  im.gts.resize(2);
  im.evaluated = {1, 0};
  EXPECT_THROW(eval_instances(im, std::vector<pose::Correspondences>(1)), std::runtime_error);
  const auto in = eval_instances(im, std::vector<pose::Correspondences>(2));
  EXPECT_EQ(in.size(), 1u);
}

TEST(BopEval, SelectionFollowsVisibilityAndTargets) {
  if (lmo().empty()) GTEST_SKIP() << "needs DPOD_SHARED with datasets/lmo";
  EXPECT_EQ(dataset_scenes(lmo().string()), std::vector<int>{2});
  size_t all = 0, bop19 = 0;
  for (const auto& im : load_eval_images(lmo().string(), 2)) {
    all += im.evaluated_count();
    for (size_t i = 0; i < im.gts.size(); ++i) EXPECT_EQ(im.evaluated[i] != 0, im.visib_fract[i] >= 0.1);
  }
  EvalSelection sel;
  sel.targets = EvalTargets::Bop19;
  for (const auto& im : load_eval_images(lmo().string(), 2, sel)) bop19 += im.evaluated_count();
  // Image 3's first GT box, as scene_gt_info.json lists it (bbox_visib [401, 164, 20, 33]).
  const auto first = load_eval_images(lmo().string(), 2).front();
  ASSERT_EQ(first.bbox_visib.size(), first.gts.size());
  EXPECT_EQ(first.im_id, 3);
  EXPECT_EQ(first.bbox_visib[0], cv::Rect(401, 164, 20, 33));
  EXPECT_EQ(all, 761u);    // dataset_info: 761 GT instances with visib_fract > 0.1 in these 100 images
  EXPECT_EQ(bop19, 734u);  // of the 737 BOP19 targets, 3 have visib_fract < 0.1 in scene_gt_info.json
  const auto models = load_eval_models(lmo().string(), {1, 10, 11});
  EXPECT_FALSE(models.at(1).symmetric);
  EXPECT_TRUE(models.at(10).symmetric);
  EXPECT_TRUE(models.at(11).symmetric);
  EXPECT_GT(models.at(1).points.size(), 1000u);
  EXPECT_NEAR(models.at(1).diameter, 102.1, 0.1);
}

// The first five LM-O images (39 instances) through the pose block, with the exact surface points and with
// the table-decoded ones (what a perfect network gives).
TEST(BopEval, OracleOnFirstLmoImagesIsCorrect) {
  if (lmo().empty()) GTEST_SKIP() << "needs DPOD_SHARED with datasets/lmo";
  EvalSelection sel;
  sel.max_images = 5;
  const auto images = load_eval_images(lmo().string(), 2, sel);
  ASSERT_EQ(images.size(), 5u);
  std::set<int> ids;
  for (const auto& im : images)
    for (const auto& g : im.gts) ids.insert(g.obj_id);
  const auto models = load_eval_models(lmo().string(), ids);
  Renderer r(device());
  ModelCache cache(r, (lmo() / "models").string(), CorrespondenceOptions{});  // auto, as `dpod eval`
  auto evaluate = [&](OraclePoints points) {
    const CorrespondenceSource source = oracle_source(r, cache, points);
    std::vector<pose::OracleInstance> instances;
    for (const auto& im : images) {
      auto more = eval_instances(im, source(im));
      for (auto& in : more)
        EXPECT_GT(in.correspondences.size(), 50u) << "im " << in.im_id << " obj " << in.obj_id;
      instances.insert(instances.end(), more.begin(), more.end());
    }
    EXPECT_GE(instances.size(), 30u);
    return pose::run_oracle_eval(instances, models);
  };
  const pose::OracleReport exact = evaluate(OraclePoints::Exact);
  EXPECT_GE(exact.all.correct_percent, 99.0) << pose::format_oracle_table(exact);
  EXPECT_LT(exact.all.median_rotation_deg, 0.05);
  EXPECT_LT(exact.all.median_translation_mm, 1.0);
  const pose::OracleReport decoded = evaluate(OraclePoints::Decoded);
  EXPECT_EQ(decoded.all.instances, exact.all.instances);
  // Cells that several surface layers share decode to one of them; the wrong-layer points lie near the
  // viewing ray, pass the reprojection test and bias the depth. With the spherical table about the bbox
  // centre keeping the outermost layer this gave 97.4% on all of LM-O; the automatic projection, centre and
  // axis with the largest layer per cell give 100% there.
  EXPECT_GE(decoded.all.correct_percent, 99.0) << pose::format_oracle_table(decoded);
  EXPECT_LT(decoded.all.median_rotation_deg, 1.0);
  EXPECT_LT(decoded.all.median_translation_mm, 5.0);
}

}  // namespace
}  // namespace dpod::render
