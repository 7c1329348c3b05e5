// Metrics against hand-computed cases, and the k-d tree against brute force.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>

#include "pose/kdtree.h"
#include "pose/metrics.h"

using namespace dpod::pose;

namespace {
Eigen::Matrix3d rot(double deg, const Eigen::Vector3d& axis) {
  return Eigen::AngleAxisd(deg * M_PI / 180, axis.normalized()).toRotationMatrix();
}
const Eigen::Matrix3d I = Eigen::Matrix3d::Identity();
const Eigen::Vector3d O = Eigen::Vector3d::Zero();
}  // namespace

TEST(Metrics, AddOfAPureTranslationIsItsLength) {
  const std::vector<Eigen::Vector3f> pts = {{0, 0, 0}, {10, 0, 0}, {0, 20, 5}};
  EXPECT_NEAR(add_error(I, Eigen::Vector3d(3, 4, 0), I, O, pts), 5.0, 1e-12);
  EXPECT_NEAR(add_error(I, O, I, O, pts), 0.0, 1e-12);
}

TEST(Metrics, AddOfARotationAveragesThePointDisplacements) {
  // 90 deg about z moves (10,0,0) to (0,10,0): 10*sqrt(2); (0,0,7) stays; mean = 10*sqrt(2)/2.
  const std::vector<Eigen::Vector3f> pts = {{10, 0, 0}, {0, 0, 7}};
  EXPECT_NEAR(add_error(rot(90, Eigen::Vector3d::UnitZ()), O, I, O, pts), 10 * std::sqrt(2.0) / 2, 1e-9);
}

TEST(Metrics, AddsIsSmallerForASymmetricObject) {
  // A ring of points symmetric under 180 deg about z: the flipped pose is wrong for ADD (every point moves
  // by its diameter 2r) and exact for ADD-S (each point lands on another model point).
  std::vector<Eigen::Vector3f> ring;
  for (int k = 0; k < 36; ++k) {
    const double a = k * 2 * M_PI / 36;
    ring.emplace_back(float(30 * std::cos(a)), float(30 * std::sin(a)), 0.f);
  }
  const Eigen::Matrix3d flip = rot(180, Eigen::Vector3d::UnitZ());
  const Eigen::Vector3d t(5, -5, 600);
  EXPECT_NEAR(add_error(flip, t, I, t, ring), 60.0, 1e-4);
  EXPECT_NEAR(adds_error(flip, t, I, t, ring), 0.0, 1e-4);
  // Off by 5 deg about z: ADD = chord 2 r sin(2.5 deg); ADD-S sees the nearest ring point, 5 deg is half
  // the 10 deg spacing, so the error is the same chord.
  const double chord = 2 * 30 * std::sin(2.5 * M_PI / 180);
  EXPECT_NEAR(add_error(rot(5, Eigen::Vector3d::UnitZ()), t, I, t, ring), chord, 1e-4);
  EXPECT_NEAR(adds_error(rot(5, Eigen::Vector3d::UnitZ()), t, I, t, ring), chord, 1e-4);
  // A translation along z is seen by both.
  EXPECT_NEAR(adds_error(I, t + Eigen::Vector3d(0, 0, 3), I, t, ring), 3.0, 1e-4);
  // The overload with a prebuilt tree gives the same value.
  const KdTree3 tree(ring);
  EXPECT_DOUBLE_EQ(adds_error(flip, t, I, t, ring, tree), adds_error(flip, t, I, t, ring));
}

TEST(Metrics, RotationErrorInDegrees) {
  EXPECT_NEAR(rotation_error_deg(rot(90, Eigen::Vector3d::UnitX()), I), 90, 1e-9);
  EXPECT_NEAR(rotation_error_deg(rot(180, Eigen::Vector3d(1, 2, 3)), I), 180, 1e-6);
  const Eigen::Matrix3d R = rot(33, Eigen::Vector3d(0, 1, 1));
  EXPECT_NEAR(rotation_error_deg(R * rot(12, Eigen::Vector3d(1, 0, 0)), R), 12, 1e-9);
  // Tiny angles stay exact (acos of the trace would lose them).
  EXPECT_NEAR(rotation_error_deg(rot(1e-4, Eigen::Vector3d::UnitY()), I), 1e-4, 1e-9);
}

