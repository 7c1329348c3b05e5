// The pose block's entry point: network output (ID mask, U, V) in, one pose per object instance out.
// decode_regions() splits the mask into instances, ransac_pnp() estimates each instance's pose. The oracle
// evaluation enters one step later, at estimate_pose(), with correspondences it builds itself.
#pragma once
#include <Eigen/Core>
#include <map>
#include <opencv2/core.hpp>
#include <optional>
#include <vector>

#include "pose/decode.h"
#include "pose/ransac_pnp.h"

namespace dpod::pose {

struct EstimateOptions {
  DecodeOptions decode;
  RansacPnpOptions ransac;
  // BOP obj_id of each mask class (LM-O: class 1..8 = objects 1, 5, 6, 8, 9, 10, 11, 12). A class missing
  // here is reported with obj_id = class id.
  std::map<int, int> class_to_obj_id;
};

struct Detection {
  int obj_id = 0;
  int class_id = 0;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();  // model to camera
  Eigen::Vector3d t = Eigen::Vector3d::Zero();      // mm
  double confidence = 0;                            // RANSAC inlier ratio
  int inliers = 0;
  int correspondences = 0;
  cv::Rect bbox;  // the region's bounding box in image pixels
  double ms = 0;  // RANSAC-PnP time for this instance
};

// One instance from its correspondences; nullopt when RANSAC-PnP finds no pose.
std::optional<Detection> estimate_pose(const Correspondences& c, const Eigen::Matrix3d& K,
                                       const RansacPnpOptions& options = {});

// All instances in one image, ordered by obj_id and, within an object, by decreasing confidence. Regions
// without a pose are left out.
std::vector<Detection> estimate_poses(const cv::Mat& mask, const cv::Mat& u, const cv::Mat& v,
                                      const TableSet& tables, const Eigen::Matrix3d& K,
                                      const EstimateOptions& options = {});

}  // namespace dpod::pose
