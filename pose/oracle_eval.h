// Oracle evaluation of the pose block: ground-truth 2D-3D correspondences per instance (the renderer
// supplies them from the GT poses), optionally degraded by pixel noise and outliers, go through
// RANSAC-PnP, and the poses are scored per object like the LineMOD protocol: ADD (ADD-S for symmetric
// objects) below 10% of the diameter, plus median rotation / translation errors and PnP time. It measures
// what the pose block alone loses, i.e. the ceiling for a perfect network.
#pragma once
#include <Eigen/Core>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "pose/bop_io.h"
#include "pose/ransac_pnp.h"

namespace dpod::pose {

struct OracleInstance {
  int scene_id = 0, im_id = 0, obj_id = 0;
  Eigen::Matrix3d K;
  Eigen::Matrix3d R_gt;
  Eigen::Vector3d t_gt;
  // Each visible pixel and the model point seen there. The pixel coordinate must be where its ray went
  // through, in K's convention: a renderer casting rays through i + 0.5 passes i + 0.5, not i.
  Correspondences correspondences;
};

// What the metrics need of an object: its evaluation points (BOP models_eval), diameter and symmetry.
struct ObjectModel {
  double diameter = 0;
  bool symmetric = false;
  std::vector<Eigen::Vector3f> points;
};
ObjectModel make_object_model(const ModelInfo& info, std::vector<Eigen::Vector3f> points);

struct OracleOptions {
  double noise_px = 0;          // Gaussian pixel noise per axis added to the correspondences
  double outlier_fraction = 0;  // fraction of pixels moved to random places in the instance's box
  uint64_t seed = 1;
  double correct_fraction = 0.1;  // ADD(-S) threshold as a fraction of the diameter
  RansacPnpOptions ransac;
};

struct InstanceResult {
  int scene_id = 0, im_id = 0, obj_id = 0;
  int correspondences = 0;
  bool found = false;  // RANSAC-PnP returned a pose
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  double confidence = 0;
  double add_mm = 0;                            // ADD, or ADD-S for symmetric objects; NaN when not found
  double rotation_deg = 0, translation_mm = 0;  // NaN when not found
  bool correct = false;
  double ms = 0;
};

struct ObjectSummary {
  int obj_id = 0;  // 0 for the all-objects row
  bool symmetric = false;
  int instances = 0, found = 0, correct = 0;
  double correct_percent = 0;  // of all instances; an instance without a pose counts as wrong
  double median_rotation_deg = 0, median_translation_mm = 0, median_add_mm = 0;  // over found instances
  // RANSAC-PnP time over the instances that ran it (>= 4 correspondences; with fewer it returns at once, and
  // averaging those in would make a detector that finds little look fast).
  int pnp_runs = 0;
  double mean_ms = 0;
};

struct OracleReport {
  OracleOptions options;
  std::vector<InstanceResult> instances;
  std::vector<ObjectSummary> objects;  // by obj_id
  ObjectSummary all;
};

// Instances whose obj_id has no model throw std::invalid_argument.
OracleReport run_oracle_eval(const std::vector<OracleInstance>& instances,
                             const std::map<int, ObjectModel>& models, const OracleOptions& options = {});

// Re-scores poses (e.g. refined ones): results[i] belongs to instances[i]; found results keep their R, t,
// confidence and time, and get their errors, correctness and the summaries recomputed as
// run_oracle_eval computes them.
OracleReport score_poses(std::vector<InstanceResult> results, const std::vector<OracleInstance>& instances,
                         const std::map<int, ObjectModel>& models, const OracleOptions& options = {});

// The per-object table, one line per object and an "all" line, for a command to print; the header line
// names the correspondences' `source` (the oracle's, a detector's) with the noise and RANSAC settings.
std::string format_oracle_table(const OracleReport& report,
                                const std::string& source = "oracle correspondences");
nlohmann::json oracle_report_json(const OracleReport& report, bool with_instances = false);
// The found poses as BOP challenge results (score = confidence, time = the image's total PnP time).
std::vector<BopResult> oracle_bop_results(const OracleReport& report);

}  // namespace dpod::pose
