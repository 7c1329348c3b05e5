// RANSAC-PnP on synthetic correspondences with a known pose, its minimal solver, and the degenerate inputs
// that must give "no pose".
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>

#include "pose/metrics.h"
#include "pose/ransac_pnp.h"
#include "pose/synthetic.h"

using namespace dpod::pose;

TEST(Quartic, FindsAllFourRealRoots) {
  // (x - 1)(x - 2)(x + 3)(x - 0.5) = x^4 - 0.5 x^3 - 7 x^2 + 9.5 x - 3
  std::array<double, 4> r;
  const int n = solve_quartic_real({-3.0, 9.5, -7.0, -0.5, 1.0}, r);
  ASSERT_EQ(n, 4);
  std::sort(r.begin(), r.end());
  EXPECT_NEAR(r[0], -3, 1e-9);
  EXPECT_NEAR(r[1], 0.5, 1e-9);
  EXPECT_NEAR(r[2], 1, 1e-9);
  EXPECT_NEAR(r[3], 2, 1e-9);
}

TEST(Quartic, TwoRealRootsAndAComplexPair) {
  // (x^2 + 1)(x - 4)(x + 0.25) = x^4 - 3.75 x^3 + 0 x^2 - 3.75 x - 1
  std::array<double, 4> r;
  const int n = solve_quartic_real({-1.0, -3.75, 0.0, -3.75, 1.0}, r);
  ASSERT_EQ(n, 2);
  if (r[0] > r[1]) std::swap(r[0], r[1]);
  EXPECT_NEAR(r[0], -0.25, 1e-9);
  EXPECT_NEAR(r[1], 4, 1e-9);
}

TEST(P3P, OneSolutionIsTheTruePose) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-60, 60);
  int found = 0;
  const int trials = 200;
  for (int trial = 0; trial < trials; ++trial) {
    const Eigen::Matrix3d R = random_rotation(trial + 100);
    const Eigen::Vector3d t(u(rng), u(rng), 600 + 5 * u(rng));
    std::array<Eigen::Vector3d, 3> pts, rays;
    for (int k = 0; k < 3; ++k) {
      pts[k] = Eigen::Vector3d(u(rng), u(rng), u(rng));
      rays[k] = (R * pts[k] + t).normalized();
    }
    std::array<PoseHypothesis, 4> sols;
    const int n = solve_p3p(rays, pts, sols);
    ASSERT_LE(n, 4);
    bool ok = false;
    for (int k = 0; k < n; ++k) {
      ok = ok || (rotation_error_deg(sols[k].R, R) < 1e-4 && (sols[k].t - t).norm() < 1e-3);
      EXPECT_NEAR((sols[k].R.transpose() * sols[k].R - Eigen::Matrix3d::Identity()).norm(), 0, 1e-9);
      EXPECT_GT(sols[k].R.determinant(), 0);
    }
    found += ok;
  }
  // Random triangles include a few near-singular configurations; essentially all must be solved.
  EXPECT_GE(found, trials - 2);
}

TEST(P3P, CollinearPointsGiveNoSolution) {
  std::array<Eigen::Vector3d, 3> pts = {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(10, 10, 10),
                                        Eigen::Vector3d(30, 30, 30)};
  std::array<Eigen::Vector3d, 3> rays;
  for (int k = 0; k < 3; ++k) rays[k] = (pts[k] + Eigen::Vector3d(0, 0, 500)).normalized();
  std::array<PoseHypothesis, 4> sols;
  EXPECT_EQ(solve_p3p(rays, pts, sols), 0);
}

