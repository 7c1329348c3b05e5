// BOP scenes on LM-O (skipped without DPOD_SHARED): scene_gt_info from rendering against the dataset's, and
// the oracle correspondences the pose block uses.
#include <gtest/gtest.h>

#include <filesystem>

#include "pose/bop_io.h"
#include "renderer/bop_scene.h"
#include "support/test_meshes.h"

namespace fs = std::filesystem;

namespace dpod::render {
namespace {

using test::device;

fs::path lmo() { return test::lmo_dir(); }

TEST(BopScene, GtInfoMatchesLmoOnFirstImages) {
  if (lmo().empty() || !fs::exists(lmo() / "test/000002/scene_gt_info.json"))
    GTEST_SKIP() << "needs DPOD_SHARED with datasets/lmo";
  const auto gts = pose::read_scene_gt((lmo() / "test/000002/scene_gt.json").string());
  const auto ref = pose::read_scene_gt_info((lmo() / "test/000002/scene_gt_info.json").string());
  const auto cams = pose::read_scene_camera((lmo() / "test/000002/scene_camera.json").string());
  Renderer r(device());
  ModelCache models(r, (lmo() / "models").string());
  int checked = 0, images = 0;
  for (const auto& [im, list] : gts) {
    if (++images > 6) break;
    const auto out = compute_gt_info(r, models, Camera::from_K(cams.at(im).K, 640, 480), list);
    ASSERT_EQ(out.size(), ref.at(im).size());
    for (size_t i = 0; i < out.size(); ++i) {
      const pose::GtInfo& b = ref.at(im)[i];
      if (b.bbox_obj[0] == -1 && b.bbox_obj[2] == -1) continue;
      EXPECT_NEAR(out[i].px_count_all, b.px_count_all, 0.02 * b.px_count_all) << "im " << im << " gt " << i;
      for (int k = 0; k < 4; ++k)
        EXPECT_NEAR(out[i].bbox_obj[k], b.bbox_obj[k], 2) << "im " << im << " gt " << i;
      // px_count_visib is not compared: BOP's comes from the real depth (unmodelled occluders, missing depth,
      // and a 15 mm tolerance that counts surface just behind a touching occluder as visible).
      EXPECT_LE(out[i].px_count_visib, out[i].px_count_all);
      ++checked;
    }
  }
  EXPECT_GT(checked, 40);
}

TEST(BopScene, OracleCorrespondencesDecodeNearTheSurface) {
  if (lmo().empty() || !fs::exists(lmo() / "test/000002/scene_gt.json"))
    GTEST_SKIP() << "needs DPOD_SHARED with datasets/lmo";
  const auto gts = pose::read_scene_gt((lmo() / "test/000002/scene_gt.json").string());
  const auto cams = pose::read_scene_camera((lmo() / "test/000002/scene_camera.json").string());
  Renderer r(device());
  ModelCache models(r, (lmo() / "models").string(), Projection::Spherical);
  const int im = gts.begin()->first;
  const auto pix =
      oracle_correspondences(r, models, Camera::from_K(cams.at(im).K, 640, 480), gts.begin()->second);
  ASSERT_EQ(pix.size(), gts.begin()->second.size());
  size_t total = 0, near = 0, invalid = 0;
  for (const auto& ip : pix) {
    const double tol = 0.05 * models.mesh(ip.obj_id).diameter;
    for (size_t k = 0; k < ip.pixels.size(); ++k) {
      ++total;
      if (!ip.decoded[k].allFinite()) {
        ++invalid;
        continue;
      }
      near += (ip.decoded[k] - ip.points[k]).norm() < tol;
    }
  }
  EXPECT_GT(total, 10000u);
  EXPECT_EQ(invalid, 0u);
  EXPECT_GT(double(near) / total, 0.85);  // the rest: concave parts where layers share a (u, v) cell
}

}  // namespace
}  // namespace dpod::render
