#include "pipeline/tracker.h"

#include <stdexcept>

namespace dpod::render {

PoseTracker::PoseTracker(Detector& detector, Refiner* refiner, const RefinerModel* refiner_model,
                         TrackOptions options)
    : detector_(detector), refiner_(refiner), refiner_model_(refiner_model), options_(options) {
  if ((refiner == nullptr) != (refiner_model == nullptr))
    throw std::invalid_argument("PoseTracker: a refiner needs its model");
  if (options_.track && !refiner_)
    throw std::invalid_argument("tracking needs a refiner (--refine N --refiner)");
}

TrackedFrame PoseTracker::next(const cv::Mat& bgr, const Eigen::Matrix3d& K) {
  TrackedFrame out;
  out.detection = detector_.detect(bgr, K);
  auto& instances = out.detection.instances;
  // Instances come by obj_id, then decreasing confidence: the first of each object is its best.
  std::map<int, size_t> best;
  for (size_t i = 0; i < instances.size(); ++i) best.emplace(instances[i].pose.obj_id, i);
  for (const auto& [obj_id, i] : best) {
    const auto it = last_.find(obj_id);
    const bool start_here =
        options_.track && it != last_.end() && it->second.confidence >= options_.min_confidence;
    if (start_here) instances[i].pose.R = it->second.R, instances[i].pose.t = it->second.t;
    out.started_from_track[obj_id] = start_here;
  }
  if (refiner_ && options_.iterations > 0)
    out.refine_ms = refine_detections(*refiner_, *refiner_model_, bgr, K, out.detection, options_.iterations);
  last_.clear();
  for (const auto& [obj_id, i] : best)
    last_[obj_id] = {instances[i].pose.R, instances[i].pose.t, instances[i].pose.confidence};
  return out;
}

}  // namespace dpod::render
