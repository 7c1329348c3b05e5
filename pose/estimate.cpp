#include "pose/estimate.h"

#include <algorithm>
#include <chrono>

namespace dpod::pose {

std::optional<Detection> estimate_pose(const Correspondences& c, const Eigen::Matrix3d& K,
                                       const RansacPnpOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  const std::optional<PnpResult> r = ransac_pnp(c, K, options);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  if (!r) return std::nullopt;
  Detection d;
  d.R = r->R;
  d.t = r->t;
  d.confidence = r->confidence;
  d.inliers = r->inliers;
  d.correspondences = int(c.size());
  d.ms = ms;
  return d;
}

std::vector<Detection> estimate_poses(const cv::Mat& mask, const cv::Mat& u, const cv::Mat& v,
                                      const TableSet& tables, const Eigen::Matrix3d& K,
                                      const EstimateOptions& options) {
  std::vector<Detection> out;
  for (const Region& region : decode_regions(mask, u, v, tables, options.decode)) {
    std::optional<Detection> d = estimate_pose(region.correspondences, K, options.ransac);
    if (!d) continue;
    d->class_id = region.class_id;
    const auto id = options.class_to_obj_id.find(region.class_id);
    d->obj_id = id == options.class_to_obj_id.end() ? region.class_id : id->second;
    d->bbox = region.bbox;
    out.push_back(*d);
  }
  std::stable_sort(out.begin(), out.end(), [](const Detection& a, const Detection& b) {
    return a.obj_id != b.obj_id ? a.obj_id < b.obj_id : a.confidence > b.confidence;
  });
  return out;
}

}  // namespace dpod::pose
