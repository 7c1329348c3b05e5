// The refiner's host geometry: zero outputs give back the estimate, the crop intrinsics map a point where
// the crop samples it, the L1 ADD / ADD-S loss gradient against central finite differences, and the
// training prior's bounds.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>

#include "pose/metrics.h"
#include "pose/refine_pose.h"

using namespace dpod::pose;

namespace {

Eigen::Matrix3d test_K() {
  Eigen::Matrix3d K;
  K << 572.4, 0, 325.3, 0, 573.6, 242.0, 0, 0, 1;
  return K;
}

std::vector<Eigen::Vector3f> cloud(size_t n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> d(-40, 40);
  std::vector<Eigen::Vector3f> p(n);
  for (auto& x : p) x = Eigen::Vector3f(d(rng), d(rng) * 0.7f, d(rng) * 0.5f) + Eigen::Vector3f(3, -2, 5);
  return p;
}

RefineFrame test_frame(uint64_t seed) {
  std::mt19937_64 rng(seed);
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, -1).normalized()).toRotationMatrix();
  Eigen::Matrix3d R0;
  Eigen::Vector3d t0;
  perturb_pose(R, Eigen::Vector3d(30, -20, 700), Eigen::Vector3d(3, -2, 5), 15, 0.1, rng, R0, t0);
  return refine_frame(R0, t0, Eigen::Vector3d(3, -2, 5), 100, test_K(), 1.5, 64);
}

}  // namespace

TEST(RefinePose, ZeroOutputsReturnTheEstimate) {
  for (auto rotation : {RotationCorrection::kCentreDelta, RotationCorrection::kAbsolute}) {
    RefineFrame f = test_frame(1);
    f.rotation = rotation;
    Eigen::Matrix3d R;
    Eigen::Vector3d t;
    apply_refinement(f, RefineOutputs{}, R, t);
    EXPECT_LT((R - f.R0).cwiseAbs().maxCoeff(), 1e-12) << rotation_correction_name(rotation);
    EXPECT_LT((t - f.t0).cwiseAbs().maxCoeff(), 1e-9) << rotation_correction_name(rotation);
  }
}

