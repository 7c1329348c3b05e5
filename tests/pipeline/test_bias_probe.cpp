// The refiner's bias probe: what bias_probe paints, erases and keeps, on hand-made images; and that the
// refiner with the probe leaves a pose alone when the image is exactly its own rendering there, while the
// same (trained, so not exact) network without the probe moves it. And the rotation re-fit to correspondences
// after each iteration (pose/rotation_refit.h).
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <memory>
#include <opencv2/imgproc.hpp>
#include <random>
#include <stdexcept>

#include "pose/rotation_refit.h"
#include "pipeline/bias_probe.h"
#include "pipeline/refiner.h"
#include "pipeline/refiner_train.h"
#include "support/test_meshes.h"

using namespace dpod;
using namespace dpod::render;

namespace {

constexpr int W = 41, H = 29;  // odd sizes

float at(const std::vector<float>& img, int c, int x, int y) {
  return img[(size_t(c) * H + y) * W + x];
}

// A grey image (0.2, 0.3, 0.4) with a white square [5, 12) x [6, 13): the object as it was seen.
std::vector<float> seen_image() {
  std::vector<float> img(size_t(3) * W * H);
  for (int c = 0; c < 3; ++c)
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x)
        img[(size_t(c) * H + y) * W + x] = (x >= 5 && x < 12 && y >= 6 && y < 13) ? 1.0f : 0.2f + 0.1f * c;
  return img;
}

// The rendering at the estimate: a red 6 x 5 rectangle at [20, 26) x [10, 15).
void rendering(cv::Mat& rgb, cv::Mat& ids) {
  rgb = cv::Mat(H, W, CV_8UC3, cv::Scalar(0, 0, 0));
  ids = cv::Mat::zeros(H, W, CV_16U);
  cv::rectangle(rgb, cv::Rect(20, 10, 6, 5), cv::Scalar(200, 10, 30), -1);
  cv::rectangle(ids, cv::Rect(20, 10, 6, 5), cv::Scalar(1), -1);
}

}  // namespace

TEST(BiasProbe, PaintsTheRenderingAndFillsWhatItErases) {
  const auto img = seen_image();
  cv::Mat rgb, ids;
  rendering(rgb, ids);
  ProbeRegion seen;
  for (int y = 6; y < 13; y += 2)  // every other pixel, as a detector's head pixels: the discs close the gaps
    for (int x = 5; x < 12; x += 2) seen.pixels.emplace_back(float(x), float(y));
  seen.pixel_radius = 2;
  const auto probe = bias_probe(img.data(), W, H, rgb, ids, seen, 30);
  for (int c = 0; c < 3; ++c) {
    const float grey = 0.2f + 0.1f * c;
    const float red[3] = {200 / 255.f, 10 / 255.f, 30 / 255.f};
    EXPECT_FLOAT_EQ(at(probe, c, 22, 12), red[c]);       // the rendering
    EXPECT_NEAR(at(probe, c, 8, 9), grey, 1e-4) << c;    // the seen object, filled from its surroundings
    EXPECT_NEAR(at(probe, c, 11, 12), grey, 1e-4) << c;  // ... up to its edge
    EXPECT_NEAR(at(probe, c, 19, 12), grey, 1e-4) << c;  // the margin around the rendering (1 px)
    EXPECT_EQ(at(probe, c, 2, 2), at(img, c, 2, 2));     // the rest is the image
    EXPECT_EQ(at(probe, c, 35, 20), at(img, c, 35, 20));
    EXPECT_EQ(at(probe, c, 17, 12), at(img, c, 17, 12));
  }
  // Without pixels nothing is known of the object but the estimate: the seen square stays, and the margin
  // around the rendering is 10% of the projected diameter (here 4 px).
  const auto blind = bias_probe(img.data(), W, H, rgb, ids, {}, 40);
  EXPECT_EQ(at(blind, 0, 8, 9), 1.0f);
  EXPECT_NEAR(at(blind, 0, 29, 12), 0.2f, 1e-4);  // 4 px right of the rendering: erased
  EXPECT_EQ(at(blind, 0, 30, 12), at(img, 0, 30, 12));
  // An estimate at the camera projects huge: the margin stops at the image (and does not take forever).
  const auto close = bias_probe(img.data(), W, H, rgb, ids, {}, 1e9);
  for (float v : close) EXPECT_TRUE(std::isfinite(v));
  EXPECT_EQ(at(close, 0, 22, 12), 200 / 255.f);
  // A rendering of another size is refused.
  EXPECT_THROW(bias_probe(img.data(), W + 1, H, rgb, ids, seen, 30), std::invalid_argument);
}

TEST(BiasProbe, EverythingErasedFallsBackToTheKeptMean) {
  // An object as large as the image: the pixels far from any kept one take the kept pixels' mean.
  auto img = seen_image();
  cv::Mat rgb(H, W, CV_8UC3, cv::Scalar(0, 0, 0)), ids = cv::Mat::zeros(H, W, CV_16U);
  ProbeRegion seen;
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W - 1; ++x) seen.pixels.emplace_back(float(x), float(y));  // all but the last column
  seen.pixel_radius = 0.4f;  // rounds to 1: the discs reach into the last column as well
  const auto probe = bias_probe(img.data(), W, H, rgb, ids, seen, 10);
  for (float v : probe) EXPECT_TRUE(std::isfinite(v));
  EXPECT_NEAR(at(probe, 1, 20, 14), 0.5f, 1e-6);  // nothing kept at all: mid-grey
}

