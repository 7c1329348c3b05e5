// RANSAC-PnP for one region's 2D-3D correspondences: minimal P3P hypotheses (a 4th point picks among the
// up to four P3P solutions), vectorised reprojection scoring, then Levenberg-Marquardt refinement on the
// inliers. Degenerate input yields std::nullopt rather than a pose: a wrong pose with a high confidence
// is worse for DPOD than none, because the refiner and the evaluation both trust the confidence.
#pragma once
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <optional>
#include <vector>

namespace dpod::pose {

// Correspondences of one region: pixels[i] (px, OpenCV convention: pixel centres at integers) shows the
// model point points[i] (mm, model frame). Floats: pixels are at most a few thousand and model points come
// from float tables, so doubles would only double the memory traffic of scoring.
struct Correspondences {
  std::vector<Eigen::Vector2f> pixels;
  std::vector<Eigen::Vector3f> points;

  size_t size() const { return pixels.size(); }
  void add(const Eigen::Vector2f& px, const Eigen::Vector3f& pt) {
    pixels.push_back(px);
    points.push_back(pt);
  }
  void clear() {
    pixels.clear();
    points.clear();
  }
};

struct RansacPnpOptions {
  int iterations = 150;       // hypotheses drawn at most
  double threshold_px = 1.0;  // inlier: reprojection error <= threshold (px)
  // Adaptive stop, the rule OpenCV's solvePnPRansac also applies: once the best inlier ratio w says that
  // log(1 - confidence) / log(1 - w^4) samples suffice, drawing more cannot be expected to find a better
  // all-inlier sample. It only ever lowers the count below `iterations`; 1.0 turns it off.
  double confidence = 0.99;
  int min_inliers = 12;            // fewer inliers than this: no pose
  double min_inlier_ratio = 0.05;  // ... or a smaller fraction of the correspondences than this
  int refine_iterations = 20;      // Levenberg-Marquardt iterations per refinement round (0: none)
  // The refinement fits the correspondences within refine_threshold_factor x threshold_px, not the RANSAC
  // inliers: those were selected by the hypothesis itself, and with pixel noise near the threshold a fit
  // on them stays biased towards it (measured: 1-2.6 deg instead of ~0.1 deg at 1 px noise).
  double refine_threshold_factor = 3.0;
  int refine_rounds = 3;                  // refine, re-select with the refined pose, refine again ...
  uint64_t seed = 0x9E3779B97F4A7C15ull;  // the sampler is deterministic for a given seed
};

struct PnpResult {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();  // model to camera
  Eigen::Vector3d t = Eigen::Vector3d::Zero();      // mm
  double confidence = 0;                            // inliers / correspondences of the final pose
  int inliers = 0;
  int iterations = 0;                // hypotheses drawn (<= options.iterations)
  double rms_px = 0;                 // RMS reprojection error over the final inliers
  std::vector<uint8_t> inlier_mask;  // per correspondence, for the final pose
};

// The pose that explains most correspondences, or nullopt: fewer than 4 correspondences, model points that
// are (nearly) collinear, or no hypothesis reaching min_inliers / min_inlier_ratio. K is a pinhole camera
// matrix (fx, skew, cx; 0, fy, cy; 0, 0, 1) without distortion.
std::optional<PnpResult> ransac_pnp(const Correspondences& c, const Eigen::Matrix3d& K,
                                    const RansacPnpOptions& options = {});

// The pieces, exposed for tests and the benchmark.
struct PoseHypothesis {
  Eigen::Matrix3d R;
  Eigen::Vector3d t;
};

// P3P (Grunert's formulation, its quartic expanded numerically so no hand-derived coefficient can be
// wrong): camera rays `bearings` (unit vectors) through the model points `points`. Returns the number of
// solutions (0..4) written to `out`. Collinear points give 0.
int solve_p3p(const std::array<Eigen::Vector3d, 3>& bearings, const std::array<Eigen::Vector3d, 3>& points,
              std::array<PoseHypothesis, 4>& out);

// Levenberg-Marquardt on the pixel reprojection error of the correspondences with mask[i] != 0 (all when
// mask is empty), starting at `pose`. Returns the RMS reprojection error (px) after refinement.
double refine_pose_lm(const Correspondences& c, const std::vector<uint8_t>& mask, const Eigen::Matrix3d& K,
                      PoseHypothesis& pose, int iterations);

// Real roots of c[4] x^4 + c[3] x^3 + c[2] x^2 + c[1] x + c[0], Newton-polished; returns how many.
int solve_quartic_real(const std::array<double, 5>& c, std::array<double, 4>& roots);

}  // namespace dpod::pose
