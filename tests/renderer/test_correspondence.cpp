// Correspondence models: render the (u, v) map, decode it through the table, compare with the exact surface
// point of each pixel (the renderer's xyz attachment).
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <fstream>

#include "renderer/bop_scene.h"
#include "renderer/correspondence.h"
#include "renderer/renderer.h"
#include "support/test_meshes.h"

namespace dpod::render {
namespace {

using test::device;

struct RoundTrip {
  size_t pixels = 0, invalid = 0, within = 0;
  double worst = 0;
  std::vector<double> errors;
};

// Renders `cm` from several viewpoints and decodes every foreground pixel.
RoundTrip round_trip(Renderer& r, const CorrespondenceModel& cm, double bound, double distance) {
  auto gpu = r.upload(cm.mesh);
  RoundTrip rt;
  RenderOptions opt;
  opt.xyz = true;
  for (int view = 0; view < 6; ++view) {
    Eigen::Matrix3d R = (Eigen::AngleAxisd(0.9 * view, Eigen::Vector3d::UnitY()) *
                         Eigen::AngleAxisd(0.5 * view - 1.0, Eigen::Vector3d::UnitX()))
                            .toRotationMatrix();
    Eigen::Vector3d t(0, 0, distance);
    t -= R * cm.centre.cast<double>();
    Frame f = r.render(Camera{}, {Object{gpu, R, t, 1, 1}}, opt);
    for (int y = 0; y < f.uv.rows; ++y)
      for (int x = 0; x < f.uv.cols; ++x) {
        if (!f.instance_id.at<uint16_t>(y, x)) continue;
        ++rt.pixels;
        const cv::Vec2b uv = f.uv.at<cv::Vec2b>(y, x);
        auto p = cm.decode(uv[0], uv[1], f.w.at<uint8_t>(y, x));
        if (!p) {
          ++rt.invalid;
          continue;
        }
        const cv::Vec3f q = f.xyz.at<cv::Vec3f>(y, x);
        double e = (*p - Eigen::Vector3f(q[0], q[1], q[2])).norm();
        rt.errors.push_back(e);
        rt.worst = std::max(rt.worst, e);
        rt.within += e <= bound;
      }
  }
  return rt;
}

TEST(Correspondence, SphericalRoundTripOnSphere) {
  Renderer r(device());
  const float radius = 60.f;
  CorrespondenceModel cm = make_correspondence_model(test::sphere(radius, 5), Projection::Spherical);
  // A cell spans 2pi/256 in azimuth and pi/256 in polar angle: its largest 3D diagonal is at the equator.
  const double bound = radius * std::hypot(2 * M_PI / 256, M_PI / 256);
  RoundTrip rt = round_trip(r, cm, bound, 400);
  ASSERT_GT(rt.pixels, 20000u);
  EXPECT_EQ(rt.invalid, 0u) << "rendered classes whose table cell is empty";
  // The two pole fans (triangles around the z axis, where azimuth is undefined) fold u over a whole turn.
  EXPECT_GT(double(rt.within) / rt.pixels, 0.995) << "worst " << rt.worst << " mm, bound " << bound;
}

TEST(Correspondence, CylindricalRoundTripOnSphere) {
  Renderer r(device());
  CorrespondenceModel cm = make_correspondence_model(test::sphere(50.f, 5), Projection::Cylindrical);
  // Cylindrical cells: 2pi r / 256 around, height / 256 along z, but a cell near the poles stretches along
  // the surface by up to the slope; bound generously by the azimuth arc plus the steepest v extent measured.
  RoundTrip rt = round_trip(r, cm, 50.0 * 2 * M_PI / 256 * 1.5, 400);
  EXPECT_EQ(rt.invalid, 0u);
  EXPECT_GT(double(rt.within) / rt.pixels, 0.97) << "worst " << rt.worst;
}

TEST(Correspondence, UvwDecodesToTheCellCentre) {
  Renderer r(device());
  CorrespondenceModel cm = make_correspondence_model(test::sphere(50.f, 4), Projection::UVW);
  const double half_cell = 0.5 * (cm.bbox_size / 256.f).norm();
  RoundTrip rt = round_trip(r, cm, half_cell + 1e-3, 400);
  EXPECT_EQ(rt.invalid, 0u);
  EXPECT_EQ(rt.within, rt.pixels) << "worst " << rt.worst << " bound " << half_cell;
}

TEST(Correspondence, SeamTrianglesAreDuplicatedNotStretched) {
  CorrespondenceModel cm = make_correspondence_model(test::sphere(50.f, 3), Projection::Spherical);
  const Mesh& m = cm.mesh;
  size_t beyond = 0, wide = 0;
  for (size_t t = 0; t < m.indices.size(); t += 3) {
    float lo = 9, hi = -9;
    for (int k = 0; k < 3; ++k)
      lo = std::min(lo, m.correspondence[m.indices[t + k]].x()),
      hi = std::max(hi, m.correspondence[m.indices[t + k]].x());
    wide += hi - lo > 0.5f;
    beyond += hi >= 1.f;
  }
  EXPECT_LE(wide, 4u) << "only the triangles around the two poles may span more than half a turn";
  EXPECT_GT(beyond, 0u);
  EXPECT_GT(m.vertex_count(), test::sphere(50.f, 3).vertex_count());
}

// A cylindrical model of an elongated, tilted ellipsoid: the axis follows its long (principal) axis, the
// parameters live in the model, and the render (per-vertex (u, v)) decodes through the table consistently.
TEST(Correspondence, CylinderAxisFollowsThePrincipalAxis) {
  Mesh m = test::sphere(30.f, 5);
  const Eigen::Matrix3f tilt =
      Eigen::AngleAxisf(0.6f, Eigen::Vector3f(1, 1, 0).normalized()).toRotationMatrix();
  for (auto& p : m.positions)
    p = tilt * Eigen::Vector3f(p.x(), p.y(), 3.f * p.z()) + Eigen::Vector3f(5, -3, 2);
  m.normals.clear();
  m = test::finish(m, "ellipsoid");
  CorrespondenceModel cm = make_correspondence_model(m, Projection::Cylindrical);
  EXPECT_EQ(cm.projection, Projection::Cylindrical);
  EXPECT_GT(std::fabs(cm.axes.row(2).dot(tilt.col(2))), 0.999f) << cm.describe();
  EXPECT_LT((cm.centre - Eigen::Vector3f(5, -3, 2)).norm(), 0.5f) << cm.describe();
  EXPECT_EQ(cm.ambiguous_cells, 0u) << cm.describe();
  Renderer r(device());
  RoundTrip rt = round_trip(r, cm, 90.0 * 2 * M_PI / 256 * 1.5, 600);
  EXPECT_EQ(rt.invalid, 0u);
  EXPECT_GT(double(rt.within) / rt.pixels, 0.97) << "worst " << rt.worst;
}

// Auto on the LM-O holepuncher (the most layered model): a real projection, no more wrong-layer area than
// spherical about the bbox centre, and the explicit choices are honoured.
TEST(Correspondence, AutoReducesLayeringOnTheHolepuncher) {
  const char* shared = test::shared_dir();
  const std::string path = std::string(shared ? shared : "") + "/datasets/lmo/models/obj_000012.ply";
  if (!shared || !std::ifstream(path)) GTEST_SKIP() << "needs DPOD_SHARED with datasets/lmo";
  const Mesh mesh = load_ply(path);
  CorrespondenceOptions old;
  old.projection = Projection::Spherical, old.centre = CentreChoice::Bbox, old.layer = LayerChoice::Outermost;
  const CorrespondenceModel before = make_correspondence_model(mesh, old);
  const CorrespondenceModel after = make_correspondence_model(mesh, CorrespondenceOptions{});
  std::printf("  holepuncher before: %s\n  holepuncher auto:   %s\n", before.describe().c_str(),
              after.describe().c_str());
  EXPECT_EQ(before.projection, Projection::Spherical);
  EXPECT_EQ(before.centre_choice, CentreChoice::Bbox);
  EXPECT_TRUE(before.centre.isApprox(mesh.centre));
  EXPECT_NE(after.projection, Projection::Auto);
  EXPECT_NE(after.centre_choice, CentreChoice::Auto);
  EXPECT_LT(after.wrong_layer_area, 0.9 * before.wrong_layer_area);
  EXPECT_LT(after.ambiguous_cells, before.ambiguous_cells);
}

// On a real LM-O model (concave, so several layers can share a cell): report the decode error.
TEST(Correspondence, LmoApeRoundTrip) {
  const char* shared = test::shared_dir();
  const std::string path = std::string(shared ? shared : "") + "/datasets/lmo/models/obj_000001.ply";
  if (!shared || !std::ifstream(path)) GTEST_SKIP() << "needs DPOD_SHARED with datasets/lmo";
  Renderer r(device());
  Mesh ape = load_ply(path);
  EXPECT_NEAR(ape.diameter, 102.099, 0.05);  // models_info.json
  for (Projection p : {Projection::Spherical, Projection::Cylindrical, Projection::Auto}) {
    CorrespondenceModel cm = make_correspondence_model(ape, p);
    RoundTrip rt = round_trip(r, cm, 0.05 * ape.diameter, 600);
    std::sort(rt.errors.begin(), rt.errors.end());
    std::printf("  ape %s: %zu pixels, %s; median %.2f mm, within 5%% of the diameter %.1f%%\n",
                projection_name(p), rt.pixels, cm.describe().c_str(), rt.errors[rt.errors.size() / 2],
                100.0 * rt.within / rt.pixels);
    EXPECT_EQ(rt.invalid, 0u);
    EXPECT_GT(double(rt.within) / rt.pixels, 0.8);
  }
}

}  // namespace
}  // namespace dpod::render