TEST(RefinePose, DeltaCorrectionTurnsAboutTheCentreInCameraAxes) {
  // The same outputs turn two differently oriented estimates by the same camera-frame rotation about
  // their centres: what the image shows of a misalignment does not depend on the orientation.
  const double angle = 0.2;
  const Eigen::Vector3d axis = Eigen::Vector3d(0.3, -0.5, 0.8).normalized();
  const double s = std::sin(angle / 2);
  const RefineOutputs out{std::cos(angle / 2) - 1, s * axis.x(), s * axis.y(), s * axis.z(), 0, 0, 0};
  const Eigen::Matrix3d turn = Eigen::AngleAxisd(angle, axis).toRotationMatrix();
  for (uint64_t seed : {11u, 12u}) {
    RefineFrame f = test_frame(seed);
    ASSERT_EQ(f.rotation, RotationCorrection::kCentreDelta);  // the default of new frames
    Eigen::Matrix3d R;
    Eigen::Vector3d t;
    apply_refinement(f, out, R, t);
    EXPECT_LT((R - turn * f.R0).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LT(((R * f.centre + t) - f.X0).norm(), 1e-9);  // the centre stays
    // The absolute correction with the same outputs is a different rotation.
    f.rotation = RotationCorrection::kAbsolute;
    apply_refinement(f, out, R, t);
    EXPECT_GT((R - turn * f.R0).cwiseAbs().maxCoeff(), 1e-2);
  }
  EXPECT_EQ(rotation_correction_from("delta"), RotationCorrection::kCentreDelta);
  EXPECT_EQ(rotation_correction_from("absolute"), RotationCorrection::kAbsolute);
  EXPECT_THROW(rotation_correction_from("euler"), std::runtime_error);
}

TEST(RefinePose, QuaternionRoundTrip) {
  const Eigen::Matrix3d R =
      Eigen::AngleAxisd(2.9, Eigen::Vector3d(-1, 0.3, 0.2).normalized()).toRotationMatrix();
  const Eigen::Vector4d q = quaternion_of(R);
  EXPECT_GE(q[0], 0);
  EXPECT_NEAR(q.norm(), 1, 1e-12);
  EXPECT_LT((rotation_of(q) - R).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((rotation_of(3.0 * q) - R).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(RefinePose, CropIntrinsicsMatchTheSampling) {
  const RefineFrame f = test_frame(2);
  const Eigen::Matrix3d Kc = crop_K(f);
  const Eigen::Vector3d X(12, -7, 690);
  const Eigen::Vector3d a = f.K * X, b = Kc * X;
  const Eigen::Vector2d image = a.head<2>() / a.z(), crop = b.head<2>() / b.z();
  // Crop pixel i samples image x0 + i * step.
  EXPECT_NEAR(f.x0 + crop.x() * f.step, image.x(), 1e-9);
  EXPECT_NEAR(f.y0 + crop.y() * f.step, image.y(), 1e-9);
  // The projected centre is the crop's centre.
  const Eigen::Vector3d c = Kc * f.X0;
  EXPECT_NEAR(c.x() / c.z(), 31.5, 1e-9);
  EXPECT_NEAR(c.y() / c.z(), 31.5, 1e-9);
  EXPECT_NEAR(f.side, 1.5 * 0.5 * (572.4 + 573.6) * 100 / f.X0.z(), 1e-9);
}

TEST(RefinePose, LossIsTheL1AddAndItsGradientMatchesFiniteDifferences) {
  const auto points = cloud(300, 3);
  for (int c = 0; c < 4; ++c) {
    const bool symmetric = c % 2;
    RefineFrame f = test_frame(4);
    f.rotation = c < 2 ? RotationCorrection::kCentreDelta : RotationCorrection::kAbsolute;
    const Eigen::Matrix3d R_gt =
        Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, -1).normalized()).toRotationMatrix();
    const Eigen::Vector3d t_gt(30, -20, 700);
    KdTree3 tree(points);
    const KdTree3* tp = symmetric ? &tree : nullptr;
    const RefineOutputs out{0.03, -0.02, 0.05, 0.01, 0.04, -0.03, 0.02};
    RefineOutputs g{};
    const double L = refine_loss(f, out, R_gt, t_gt, points, 100, &g, tp, &points);
    if (!symmetric) {
      // Against a direct evaluation of the mean L1 distance.
      Eigen::Matrix3d R;
      Eigen::Vector3d t;
      apply_refinement(f, out, R, t);
      double s = 0;
      for (const auto& p : points)
        s += ((R * p.cast<double>() + t) - (R_gt * p.cast<double>() + t_gt)).cwiseAbs().sum();
      EXPECT_NEAR(L, s / points.size() / 100, 1e-9);
    }
    for (int k = 0; k < 7; ++k) {
      // The L1 loss has kinks; a step small enough that few points change sign keeps the error small.
      const double h = 1e-6;
      RefineOutputs a = out, b = out;
      a[k] += h, b[k] -= h;
      const double num = (refine_loss(f, a, R_gt, t_gt, points, 100, nullptr, tp, &points) -
                          refine_loss(f, b, R_gt, t_gt, points, 100, nullptr, tp, &points)) /
                         (2 * h);
      EXPECT_NEAR(g[k], num, 1e-3 * std::max(1.0, std::abs(num)))
          << "output " << k << " symmetric " << symmetric << " " << rotation_correction_name(f.rotation);
    }
  }
}

TEST(RefinePose, PriorStaysWithinItsBounds) {
  std::mt19937_64 rng(5);
  const Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  const Eigen::Vector3d t(0, 0, 800), centre(10, 0, 0);
  double max_rot = 0, max_move = 0;
  for (int i = 0; i < 500; ++i) {
    Eigen::Matrix3d R0;
    Eigen::Vector3d t0;
    perturb_pose(R, t, centre, 15, 0.1, rng, R0, t0);
    max_rot = std::max(max_rot, rotation_error_deg(R0, R));
    max_move = std::max(max_move, ((R0 * centre + t0) - (R * centre + t)).norm());
  }
  EXPECT_LE(max_rot, 15 + 1e-9);
  EXPECT_GT(max_rot, 13);
  EXPECT_LE(max_move, 0.1 * (R * centre + t).norm() + 1e-9);
  EXPECT_GT(max_move, 70);
}

TEST(RefinePose, SamplePointsWithoutReplacement) {
  const auto points = cloud(1000, 6);
  std::mt19937_64 rng(7);
  const auto s = sample_points(points, 100, rng);
  ASSERT_EQ(s.size(), 100u);
  EXPECT_EQ(sample_points(points, 5000, rng).size(), 1000u);
}