TEST(RansacPnp, CleanDataRecoversThePose) {
  SyntheticOptions o;
  o.points = 500;
  o.noise_px = 0;
  o.outlier_fraction = 0;
  for (uint64_t seed = 1; seed <= 10; ++seed) {
    o.seed = seed;
    const SyntheticScene s = make_synthetic_scene(o);
    const auto r = ransac_pnp(s.correspondences, s.K);
    ASSERT_TRUE(r.has_value()) << "seed " << seed;
    EXPECT_LT(rotation_error_deg(r->R, s.R), 0.1) << "seed " << seed;
    EXPECT_LT(translation_error_mm(r->t, s.t), 1.0) << "seed " << seed;
    EXPECT_EQ(r->inliers, o.points);
    EXPECT_DOUBLE_EQ(r->confidence, 1.0);
    EXPECT_LT(r->iterations, 10) << "all-inlier data should stop adaptively after a few samples";
  }
}

TEST(RansacPnp, RobustToThirtyPercentOutliersAndNoise) {
  SyntheticOptions o;
  o.points = 2000;
  o.noise_px = 1.0;
  o.outlier_fraction = 0.3;
  for (uint64_t seed = 1; seed <= 10; ++seed) {
    o.seed = seed;
    const SyntheticScene s = make_synthetic_scene(o);
    const auto r = ransac_pnp(s.correspondences, s.K);
    ASSERT_TRUE(r.has_value()) << "seed " << seed;
    EXPECT_LT(rotation_error_deg(r->R, s.R), 1.0) << "seed " << seed;
    EXPECT_LT(translation_error_mm(r->t, s.t), 10.0) << "seed " << seed;
    EXPECT_TRUE(correct_at(add_error(r->R, r->t, s.R, s.t, s.model), o.diameter_mm));
    // Outliers inside the bounding box land within 1 px only by chance.
    int outliers_taken = 0;
    for (int i = 0; i < o.points; ++i) outliers_taken += r->inlier_mask[i] && s.outlier[i];
    EXPECT_LT(outliers_taken, 0.02 * r->inliers) << "seed " << seed;
    EXPECT_GT(r->confidence, 0.15);
    EXPECT_LE(r->confidence, 0.7);
    EXPECT_EQ(r->iterations, 150) << "at this inlier ratio the adaptive stop must not cut the 150 samples";
  }
}

TEST(RansacPnp, TooFewPointsGiveNoPose) {
  SyntheticOptions o;
  o.points = 3;
  o.noise_px = 0;
  o.outlier_fraction = 0;
  const SyntheticScene s = make_synthetic_scene(o);
  EXPECT_FALSE(ransac_pnp(s.correspondences, s.K).has_value());
  Correspondences empty;
  EXPECT_FALSE(ransac_pnp(empty, s.K).has_value());
  Correspondences broken = make_synthetic_scene({}).correspondences;
  broken.points.pop_back();
  EXPECT_THROW(ransac_pnp(broken, s.K), std::invalid_argument);
}

TEST(RansacPnp, CollinearModelPointsGiveNoPose) {
  const Eigen::Matrix3d K = linemod_camera();
  const Eigen::Matrix3d R = random_rotation(3);
  const Eigen::Vector3d t(10, -20, 700);
  Correspondences c;
  for (int i = 0; i < 200; ++i) {
    const Eigen::Vector3d p = Eigen::Vector3d(1, 2, -0.5) * (i - 100) * 0.4;
    c.add((K * (R * p + t)).hnormalized().cast<float>(), p.cast<float>());
  }
  EXPECT_FALSE(ransac_pnp(c, K).has_value());
  // Nearly collinear (within 1e-4 of the extent) is just as undetermined about the line's axis.
  std::mt19937_64 rng(1);
  std::normal_distribution<double> n01;
  for (auto& p : c.points) p += 0.004f * Eigen::Vector3f(float(n01(rng)), float(n01(rng)), float(n01(rng)));
  EXPECT_FALSE(ransac_pnp(c, K).has_value());
}

