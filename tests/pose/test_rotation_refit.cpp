// The rotation re-fit about a fixed centre (pose/rotation_refit.h): on synthetic correspondences with a known
// pose, noise and outliers; its result checked as a minimum of its own cost by central finite differences in
// double precision; the centre held exactly; and the inputs that must leave the pose alone.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <stdexcept>

#include "pose/metrics.h"
#include "pose/rotation_refit.h"
#include "pose/synthetic.h"

using namespace dpod::pose;

namespace {

// The scene's pose turned by `deg` about a random axis through the camera-frame point X = R centre + t.
void turn_about_centre(const SyntheticScene& s, const Eigen::Vector3d& centre, double deg, uint64_t seed,
                       Eigen::Matrix3d& R, Eigen::Vector3d& t) {
  const Eigen::Vector3d axis = random_rotation(seed).col(0);
  const Eigen::Vector3d X = s.R * centre + s.t;
  R = Eigen::AngleAxisd(deg * M_PI / 180, axis).toRotationMatrix() * s.R;
  t = X - R * centre;
}

SyntheticScene scene(double noise_px, double outliers, int points, uint64_t seed) {
  SyntheticOptions o;
  o.points = points, o.noise_px = noise_px, o.outlier_fraction = outliers, o.seed = seed;
  o.diameter_mm = 140, o.distance_mm = 550;
  return make_synthetic_scene(o);
}

}  // namespace

TEST(RotationRefit, RecoversTheRotationAboutAFixedCentre) {
  const Eigen::Vector3d centre(7, -4, 3);  // not the origin: the turn must be about this point
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    const SyntheticScene s = scene(0.7, 0.3, 777, seed);
    Eigen::Matrix3d R;
    Eigen::Vector3d t;
    turn_about_centre(s, centre, 9.0, seed + 10, R, t);
    const Eigen::Vector3d X = R * centre + t;
    RotationRefitOptions o;
    o.huber_px = 1.5, o.max_residual_px = 8;
    const RotationRefitResult r = refit_rotation(s.correspondences, s.K, centre, R, t, o);
    ASSERT_TRUE(r.changed);
    EXPECT_LT(rotation_error_deg(R, s.R), 0.3) << "seed " << seed;
    EXPECT_LT((R * centre + t - X).norm(), 1e-9);  // the centre did not move
    EXPECT_NEAR((R.transpose() * R - Eigen::Matrix3d::Identity()).norm(), 0, 1e-12);
    EXPECT_GT(R.determinant(), 0);
    EXPECT_LT(r.cost_after, r.cost_before);
    EXPECT_NEAR(r.cost_after, rotation_refit_cost(s.correspondences, s.K, R, t, o), 1e-9 * r.cost_after);
    // Most of the 70% inliers are used, and not many of the outliers (uniform in the object's box).
    EXPECT_GT(r.used, int(0.7 * 777 * 0.95));
    EXPECT_LT(r.used, int(0.7 * 777 + 0.3 * 777 * 0.5));
  }
}

TEST(RotationRefit, ResultIsAMinimumOfItsCostByFiniteDifferences) {
  const SyntheticScene s = scene(1.3, 0.2, 501, 21);
  const Eigen::Vector3d centre(-3, 11, 2);
  Eigen::Matrix3d R;
  Eigen::Vector3d t;
  turn_about_centre(s, centre, 5.0, 33, R, t);
  RotationRefitOptions o;
  o.iterations = 50;
  const Eigen::Vector3d X = R * centre + t;
  // The central-difference gradient of the cost w.r.t. a turn exp([w]x) Rb about X.
  auto cost = [&](const Eigen::Matrix3d& Rb, const Eigen::Vector3d& w) {
    const Eigen::Matrix3d Rw =
        w.norm() > 0 ? Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix() * Rb : Rb;
    return rotation_refit_cost(s.correspondences, s.K, Rw, X - Rw * centre, o);
  };
  auto gradient = [&](const Eigen::Matrix3d& Rb) {
    const double h = 1e-6;  // rad: residuals move by ~1e-4 px
    Eigen::Vector3d g;
    for (int k = 0; k < 3; ++k)
      g[k] = (cost(Rb, h * Eigen::Vector3d::Unit(k)) - cost(Rb, -h * Eigen::Vector3d::Unit(k))) / (2 * h);
    return g;
  };
  const Eigen::Vector3d g_start = gradient(R);
  refit_rotation(s.correspondences, s.K, centre, R, t, o);
  EXPECT_LT((R * centre + t - X).norm(), 1e-9);
  const Eigen::Vector3d g_end = gradient(R);
  EXPECT_LT(g_end.norm(), 1e-4 * g_start.norm())
      << "start " << g_start.transpose() << ", end " << g_end.transpose();
  const double c = cost(R, Eigen::Vector3d::Zero());
  for (int k = 0; k < 3; ++k)
    for (double sign : {-1.0, 1.0}) EXPECT_GE(cost(R, sign * 1e-3 * Eigen::Vector3d::Unit(k)), c);
}

TEST(RotationRefit, OutliersDoNotPullTheFit) {
  const Eigen::Vector3d centre(0, 0, 0);
  double err[2];
  for (int k = 0; k < 2; ++k) {
    const SyntheticScene s = scene(0.5, k ? 0.45 : 0.0, 900, 5);
    Eigen::Matrix3d R;
    Eigen::Vector3d t;
    turn_about_centre(s, centre, 6.0, 8, R, t);
    refit_rotation(s.correspondences, s.K, centre, R, t);
    err[k] = rotation_error_deg(R, s.R);
  }
  EXPECT_LT(err[0], 0.15);
  EXPECT_LT(err[1], 0.3) << "without outliers " << err[0] << " deg";
}

TEST(RotationRefit, LeavesThePoseWhenItCannotFit) {
  const SyntheticScene s = scene(0.0, 0.0, 5, 3);  // 5 correspondences: fewer than min_correspondences
  Eigen::Matrix3d R = s.R;
  Eigen::Vector3d t = s.t + Eigen::Vector3d(1, 2, 3);
  const Eigen::Matrix3d R0 = R;
  const Eigen::Vector3d t0 = t;
  EXPECT_FALSE(refit_rotation(s.correspondences, s.K, Eigen::Vector3d::Zero(), R, t).changed);
  EXPECT_EQ(R, R0);
  EXPECT_EQ(t, t0);
  // All points behind the camera.
  const SyntheticScene big = scene(0.0, 0.0, 60, 4);
  Eigen::Vector3d behind = -big.t;
  R = big.R;
  EXPECT_FALSE(refit_rotation(big.correspondences, big.K, Eigen::Vector3d::Zero(), R, behind).changed);
  EXPECT_EQ(R, big.R);
  // An empty set and bad options.
  EXPECT_FALSE(refit_rotation(Correspondences{}, s.K, Eigen::Vector3d::Zero(), R, t).changed);
  RotationRefitOptions bad;
  bad.huber_px = 0;
  EXPECT_THROW(refit_rotation(s.correspondences, s.K, Eigen::Vector3d::Zero(), R, t, bad),
               std::invalid_argument);
  bad.huber_px = 3, bad.max_residual_px = 2;
  EXPECT_THROW(rotation_refit_cost(s.correspondences, s.K, R, t, bad), std::invalid_argument);
}
