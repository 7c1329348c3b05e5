// Synthetic 2D-3D correspondences with a known pose, for tests, `dpod bench pnp` and the oracle evaluation:
// one place that decides what "1 px noise, 30% outliers" means, so every consumer measures the same thing.
#pragma once
#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "pose/ransac_pnp.h"

namespace dpod::pose {

// The LineMOD / LM-O Kinect camera (fx 572.4114, fy 573.57043, cx 325.2611, cy 242.04899; 640x480).
Eigen::Matrix3d linemod_camera();

// A rotation drawn uniformly (Haar) from a unit quaternion with Gaussian components.
Eigen::Matrix3d random_rotation(uint64_t seed);

struct SyntheticOptions {
  int points = 2000;
  double outlier_fraction = 0.3;
  double noise_px = 1.0;     // standard deviation of Gaussian pixel noise per axis
  double diameter_mm = 100;  // model points on an ellipsoid surface whose longest axis is this
  double distance_mm = 800;  // object centre depth; x, y within +-distance/8 of the optical axis
  uint64_t seed = 1;
};

struct SyntheticScene {
  Eigen::Matrix3d K;
  Eigen::Matrix3d R;  // true pose
  Eigen::Vector3d t;
  std::vector<Eigen::Vector3f> model;  // the model points (the i-th correspondence shows model[i])
  Correspondences correspondences;
  std::vector<uint8_t> outlier;  // 1 where the pixel was replaced
};

SyntheticScene make_synthetic_scene(const SyntheticOptions& options,
                                    const Eigen::Matrix3d& K = linemod_camera());

// Gaussian noise of `noise_px` on every pixel, then a fraction `outlier_fraction` of the pixels replaced by
// uniform positions in the pixels' bounding box: a wrong (u, v) class still lies inside the object's mask,
// which is what makes DPOD outliers hard. Marks replaced entries in `outlier` when given.
void perturb_correspondences(Correspondences& c, double noise_px, double outlier_fraction, uint64_t seed,
                             std::vector<uint8_t>* outlier = nullptr);

}  // namespace dpod::pose
