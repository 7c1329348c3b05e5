// BOP dataset and result files (https://github.com/thodan/bop_toolkit, docs/bop_datasets_format.md), all in
// this one module: models_info.json, scene_gt.json, scene_gt_info.json, scene_camera.json, camera.json,
// test_targets_bop19.json, and the BOP challenge result CSV. Everything throws std::runtime_error naming the
// file on a missing file or a malformed entry, so a wrong path never reads as an empty dataset.
#pragma once
#include <Eigen/Core>
#include <map>
#include <string>
#include <vector>

namespace dpod::pose {

struct ContinuousSymmetry {
  Eigen::Vector3d axis;
  Eigen::Vector3d offset;  // mm
};

struct ModelInfo {
  int obj_id = 0;
  double diameter = 0;                               // mm
  Eigen::Vector3d min = Eigen::Vector3d::Zero();     // bounding box corner (mm)
  Eigen::Vector3d size = Eigen::Vector3d::Zero();    // bounding box extent (mm)
  std::vector<Eigen::Matrix4d> symmetries_discrete;  // model-frame transforms, translation in mm
  std::vector<ContinuousSymmetry> symmetries_continuous;
  // Symmetric objects are evaluated with ADD-S instead of ADD.
  bool symmetric() const { return !symmetries_discrete.empty() || !symmetries_continuous.empty(); }
};
std::map<int, ModelInfo> read_models_info(const std::string& path);  // by obj_id

struct GtPose {
  int obj_id = 0;
  Eigen::Matrix3d R;  // cam_R_m2c
  Eigen::Vector3d t;  // cam_t_m2c, mm
};
std::map<int, std::vector<GtPose>> read_scene_gt(const std::string& path);  // by im_id, in file order

struct GtInfo {
  int bbox_obj[4] = {-1, -1, -1, -1};  // x, y, width, height; -1 when not visible at all
  int bbox_visib[4] = {-1, -1, -1, -1};
  int px_count_all = 0, px_count_valid = 0, px_count_visib = 0;
  double visib_fract = 0;
};
std::map<int, std::vector<GtInfo>> read_scene_gt_info(const std::string& path);  // parallel to scene_gt

struct SceneCamera {
  Eigen::Matrix3d K;
  double depth_scale = 1;
};
std::map<int, SceneCamera> read_scene_camera(const std::string& path);  // by im_id

struct CameraInfo {
  Eigen::Matrix3d K;
  int width = 0, height = 0;
  double depth_scale = 1;
};
CameraInfo read_camera(const std::string& path);

struct TestTarget {
  int scene_id = 0, im_id = 0, obj_id = 0, inst_count = 0;
};
std::vector<TestTarget> read_test_targets(const std::string& path);

// One line of a BOP challenge result file: scene_id,im_id,obj_id,score,R,t,time with R row-major (9
// numbers) and t (3 numbers, mm) space-separated, time in seconds for the whole image (-1: unknown).
struct BopResult {
  int scene_id = 0, im_id = 0, obj_id = 0;
  double score = 0;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  double time_s = -1;
};
// Numbers are written in their shortest exact form, so reading a written file gives the same doubles.
std::string format_bop_results(const std::vector<BopResult>& results);
std::vector<BopResult> parse_bop_results(const std::string& csv, const std::string& name = "<csv>");
void write_bop_results(const std::string& path, const std::vector<BopResult>& results);
std::vector<BopResult> read_bop_results(const std::string& path);

}  // namespace dpod::pose
