// The refiner's pose geometry on the host, in double precision: the crop a pose estimate defines, how the
// network's seven outputs turn the estimate into a refined pose, the training loss (L1 ADD, or ADD-S for
// symmetric objects) with its exact gradient w.r.t. those outputs, and the training prior that perturbs
// a true pose into an initial estimate. The network itself runs on the device (pipeline/refiner_net.h).
//
// Parametrisation (all outputs 0 = the input pose, exactly):
//   rotation, RotationCorrection::kCentreDelta (refiners trained since this was added):
//             R = R(normalize((1, 0, 0, 0) + dq)) R0, a turn about the object's centre with axes parallel
//             to the camera's (DeepIM's untangled object frame). The same misalignment in the image asks
//             for the same outputs whatever the object's orientation, so the network can read it off the
//             feature difference;
//   rotation, RotationCorrection::kAbsolute (older refiner files): q = normalize(q0 + dq), q0 the
//             estimate's unit quaternion (w, x, y, z) with w >= 0, i.e. the absolute orientation corrected
//             in quaternion space. The outputs a misalignment asks for depend on q0 bilinearly; the bundled
//             demo refiner, which has it, leaves the rotation where it was (so did a delta head on pooled
//             features: the head needs the spatial input too, pipeline/refiner_net.h);
//   depth:    Z = Z0 exp(dz), Z0 the depth of the object's centre (model-frame point `centre`);
//   x-y:      the centre's projection moves by (dx, dy) crop sides, c = c0 + side (dx, dy);
//   the refined centre X = Z K^-1 (c, 1) and t = X - R centre (the object turns about its centre).
#pragma once
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "pose/kdtree.h"

namespace dpod::pose {

using RefineOutputs = std::array<double, 7>;  // dq (4), dz, dx, dy: the graph's outputs rot, z, xy in order

enum class RotationCorrection { kCentreDelta, kAbsolute };
// "delta" and "absolute", as the refiner's network config records them; throws on anything else.
RotationCorrection rotation_correction_from(const std::string& name);
const char* rotation_correction_name(RotationCorrection r);

struct RefineFrame {
  RotationCorrection rotation = RotationCorrection::kCentreDelta;
  Eigen::Matrix3d R0 = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t0 = Eigen::Vector3d::Zero();
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();  // model frame, mm
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  Eigen::Vector4d q0 = Eigen::Vector4d(1, 0, 0, 0);
  Eigen::Vector3d X0 = Eigen::Vector3d::Zero();  // centre in the camera frame
  Eigen::Vector2d c0 = Eigen::Vector2d::Zero();  // its projection, px
  double side = 0;                               // crop side in image px
  // Crop pixel i (centre at i, as the renderer's convention) samples image x = x0 + i * step.
  double x0 = 0, y0 = 0, step = 1;
};

// The frame of an estimate: the crop is the square of `crop_scale` x the projected diameter around the
// projected centre, sampled at crop x crop pixels.
RefineFrame refine_frame(const Eigen::Matrix3d& R0, const Eigen::Vector3d& t0, const Eigen::Vector3d& centre,
                         double diameter, const Eigen::Matrix3d& K, double crop_scale, int crop);
// The intrinsics of the crop (the renderer draws the estimate with them so both inputs align).
Eigen::Matrix3d crop_K(const RefineFrame& f);

// Unit quaternion (w, x, y, z), w >= 0, of a rotation, and the rotation of any non-zero quaternion.
Eigen::Vector4d quaternion_of(const Eigen::Matrix3d& R);
Eigen::Matrix3d rotation_of(const Eigen::Vector4d& q);

void apply_refinement(const RefineFrame& f, const RefineOutputs& out, Eigen::Matrix3d& R, Eigen::Vector3d& t);

// Mean over `points` (model frame) of the L1 distance between the refined and the true pose, divided by
// `diameter`. With `tree` (built over `tree_points`, model frame) each refined point is compared with the
// nearest true-pose model point (ADD-S), the match held fixed for the gradient. `grad` (optional) gets
// d loss / d outputs.
double refine_loss(const RefineFrame& f, const RefineOutputs& out, const Eigen::Matrix3d& R_gt,
                   const Eigen::Vector3d& t_gt, const std::vector<Eigen::Vector3f>& points, double diameter,
                   RefineOutputs* grad = nullptr, const KdTree3* tree = nullptr,
                   const std::vector<Eigen::Vector3f>* tree_points = nullptr);

// The training prior: the true pose turned about the object's centre by an angle uniform in
// [0, rot_deg] about a uniform axis, and the centre moved by a length uniform in [0, trans_frac x its
// distance] in a uniform direction.
void perturb_pose(const Eigen::Matrix3d& R, const Eigen::Vector3d& t, const Eigen::Vector3d& centre,
                  double rot_deg, double trans_frac, std::mt19937_64& rng, Eigen::Matrix3d& R0,
                  Eigen::Vector3d& t0);

// Up to `count` of `points` drawn uniformly without replacement (all when there are fewer).
std::vector<Eigen::Vector3f> sample_points(const std::vector<Eigen::Vector3f>& points, size_t count,
                                           std::mt19937_64& rng);

}  // namespace dpod::pose