// A refiner trained for a few steps on a plane (the untrained network returns its input exactly, a trained
// one does not) and an image that is its own rendering of the plane at a known pose (black around).
struct TrainedPlane {
  vk::Device& dev = test::device();
  Renderer renderer{dev};
  Mesh mesh = test::plane(80.f, 6);
  RefinerModel model;
  RefinerObject o;
  std::unique_ptr<RefinerTrainer> trainer;
  Camera cam;
  Object obj;
  RenderOptions opt;
  Frame f;
  cv::Mat bgr;

  TrainedPlane() {
    net::RefinerNetConfig c;
    c.crop = 32, c.width_base = 4, c.hidden = 8;
    model.network = net::refiner_network(c, 9);
    o.obj_id = 1, o.name = mesh.name, o.diameter = mesh.diameter, o.centre = mesh.centre.cast<double>();
    model.objects = {o};
    RefinerTrainConfig cfg;
    cfg.batch = 4, cfg.points = 300;
    cfg.synth.width = 160, cfg.synth.height = 120, cfg.synth.max_objects = 1;
    vk::ops::AdamParams adam;
    adam.lr = 3e-3f;
    trainer = std::make_unique<RefinerTrainer>(dev, renderer, model, std::vector<Mesh>{mesh}, cfg, 7, adam);
    for (int i = 0; i < 6; ++i) trainer->step(i);
    cam = Camera::from_K(Camera{}.K(), 161, 121);
    cam.fx = cam.fy = 150, cam.cx = 80.5, cam.cy = 60.5;
    obj.mesh = refiner().mesh(0);
    obj.R = Eigen::AngleAxisd(0.5, Eigen::Vector3d(1, 0.3, 0).normalized()).toRotationMatrix();
    obj.t = Eigen::Vector3d(15, -8, 600);
    opt.depth = opt.uv = false;
    f = renderer.render(cam, {obj}, opt);
    cv::cvtColor(f.rgb, bgr, cv::COLOR_RGB2BGR);
  }
  Refiner& refiner() { return trainer->refiner(); }
};

TEST(Refiner, BiasProbeCancelsTheNetworksOwnCorrection) {
  TrainedPlane p;
  auto& dev = p.dev;
  auto& renderer = p.renderer;
  Refiner& refiner = p.refiner();
  const RefinerObject& o = p.o;
  const Camera& cam = p.cam;
  const Object& obj = p.obj;
  const RenderOptions& opt = p.opt;
  const Frame& f = p.f;
  const cv::Mat& bgr = p.bgr;

  auto moved = [&](bool probe) {
    refiner.set_bias_probe(probe);
    std::vector<RefineItem> items{{0, 0, cam.K(), obj.R, obj.t}};
    refiner.refine(bgr, items, 1);
    EXPECT_EQ(items[0].iterations_done, 1);
    return std::make_pair(Eigen::AngleAxisd(items[0].R * obj.R.transpose()).angle() * 180 / M_PI,
                          (items[0].t - obj.t).norm());
  };
  const auto [rot_off, t_off] = moved(false);
  const auto [rot_on, t_on] = moved(true);
  EXPECT_TRUE(rot_off > 1e-3 || t_off > 1e-2)
      << "the trained network returned its input: " << rot_off << " deg, " << t_off << " mm";
  EXPECT_LT(rot_on, 1e-5) << "without the probe: " << rot_off << " deg";
  EXPECT_LT(t_on, 1e-4) << "without the probe: " << t_off << " mm";

  // An estimate off the truth: refine() with the probe (each item's part of the image, intrinsics shifted)
  // must give what the definition gives from whole images: the network without the probe on the image and
  // on the whole-image probe, the probe's correction D taken off the real one.
  const Eigen::Matrix3d R0 = Eigen::AngleAxisd(0.08, Eigen::Vector3d(0, 1, 0)).toRotationMatrix() * obj.R;
  const Eigen::Vector3d t0 = obj.t + Eigen::Vector3d(6, -4, 25);
  Object est = obj;
  est.R = R0, est.t = t0;
  const Frame fe = renderer.render(cam, {est}, opt);
  const double pd = 0.5 * (cam.fx + cam.fy) * o.diameter / (R0 * o.centre + t0).z();
  std::vector<float> both(size_t(3) * cam.width * cam.height);
  for (int c = 0; c < 3; ++c)
    for (int y = 0; y < cam.height; ++y)
      for (int x = 0; x < cam.width; ++x)
        both[(size_t(c) * cam.height + y) * cam.width + x] = f.rgb.at<cv::Vec3b>(y, x)[c] / 255.0f;
  const auto probe = bias_probe(both.data(), cam.width, cam.height, fe.rgb, fe.object_id, {}, pd);
  both.insert(both.end(), probe.begin(), probe.end());
  vk::Tensor images(dev, vk::Shape{2, 3, cam.height, cam.width});
  images.upload(both);
  refiner.set_bias_probe(false);
  std::vector<RefineItem> plain{{0, 0, cam.K(), R0, t0}, {0, 1, cam.K(), R0, t0}};
  refiner.refine(images, plain, 1);
  const Eigen::Matrix3d Dr = plain[1].R * R0.transpose();
  const Eigen::Vector3d Dt = plain[1].t - Dr * t0;
  const Eigen::Matrix3d R_want = Dr.transpose() * plain[0].R;
  const Eigen::Vector3d t_want = Dr.transpose() * (plain[0].t - Dt);
  refiner.set_bias_probe(true);
  std::vector<RefineItem> probed{{0, 0, cam.K(), R0, t0}};
  refiner.refine(bgr, probed, 1);
  EXPECT_GT((plain[0].t - t0).norm(), 1e-2);  // the network does move this estimate
  EXPECT_LT((probed[0].R - R_want).cwiseAbs().maxCoeff(), 1e-5);
  EXPECT_LT((probed[0].t - t_want).norm(), 1e-3)
      << "plain " << (plain[0].t - t0).transpose() << ", probed " << (probed[0].t - t0).transpose();
}

