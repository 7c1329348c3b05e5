// The rotation of a pose re-fitted to the detector's 2D-3D correspondences with the object's centre held
// fixed in the camera frame. The refiner estimates where the object's centre is (x, y and depth) better
// than PnP does, but its rotation head does not read the image (measured on the demo: the rotation after
// 8 iterations is PnP's within 0.3 degrees), while PnP's rotation shares the error of PnP's depth. Holding
// the refined centre and fitting only the rotation uses each part where it is best: `dpod demo` (8
// iterations) goes from 79.7% / 80.0% to 85.7% / 87.7% correct over its 100-scene sets.
//
// A robust Gauss-Newton on SO(3): Huber weights (scale `huber_px`, the correspondences' own resolution)
// and residuals beyond `max_residual_px` ignored, so that the wrong correspondences RANSAC rejected do not
// pull the fit. Steps that would raise the robust cost are halved, so the cost never increases.
#pragma once
#include <Eigen/Core>

#include "pose/ransac_pnp.h"

namespace dpod::pose {

struct RotationRefitOptions {
  double huber_px = 2.0;          // residuals up to this count squared, beyond it linearly
  double max_residual_px = 10.0;  // residuals beyond this count as a constant: outliers, no pull
  int iterations = 15;            // Gauss-Newton steps at most
  int min_correspondences = 6;    // fewer within max_residual_px: the pose is left as it is
};

struct RotationRefitResult {
  bool changed = false;  // false: too few usable correspondences, or no step lowered the cost
  int used = 0;          // correspondences within max_residual_px at the final rotation
  double cost_before = 0, cost_after = 0;  // the robust cost (px^2), sum over the correspondences
  int iterations = 0;
};

// The robust cost of a pose: sum over the correspondences of Huber(residual) (px^2), residuals beyond
// max_residual_px counted as Huber(max_residual_px); points behind the camera count the same.
double rotation_refit_cost(const Correspondences& c, const Eigen::Matrix3d& K, const Eigen::Matrix3d& R,
                           const Eigen::Vector3d& t, const RotationRefitOptions& options = {});

// Re-fits R in place about the camera-frame point X = R centre + t (centre in the model frame, mm), which
// stays where it is: t becomes X - R centre. K is a pinhole matrix (skew allowed), pixels in its image.
RotationRefitResult refit_rotation(const Correspondences& c, const Eigen::Matrix3d& K,
                                   const Eigen::Vector3d& centre, Eigen::Matrix3d& R, Eigen::Vector3d& t,
                                   const RotationRefitOptions& options = {});

}  // namespace dpod::pose
