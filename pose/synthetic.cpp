#include "pose/synthetic.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <numeric>
#include <random>

namespace dpod::pose {

Eigen::Matrix3d linemod_camera() {
  Eigen::Matrix3d K;
  K << 572.4114, 0, 325.2611, 0, 573.57043, 242.04899, 0, 0, 1;
  return K;
}

Eigen::Matrix3d random_rotation(uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01;
  Eigen::Quaterniond q(n01(rng), n01(rng), n01(rng), n01(rng));
  q.normalize();
  return q.toRotationMatrix();
}

SyntheticScene make_synthetic_scene(const SyntheticOptions& o, const Eigen::Matrix3d& K) {
  SyntheticScene s;
  s.K = K;
  std::mt19937_64 rng(o.seed * 0x2545F4914F6CDD1Dull + 17);
  std::normal_distribution<double> n01;
  std::uniform_real_distribution<double> u01(-1, 1);
  s.R = random_rotation(rng());
  const double lateral = o.distance_mm / 8;
  s.t = Eigen::Vector3d(lateral * u01(rng), lateral * u01(rng), o.distance_mm);
  // An ellipsoid with axes 1 : 0.7 : 0.5 of the diameter: not a sphere, so no pose ambiguity.
  const Eigen::Vector3d axes = 0.5 * o.diameter_mm * Eigen::Vector3d(1.0, 0.7, 0.5);
  s.model.resize(o.points);
  for (auto& p : s.model) {
    const Eigen::Vector3d d = Eigen::Vector3d(n01(rng), n01(rng), n01(rng)).normalized();
    p = d.cwiseProduct(axes).cast<float>();
  }
  s.correspondences.points = s.model;
  s.correspondences.pixels.resize(o.points);
  for (int i = 0; i < o.points; ++i) {
    const Eigen::Vector3d pc = s.R * s.model[i].cast<double>() + s.t;
    s.correspondences.pixels[i] = (K * pc).hnormalized().cast<float>();
  }
  perturb_correspondences(s.correspondences, o.noise_px, o.outlier_fraction, rng(), &s.outlier);
  return s;
}

void perturb_correspondences(Correspondences& c, double noise_px, double outlier_fraction, uint64_t seed,
                             std::vector<uint8_t>* outlier) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, noise_px > 0 ? noise_px : 1.0);
  const size_t n = c.size();
  if (outlier) outlier->assign(n, 0);
  if (n == 0) return;
  Eigen::Vector2f lo = c.pixels[0], hi = c.pixels[0];
  for (const auto& p : c.pixels) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  if (noise_px > 0)
    for (auto& p : c.pixels) p += Eigen::Vector2f(float(noise(rng)), float(noise(rng)));
  std::vector<size_t> order(n);
  std::iota(order.begin(), order.end(), size_t(0));
  std::shuffle(order.begin(), order.end(), rng);
  const size_t n_out = std::min(n, size_t(std::lround(outlier_fraction * n)));
  std::uniform_real_distribution<float> ux(lo.x(), hi.x()), uy(lo.y(), hi.y());
  for (size_t k = 0; k < n_out; ++k) {
    c.pixels[order[k]] = Eigen::Vector2f(ux(rng), uy(rng));
    if (outlier) (*outlier)[order[k]] = 1;
  }
}

}  // namespace dpod::pose