TEST(Refiner, RotationRefitFollowsEachIteration) {
  TrainedPlane p;
  Refiner& refiner = p.refiner();
  // Exact correspondences of the plane at the true pose (pixels in the image, OpenCV centres).
  pose::Correspondences corr;
  const Eigen::Matrix3d K = p.cam.K();
  for (size_t i = 0; i < p.mesh.positions.size(); ++i) {
    const Eigen::Vector3d X = p.obj.R * p.mesh.positions[i].cast<double>() + p.obj.t;
    corr.add(
        Eigen::Vector2f(float(K(0, 0) * X.x() / X.z() + K(0, 2)), float(K(1, 1) * X.y() / X.z() + K(1, 2))),
        p.mesh.positions[i]);
  }
  ASSERT_GE(corr.size(), 20u);
  const Eigen::Matrix3d R0 =
      Eigen::AngleAxisd(0.08, Eigen::Vector3d(0, 1, 0.2).normalized()).toRotationMatrix() * p.obj.R;
  // Turned about the true centre: the re-fit needs the centre, which here only the network moves.
  const Eigen::Vector3d t0 = p.obj.R * p.o.centre + p.obj.t - R0 * p.o.centre;
  refiner.set_bias_probe(true);

  // The definition: each iteration of the network, then refit_rotation about the refined centre.
  refiner.set_rotation_refit(false);
  std::vector<RefineItem> want{{0, 0, K, R0, t0}};
  want[0].correspondences = &corr;  // ignored with the re-fit off
  want[0].correspondence_px = 1.5;
  pose::RotationRefitOptions ro;
  ro.huber_px = 1.5, ro.max_residual_px = 5 * 1.5;
  std::vector<RefineItem> plain = want;
  refiner.refine(p.bgr, plain, 2);
  for (int k = 0; k < 2; ++k) {
    refiner.refine(p.bgr, want, 1);
    pose::refit_rotation(corr, K, p.o.centre, want[0].R, want[0].t, ro);
  }
  // Off: the correspondences change nothing (the same as two plain iterations in one call).
  std::vector<RefineItem> none{{0, 0, K, R0, t0}};
  refiner.refine(p.bgr, none, 2);
  EXPECT_LT((plain[0].R - none[0].R).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_LT((plain[0].t - none[0].t).norm(), 1e-6);

  refiner.set_rotation_refit(true);
  std::vector<RefineItem> got{{0, 0, K, R0, t0}};
  got[0].correspondences = &corr;
  got[0].correspondence_px = 1.5;
  RefineTimes times;
  refiner.refine(p.bgr, got, 2, &times);
  EXPECT_EQ(got[0].iterations_done, 2);
  EXPECT_GT(times.refit, 0.0);
  EXPECT_LT((got[0].R - want[0].R).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_LT((got[0].t - want[0].t).norm(), 1e-3);
  // Exact correspondences: the re-fit rotation is near the truth (the refined centre is not exact), far
  // nearer than the network's.
  const double deg_refit = Eigen::AngleAxisd(got[0].R * p.obj.R.transpose()).angle() * 180 / M_PI;
  const double deg_plain = Eigen::AngleAxisd(plain[0].R * p.obj.R.transpose()).angle() * 180 / M_PI;
  EXPECT_LT(deg_refit, 0.5) << "without the re-fit " << deg_plain << " deg";
  EXPECT_LT(deg_refit, 0.25 * deg_plain);
  // A Huber scale that is not positive is refused before any work.
  got = {{0, 0, K, R0, t0}};
  got[0].correspondences = &corr;
  got[0].correspondence_px = 0;
  EXPECT_THROW(refiner.refine(p.bgr, got, 1), std::invalid_argument);
  EXPECT_EQ(got[0].R, R0);
}
