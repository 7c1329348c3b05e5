#include "pose/metrics.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <stdexcept>

namespace dpod::pose {

double add_error(const Eigen::Matrix3d& R_est, const Eigen::Vector3d& t_est, const Eigen::Matrix3d& R_gt,
                 const Eigen::Vector3d& t_gt, const std::vector<Eigen::Vector3f>& points) {
  if (points.empty()) return 0;
  double sum = 0;
  for (const auto& p : points) {
    const Eigen::Vector3d q = p.cast<double>();
    sum += ((R_est * q + t_est) - (R_gt * q + t_gt)).norm();
  }
  return sum / points.size();
}

double adds_error(const Eigen::Matrix3d& R_est, const Eigen::Vector3d& t_est, const Eigen::Matrix3d& R_gt,
                  const Eigen::Vector3d& t_gt, const std::vector<Eigen::Vector3f>& points,
                  const KdTree3& tree) {
  if (points.empty()) return 0;
  if (tree.size() != points.size()) throw std::invalid_argument("adds_error: tree is not over these points");
  // Distances are invariant under the rigid motion, so instead of transforming the model by the estimate
  // (and rebuilding the tree) each true-pose point is taken into the estimate's model frame.
  const Eigen::Matrix3d Rt = R_est.transpose();
  double sum = 0;
  for (const auto& p : points) {
    const Eigen::Vector3d q = Rt * (R_gt * p.cast<double>() + t_gt - t_est);
    sum += std::sqrt(double(tree.nearest(q.cast<float>()).distance2));
  }
  return sum / points.size();
}

double adds_error(const Eigen::Matrix3d& R_est, const Eigen::Vector3d& t_est, const Eigen::Matrix3d& R_gt,
                  const Eigen::Vector3d& t_gt, const std::vector<Eigen::Vector3f>& points) {
  return adds_error(R_est, t_est, R_gt, t_gt, points, KdTree3(points));
}

double projection_error_px(const Eigen::Matrix3d& R_est, const Eigen::Vector3d& t_est,
                           const Eigen::Matrix3d& R_gt, const Eigen::Vector3d& t_gt, const Eigen::Matrix3d& K,
                           const std::vector<Eigen::Vector3f>& points) {
  if (points.empty()) return 0;
  double sum = 0;
  for (const auto& p : points) {
    const Eigen::Vector3d q = p.cast<double>();
    const Eigen::Vector3d a = K * (R_est * q + t_est), b = K * (R_gt * q + t_gt);
    sum += (a.hnormalized() - b.hnormalized()).norm();
  }
  return sum / points.size();
}

double rotation_error_deg(const Eigen::Matrix3d& R_est, const Eigen::Matrix3d& R_gt) {
  // acos loses precision near 0 (a 1e-4 deg error would read as ~0.1 deg); atan2 of the skew part and the
  // trace part of the relative rotation does not.
  const Eigen::Matrix3d D = R_est.transpose() * R_gt;
  const Eigen::Vector3d w(D(2, 1) - D(1, 2), D(0, 2) - D(2, 0), D(1, 0) - D(0, 1));
  const double angle = std::atan2(0.5 * w.norm(), 0.5 * (D.trace() - 1));
  return angle * 180.0 / M_PI;
}

double translation_error_mm(const Eigen::Vector3d& t_est, const Eigen::Vector3d& t_gt) {
  return (t_est - t_gt).norm();
}

ErrorStats error_stats(std::vector<double> values) {
  ErrorStats s;
  s.count = values.size();
  if (values.empty()) return s;
  const double n = double(values.size());
  s.mean = std::accumulate(values.begin(), values.end(), 0.0) / n;
  double var = 0;
  for (double v : values) var += (v - s.mean) * (v - s.mean);
  s.std = std::sqrt(var / n);
  s.max = *std::max_element(values.begin(), values.end());
  const size_t mid = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + mid, values.end());
  s.median = values[mid];
  if (values.size() % 2 == 0)
    s.median = 0.5 * (s.median + *std::max_element(values.begin(), values.begin() + mid));
  return s;
}

ErrorStats correspondence_error_stats(const std::vector<Eigen::Vector3f>& predicted,
                                      const std::vector<Eigen::Vector3f>& truth) {
  if (predicted.size() != truth.size())
    throw std::invalid_argument("correspondence_error_stats: predicted and truth differ in length");
  std::vector<double> e(predicted.size());
  for (size_t i = 0; i < e.size(); ++i) e[i] = (predicted[i] - truth[i]).cast<double>().norm();
  return error_stats(std::move(e));
}

}  // namespace dpod::pose