TEST(Metrics, TranslationErrorAndCorrectAtTenPercent) {
  EXPECT_NEAR(translation_error_mm(Eigen::Vector3d(3, 4, 100), Eigen::Vector3d(0, 0, 100)), 5, 1e-12);
  EXPECT_TRUE(correct_at(9.99, 100));
  EXPECT_FALSE(correct_at(10.0, 100));
  EXPECT_TRUE(correct_at(19.0, 100, 0.2));
}

TEST(Metrics, ProjectionErrorInPixels) {
  Eigen::Matrix3d K;
  K << 1000, 0, 320, 0, 1000, 240, 0, 0, 1;
  const std::vector<Eigen::Vector3f> pts = {{0, 0, 0}, {10, 10, 0}};
  // 1 mm sideways at 1000 mm depth with f = 1000 px is 1 px for every point.
  EXPECT_NEAR(projection_error_px(I, Eigen::Vector3d(1, 0, 1000), I, Eigen::Vector3d(0, 0, 1000), K, pts),
              1.0, 1e-9);
}

TEST(Metrics, ErrorStatistics) {
  const ErrorStats s = error_stats({4, 1, 3, 2});
  EXPECT_EQ(s.count, 4u);
  EXPECT_DOUBLE_EQ(s.mean, 2.5);
  EXPECT_DOUBLE_EQ(s.median, 2.5);
  EXPECT_NEAR(s.std, std::sqrt(1.25), 1e-12);
  EXPECT_DOUBLE_EQ(s.max, 4);
  EXPECT_DOUBLE_EQ(error_stats({5, 1, 3}).median, 3);
  EXPECT_EQ(error_stats({}).count, 0u);
}

TEST(Metrics, CorrespondenceErrorStatistics) {
  const std::vector<Eigen::Vector3f> truth = {{0, 0, 0}, {1, 1, 1}, {5, 5, 5}};
  const std::vector<Eigen::Vector3f> pred = {{3, 4, 0}, {1, 1, 1}, {5, 5, 6}};  // errors 5, 0, 1
  const ErrorStats s = correspondence_error_stats(pred, truth);
  EXPECT_DOUBLE_EQ(s.mean, 2);
  EXPECT_DOUBLE_EQ(s.median, 1);
  EXPECT_NEAR(s.std, std::sqrt((9 + 4 + 1) / 3.0), 1e-12);
  EXPECT_THROW(correspondence_error_stats(pred, {truth[0]}), std::invalid_argument);
}

TEST(KdTree3, MatchesBruteForce) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<float> u(-50, 50);
  std::vector<Eigen::Vector3f> pts(3000);
  for (auto& p : pts) p = Eigen::Vector3f(u(rng), u(rng), 0.2f * u(rng));  // flattened: uneven extents
  const KdTree3 tree(pts);
  for (int q = 0; q < 500; ++q) {
    const Eigen::Vector3f x(1.3f * u(rng), 1.3f * u(rng), u(rng));
    int best = 0;
    for (int i = 1; i < int(pts.size()); ++i)
      if ((pts[i] - x).squaredNorm() < (pts[best] - x).squaredNorm()) best = i;
    const auto hit = tree.nearest(x);
    EXPECT_FLOAT_EQ(hit.distance2, (pts[best] - x).squaredNorm());
    EXPECT_FLOAT_EQ((pts[hit.index] - x).squaredNorm(), hit.distance2);
  }
  EXPECT_EQ(KdTree3().nearest(Eigen::Vector3f::Zero()).index, -1);
}
