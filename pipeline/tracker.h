// Poses along a video: the detector on every frame, then the refiner, started where --track says. With
// tracking, an object found in the previous frame with at least `min_confidence` has the refiner start from
// its previous (refined) pose instead of this frame's detection, since consecutive frames differ little and
// the refined pose is the better start; the detection still supplies the object's presence, confidence,
// mask pixels (the refiner's bias probe) and correspondences (the rotation re-fit). An object not found
// before, or found with less confidence, or not detected in this frame, falls back to detection.
#pragma once
#include <Eigen/Core>
#include <map>
#include <opencv2/core.hpp>

#include "pipeline/detector.h"
#include "pipeline/refiner.h"

namespace dpod::render {

struct TrackOptions {
  bool track = false;
  double min_confidence = 0.3;  // RANSAC inlier ratio a pose needs to be tracked into the next frame
  int iterations = 3;           // refiner iterations per frame (0: detection only)
};

struct TrackedFrame {
  DetectionResult detection;               // the instances' poses refined (when a refiner is given)
  std::map<int, bool> started_from_track;  // obj_id -> whether its best instance started from the last pose
  double refine_ms = 0;
};

class PoseTracker {
 public:
  // refiner and refiner_model may be null: detection only (tracking then has nothing to start).
  PoseTracker(Detector& detector, Refiner* refiner, const RefinerModel* refiner_model, TrackOptions options);
  TrackedFrame next(const cv::Mat& bgr, const Eigen::Matrix3d& K);
  void reset() { last_.clear(); }

 private:
  struct Last {
    Eigen::Matrix3d R;
    Eigen::Vector3d t;
    double confidence;
  };
  Detector& detector_;
  Refiner* refiner_;
  const RefinerModel* refiner_model_;
  TrackOptions options_;
  std::map<int, Last> last_;  // obj_id -> the best instance's pose in the previous frame
};

}  // namespace dpod::render
