// Pose error metrics as pure functions of poses, camera and model points, after bop_toolkit's
// pose_error.py: ADD (Hinterstoisser 2012), ADD-S / ADI for symmetric objects, rotation and translation
// errors, the 2D projection error, the "correct at 10% of the diameter" decision, and statistics of
// per-pixel correspondence errors (how far a decoded 3D point is from the true surface point).
// Lengths in mm, angles in degrees.
#pragma once
#include <Eigen/Core>
#include <vector>

#include "pose/kdtree.h"

namespace dpod::pose {

// Mean distance between the model points under the estimated and the true pose.
double add_error(const Eigen::Matrix3d& R_est, const Eigen::Vector3d& t_est, const Eigen::Matrix3d& R_gt,
                 const Eigen::Vector3d& t_gt, const std::vector<Eigen::Vector3f>& points);

// ADD-S: mean over the true-pose points of the distance to the nearest estimated-pose point. Builds a k-d
// tree over `points`; the overload taking `tree` (built once over the same points) avoids that per call.
double adds_error(const Eigen::Matrix3d& R_est, const Eigen::Vector3d& t_est, const Eigen::Matrix3d& R_gt,
                  const Eigen::Vector3d& t_gt, const std::vector<Eigen::Vector3f>& points);
double adds_error(const Eigen::Matrix3d& R_est, const Eigen::Vector3d& t_est, const Eigen::Matrix3d& R_gt,
                  const Eigen::Vector3d& t_gt, const std::vector<Eigen::Vector3f>& points,
                  const KdTree3& tree);

// Mean 2D distance (px) between the projections of the model points under the two poses.
double projection_error_px(const Eigen::Matrix3d& R_est, const Eigen::Vector3d& t_est,
                           const Eigen::Matrix3d& R_gt, const Eigen::Vector3d& t_gt, const Eigen::Matrix3d& K,
                           const std::vector<Eigen::Vector3f>& points);

// Angle of R_est^T R_gt in degrees, in [0, 180].
double rotation_error_deg(const Eigen::Matrix3d& R_est, const Eigen::Matrix3d& R_gt);
// |t_est - t_gt| in mm.
double translation_error_mm(const Eigen::Vector3d& t_est, const Eigen::Vector3d& t_gt);

// The LineMOD criterion: an ADD (or ADD-S) error below `fraction` of the object diameter.
inline bool correct_at(double error_mm, double diameter_mm, double fraction = 0.1) {
  return error_mm < fraction * diameter_mm;
}

struct ErrorStats {
  size_t count = 0;
  double mean = 0, median = 0, std = 0, max = 0;  // std: population standard deviation
};
ErrorStats error_stats(std::vector<double> values);

// Per-correspondence 3D error |predicted[i] - truth[i]| (mm) and its statistics.
ErrorStats correspondence_error_stats(const std::vector<Eigen::Vector3f>& predicted,
                                      const std::vector<Eigen::Vector3f>& truth);

}  // namespace dpod::pose
