// Renderer geometry: projection against cv::projectPoints, analytic depth of a plane, occlusion, and the
// device tensors against the host images.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <fstream>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgproc.hpp>
#include <string>

#include "renderer/renderer.h"
#include "runtime/device.h"
#include "support/test_meshes.h"

namespace dpod::render {
namespace {

using test::device;

Eigen::Matrix3d rot(double ax, double ay, double az) {
  return (Eigen::AngleAxisd(az, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(ay, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(ax, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

// Every foreground pixel's exact model point (xyz attachment) must project, by cv::projectPoints, onto that
// pixel's own coordinates: this pins down the whole chain (pose, K, clip transform, y-down, pixel centres).
void check_projection(const Camera& cam, double max_px) {
  Renderer r(device());
  auto mesh = r.upload(test::sphere(40.f, 3));
  Object o{mesh, rot(0.3, -0.5, 0.2), Eigen::Vector3d(25, -15, 450), 3, 7};
  RenderOptions opt;
  opt.xyz = true;
  Frame f = r.render(cam, {o}, opt);
  std::vector<cv::Point3f> pts;
  std::vector<cv::Point2f> pix;
  for (int y = 0; y < f.instance_id.rows; ++y)
    for (int x = 0; x < f.instance_id.cols; ++x)
      if (f.instance_id.at<uint16_t>(y, x) == 7) {
        cv::Vec3f p = f.xyz.at<cv::Vec3f>(y, x);
        pts.emplace_back(p[0], p[1], p[2]);
        pix.emplace_back(float(x), float(y));
      }
  ASSERT_GT(pts.size(), 500u);
  cv::Mat K, R, rvec, tvec;
  cv::eigen2cv(cam.K(), K);
  cv::eigen2cv(o.R, R);
  cv::Rodrigues(R, rvec);
  cv::eigen2cv(o.t, tvec);
  std::vector<cv::Point2f> proj;
  cv::projectPoints(pts, rvec, tvec, K, cv::noArray(), proj);
  if (cam.skew != 0) {
    // cv::projectPoints ignores K(0, 1); project by hand so the skew term is checked too.
    for (size_t i = 0; i < pts.size(); ++i) {
      Eigen::Vector3d q = cam.K() * (o.R * Eigen::Vector3d(pts[i].x, pts[i].y, pts[i].z) + o.t);
      proj[i] = cv::Point2f(float(q.x() / q.z()), float(q.y() / q.z()));
    }
  }
  double worst = 0, sum = 0;
  for (size_t i = 0; i < pts.size(); ++i) {
    double e = cv::norm(proj[i] - pix[i]);
    worst = std::max(worst, e), sum += e;
  }
  EXPECT_LT(worst, max_px) << "mean " << sum / pts.size();
  EXPECT_LT(sum / pts.size(), 0.05);

  // The silhouette's extent matches the projected vertices' (a vertex on the outline lies within one pixel).
  std::vector<cv::Point3f> verts;
  const Mesh sph = test::sphere(40.f, 3);
  for (const auto& p : sph.positions) verts.emplace_back(p.x(), p.y(), p.z());
  cv::projectPoints(verts, rvec, tvec, K, cv::noArray(), proj);
  if (cam.skew != 0)
    for (size_t i = 0; i < verts.size(); ++i) {
      Eigen::Vector3d q = cam.K() * (o.R * Eigen::Vector3d(verts[i].x, verts[i].y, verts[i].z) + o.t);
      proj[i] = cv::Point2f(float(q.x() / q.z()), float(q.y() / q.z()));
    }
  cv::Rect box = cv::boundingRect(cv::Mat(f.instance_id == 7));
  float minx = 1e9f, maxx = -1e9f, miny = 1e9f, maxy = -1e9f;
  for (auto& q : proj)
    minx = std::min(minx, q.x), maxx = std::max(maxx, q.x), miny = std::min(miny, q.y),
    maxy = std::max(maxy, q.y);
  EXPECT_NEAR(box.x, minx, 1.0);
  EXPECT_NEAR(box.y, miny, 1.0);
  EXPECT_NEAR(box.x + box.width - 1, maxx, 1.0);
  EXPECT_NEAR(box.y + box.height - 1, maxy, 1.0);
}

TEST(Renderer, ProjectionMatchesProjectPoints) {
  Camera cam;  // the LineMOD camera, 640x480
  check_projection(cam, 0.5);
}

TEST(Renderer, ProjectionMatchesProjectPointsOnCrop) {
  Camera cam;
  cam.fy = 610.25;
  check_projection(cam.crop(217, 131, 211, 177), 0.5);
}

TEST(Renderer, ProjectionHonoursSkew) {
  Camera cam;
  cam.skew = 3.5;
  check_projection(cam.crop(217, 131, 211, 177), 0.5);
}

TEST(Renderer, DepthOfTiltedPlaneIsAnalytic) {
  Renderer r(device());
  auto mesh = r.upload(test::plane(600.f, 8));
  Object o{mesh, rot(0.5, 0.3, 0.1), Eigen::Vector3d(10, 20, 900), 1, 1};
  Camera cam;
  Frame f = r.render(cam, {o});
  const Eigen::Vector3d n = o.R.col(2);
  const Eigen::Matrix3d Kinv = cam.K().inverse();
  int count = 0;
  double worst = 0;
  for (int y = 0; y < f.depth.rows; ++y)
    for (int x = 0; x < f.depth.cols; ++x) {
      float z = f.depth.at<float>(y, x);
      if (f.instance_id.at<uint16_t>(y, x) == 0) {
        EXPECT_EQ(z, 0.f);
        continue;
      }
      Eigen::Vector3d ray = Kinv * Eigen::Vector3d(x, y, 1);
      double expected = n.dot(o.t) / n.dot(ray) * ray.z();
      worst = std::max(worst, std::abs(z - expected) / expected);
      ++count;
    }
  EXPECT_GT(count, 10000);
  EXPECT_LT(worst, 1e-4);
}

TEST(Renderer, OcclusionKeepsTheNearerObject) {
  Renderer r(device());
  auto mesh = r.upload(test::sphere(50.f, 3));
  Camera cam;
  Object far{mesh, Eigen::Matrix3d::Identity(), Eigen::Vector3d(0, 0, 800), 5, 1};
  Object near{mesh, Eigen::Matrix3d::Identity(), Eigen::Vector3d(30, 0, 600), 9, 2};
  for (auto order : {std::vector<Object>{far, near}, std::vector<Object>{near, far}}) {
    Frame f = r.render(cam, order);
    // The near sphere's centre pixel and the far sphere's uncovered side.
    cv::Point pn(int(std::lround(cam.fx * 30 / 600 + cam.cx)), int(std::lround(cam.cy)));
    cv::Point pf(int(std::lround(cam.fx * -45 / 800 + cam.cx)), int(std::lround(cam.cy)));
    EXPECT_EQ(f.instance_id.at<uint16_t>(pn), 2);
    EXPECT_EQ(f.object_id.at<uint16_t>(pn), 9);
    EXPECT_NEAR(f.depth.at<float>(pn), 550.f, 0.5f);
    EXPECT_EQ(f.instance_id.at<uint16_t>(pf), 1);
    EXPECT_EQ(f.object_id.at<uint16_t>(pf), 5);
  }
}

TEST(Renderer, DeviceTensorsMatchHostImages) {
  Renderer r(device());
  Mesh m = test::sphere(60.f, 3);
  m.correspondence.resize(m.positions.size());
  for (size_t i = 0; i < m.positions.size(); ++i)
    m.correspondence[i] =
        Eigen::Vector3f(0.5f + m.positions[i].x() / 121.f, 0.5f + m.positions[i].y() / 121.f, 0);
  auto mesh = r.upload(m);
  RenderOptions opt;
  opt.tensors = true;
  Frame f =
      r.render(Camera{}.crop(250, 170, 160, 140), {Object{mesh, rot(0.1, 0.2, 0.3), {0, 0, 500}, 4, 2}}, opt);
  ASSERT_TRUE(f.device.has_value());
  const int H = f.rgb.rows, W = f.rgb.cols, N = H * W;
  EXPECT_EQ(f.device->rgb.shape(), (vk::Shape{1, 3, H, W}));
  auto rgb = f.device->rgb.download(), depth = f.device->depth.download(), ids = f.device->ids.download(),
       uv = f.device->uv.download();
  int fg = 0;
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const int i = y * W + x;
      for (int c = 0; c < 3; ++c) ASSERT_FLOAT_EQ(rgb[c * N + i], f.rgb.at<cv::Vec3b>(y, x)[c] / 255.f);
      ASSERT_EQ(depth[i], f.depth.at<float>(y, x));
      ASSERT_EQ(ids[i], f.object_id.at<uint16_t>(y, x));
      ASSERT_EQ(ids[N + i], f.instance_id.at<uint16_t>(y, x));
      ASSERT_EQ(uv[i], f.uv.at<cv::Vec2b>(y, x)[0]);
      ASSERT_EQ(uv[N + i], f.uv.at<cv::Vec2b>(y, x)[1]);
      fg += f.instance_id.at<uint16_t>(y, x) == 2;
    }
  EXPECT_GT(fg, 1000);
}

double resident_mb() {
  std::ifstream status("/proc/self/status");
  for (std::string line; std::getline(status, line);)
    if (line.rfind("VmRSS:", 0) == 0) return std::stod(line.substr(6)) / 1024.0;
  return -1;
}

// Every refiner crop is a render of one object. On lavapipe a uniform-buffer loop bound in the fragment
// stage made each such render recompile the shader and keep about 1.2 MB (renders of two or more objects
// did not); 23 GB after a few thousand refiner training steps. 80 renders would have kept about 95 MB.
TEST(Renderer, RepeatedOneObjectRendersKeepMemoryFlat) {
  if (resident_mb() < 0) GTEST_SKIP() << "no /proc/self/status on this system";
#if defined(__SANITIZE_ADDRESS__)
  GTEST_SKIP() << "built with AddressSanitizer, whose quarantine keeps freed memory resident (55 MB here)";
#endif
  Renderer r(device());
  auto mesh = r.upload(test::sphere(40.f, 2));
  Camera cam = Camera{}.crop(280, 200, 96, 80);
  RenderOptions opt;
  opt.shading.lights = {Light{}, Light{{200.f, -100.f, 0.f}, {0.5f, 0.5f, 0.5f}}};
  auto render = [&](int i) { r.render(cam, {Object{mesh, rot(0.01 * i, 0.2, 0), {0, 0, 500}, 1, 1}}, opt); };
  for (int i = 0; i < 10; ++i) render(i);  // warm up the targets and caches
  const double before = resident_mb();
  for (int i = 0; i < 80; ++i) render(i);
  EXPECT_LT(resident_mb() - before, 12.0) << "MB kept by 80 one-object renders";
}

}  // namespace
}  // namespace dpod::render
