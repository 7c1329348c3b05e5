#include "pose/rotation_refit.h"

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <cmath>
#include <stdexcept>

namespace dpod::pose {
namespace {

// Huber's cost of a residual norm r (px), constant beyond `m` (truncated: an outlier has no gradient).
double huber(double r, double d, double m) {
  r = std::min(r, m);
  return r <= d ? 0.5 * r * r : d * (r - 0.5 * d);
}

struct Projection {
  Eigen::Vector2d px;
  Eigen::Matrix<double, 2, 3> J;  // d px / d camera-frame point
  bool in_front = false;
};

Projection project(const Eigen::Matrix3d& K, const Eigen::Vector3d& P) {
  Projection p;
  p.in_front = P.z() > 0;
  if (!p.in_front) return p;
  const double fx = K(0, 0), sk = K(0, 1), cx = K(0, 2), fy = K(1, 1), cy = K(1, 2);
  const double iz = 1.0 / P.z(), x = P.x() * iz, y = P.y() * iz;
  p.px = {fx * x + sk * y + cx, fy * y + cy};
  p.J << fx * iz, sk * iz, -(fx * x + sk * y) * iz, 0, fy * iz, -fy * y * iz;
  return p;
}

void check(const RotationRefitOptions& o) {
  if (!(o.huber_px > 0) || !(o.max_residual_px >= o.huber_px) || o.iterations < 0)
    throw std::invalid_argument(
        "refit_rotation: needs huber_px > 0, max_residual_px >= huber_px and iterations >= 0");
}

}  // namespace

double rotation_refit_cost(const Correspondences& c, const Eigen::Matrix3d& K, const Eigen::Matrix3d& R,
                           const Eigen::Vector3d& t, const RotationRefitOptions& o) {
  check(o);
  double cost = 0;
  for (size_t i = 0; i < c.size(); ++i) {
    const Projection p = project(K, R * c.points[i].cast<double>() + t);
    const double r = p.in_front ? (p.px - c.pixels[i].cast<double>()).norm() : o.max_residual_px;
    cost += huber(r, o.huber_px, o.max_residual_px);
  }
  return cost;
}

RotationRefitResult refit_rotation(const Correspondences& c, const Eigen::Matrix3d& K,
                                   const Eigen::Vector3d& centre, Eigen::Matrix3d& R, Eigen::Vector3d& t,
                                   const RotationRefitOptions& o) {
  check(o);
  RotationRefitResult res;
  const Eigen::Vector3d X = R * centre + t;  // held fixed
  auto translation = [&](const Eigen::Matrix3d& Rn) { return Eigen::Vector3d(X - Rn * centre); };
  Eigen::Matrix3d cur = R;
  double cost = rotation_refit_cost(c, K, cur, t, o);
  res.cost_before = res.cost_after = cost;
  for (int it = 0; it < o.iterations; ++it) {
    // Normal equations of the reweighted problem; the rotation is perturbed as exp([w]x) cur, so a model
    // point's camera position X + exp([w]x) q (q = cur (p - centre)) moves by -[q]x w.
    Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
    Eigen::Vector3d g = Eigen::Vector3d::Zero();
    int used = 0;
    for (size_t i = 0; i < c.size(); ++i) {
      const Eigen::Vector3d q = cur * (c.points[i].cast<double>() - centre);
      const Projection p = project(K, X + q);
      if (!p.in_front) continue;
      const Eigen::Vector2d e = p.px - c.pixels[i].cast<double>();
      const double r = e.norm();
      if (r > o.max_residual_px) continue;
      ++used;
      const double w = r <= o.huber_px ? 1.0 : o.huber_px / r;
      Eigen::Matrix3d qx;
      qx << 0, -q.z(), q.y(), q.z(), 0, -q.x(), -q.y(), q.x(), 0;
      const Eigen::Matrix<double, 2, 3> J = -p.J * qx;
      H += w * J.transpose() * J;
      g += w * J.transpose() * e;
    }
    if (it == 0) res.used = used;
    if (used < o.min_correspondences) break;
    Eigen::Vector3d step = -H.ldlt().solve(g);
    if (!step.allFinite()) break;
    bool accepted = false;
    for (int halving = 0; halving < 8 && !accepted; ++halving, step *= 0.5) {
      const double a = step.norm();
      if (!(a > 1e-12)) break;
      const Eigen::Matrix3d Rn = Eigen::AngleAxisd(a, step / a).toRotationMatrix() * cur;
      const double cn = rotation_refit_cost(c, K, Rn, translation(Rn), o);
      if (cn < cost) cur = Rn, cost = cn, accepted = true;
    }
    if (!accepted) break;
    res.iterations = it + 1;
  }
  if (res.iterations == 0) return res;
  // Re-orthonormalise: many small products drift from SO(3) by rounding.
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(cur, Eigen::ComputeFullU | Eigen::ComputeFullV);
  R = svd.matrixU() * svd.matrixV().transpose();
  t = translation(R);
  res.changed = true;
  res.cost_after = rotation_refit_cost(c, K, R, t, o);
  res.used = 0;
  for (size_t i = 0; i < c.size(); ++i) {
    const Projection p = project(K, R * c.points[i].cast<double>() + t);
    res.used += p.in_front && (p.px - c.pixels[i].cast<double>()).norm() <= o.max_residual_px;
  }
  return res;
}

}  // namespace dpod::pose