TEST(RansacPnp, AllOutliersGiveNoPose) {
  for (int n : {50, 500, 2000}) {
    SyntheticOptions o;
    o.points = n;
    o.noise_px = 1;
    o.outlier_fraction = 1.0;
    o.seed = 7;
    const SyntheticScene s = make_synthetic_scene(o);
    EXPECT_FALSE(ransac_pnp(s.correspondences, s.K).has_value()) << n << " uniform outliers";
    // Shuffled correspondences: every pixel real, every pairing wrong.
    SyntheticScene sh = make_synthetic_scene({n, 0.0, 0.0, 100, 800, 8});
    std::shuffle(sh.correspondences.pixels.begin(), sh.correspondences.pixels.end(), std::mt19937_64(3));
    EXPECT_FALSE(ransac_pnp(sh.correspondences, sh.K).has_value()) << n << " shuffled correspondences";
  }
}

TEST(RansacPnp, SameSeedSameResult) {
  const SyntheticScene s = make_synthetic_scene({});
  const auto a = ransac_pnp(s.correspondences, s.K), b = ransac_pnp(s.correspondences, s.K);
  ASSERT_TRUE(a && b);
  EXPECT_EQ(a->R, b->R);
  EXPECT_EQ(a->inliers, b->inliers);
}

TEST(RefinePoseLm, ConvergesFromAPerturbedStart) {
  SyntheticOptions o;
  o.points = 300;
  o.noise_px = 0;
  o.outlier_fraction = 0;
  const SyntheticScene s = make_synthetic_scene(o);
  PoseHypothesis h{Eigen::AngleAxisd(0.05, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix() * s.R,
                   s.t + Eigen::Vector3d(5, -4, 20)};
  const double rms = refine_pose_lm(s.correspondences, {}, s.K, h, 30);
  EXPECT_LT(rms, 1e-3);
  EXPECT_LT(rotation_error_deg(h.R, s.R), 1e-3);
  EXPECT_LT(translation_error_mm(h.t, s.t), 1e-2);
}

// The inlier threshold at its edge: at 2 px, correspondences 1.9 px off the true projection are inliers
// and 2.1 px off are not (a threshold compared unsquared against squared errors, say, fails this).
TEST(RansacPnp, InlierThresholdIsInPixelsAtItsEdge) {
  Eigen::Matrix3d K;
  K << 572.4, 0, 325.3, 0, 573.6, 242.0, 0, 0, 1;
  const Eigen::Matrix3d R = random_rotation(7);
  const Eigen::Vector3d t(20, -15, 700);
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-50, 50);
  auto project = [&](const Eigen::Vector3d& p) {
    const Eigen::Vector3d c = K * (R * p + t);
    return Eigen::Vector2d(c.x() / c.z(), c.y() / c.z());
  };
  Correspondences c;
  for (int i = 0; i < 400; ++i) {  // exact: they fix the pose
    const Eigen::Vector3d p(u(rng), u(rng), u(rng));
    c.add(project(p).cast<float>(), p.cast<float>());
  }
  std::vector<std::pair<size_t, double>> probes;  // index, offset (px)
  for (int i = 0; i < 24; ++i) {
    const Eigen::Vector3d p(u(rng), u(rng), u(rng));
    const double off = i % 2 ? 2.1 : 1.9, angle = 0.7 * i;
    // In opposite directions by pairs, so that the refinement is not pulled towards them.
    const Eigen::Vector2d d = (i / 2 % 2 ? -1.0 : 1.0) * off * Eigen::Vector2d(std::cos(angle), std::sin(angle));
    probes.emplace_back(c.size(), off);
    c.add((project(p) + d).cast<float>(), p.cast<float>());
  }
  RansacPnpOptions o;
  o.threshold_px = 2.0;
  const auto r = ransac_pnp(c, K, o);
  ASSERT_TRUE(r.has_value());
  EXPECT_LT(rotation_error_deg(r->R, R), 0.05);
  for (const auto& [i, off] : probes) EXPECT_EQ(r->inlier_mask[i] != 0, off < 2.0) << "offset " << off << " px";
  EXPECT_EQ(r->inliers, 400 + 12);
}
