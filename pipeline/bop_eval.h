// Pose evaluation on a BOP dataset, shared by `dpod eval` and its tests: which GT instances of which images
// are evaluated, the objects' evaluation models (models_eval points, diameter, symmetry), and the sources
// of 2D-3D correspondences. A source maps one image to correspondences per GT instance; the oracle source
// renders the GT poses, the trained detector will be another source with the same signature.
#pragma once
#include <Eigen/Core>
#include <filesystem>
#include <functional>
#include <map>
#include <opencv2/core/types.hpp>
#include <set>
#include <string>
#include <vector>

#include "pose/bop_io.h"
#include "pose/oracle_eval.h"
#include "renderer/bop_scene.h"

namespace dpod::render {

enum class EvalTargets {
  All,    // every GT instance with visib_fract >= min_visib
  Bop19,  // ... and only those listed in test_targets_bop19.json (image, object)
};
EvalTargets parse_eval_targets(const std::string& name);  // "all", "bop19"; throws std::invalid_argument

// BOP's split folders: test/ (real test images), train_pbr/ (PBR renders, .jpg), train/ or train_real/
// (real training images, in some datasets). The tools read test/ unless told another (--split).
inline const std::string kDefaultSplit = "test";

struct EvalSelection {
  std::string split = kDefaultSplit;       // the folder under the dataset the scenes are in
  EvalTargets targets = EvalTargets::All;  // Bop19 needs the test split (the targets list test images)
  double min_visib = 0.1;  // BOP's visib_gt_min: from the dataset's scene_gt_info.json
  int max_images = 0;      // per scene, the first ones in im_id order (after the skipped ones); 0: all
  int skip_images = 0;     // per scene, the first ones in im_id order left out (a held-out split)
};

struct EvalImage {
  int scene_id = 0, im_id = 0;
  Eigen::Matrix3d K;
  int width = 0, height = 0;
  std::string rgb_path;    // SPLIT/SCENE/rgb/IM.png or .jpg (image_path; not read here; for detectors)
  std::string scene_path;  // DATASET/SPLIT/SCENE
  std::vector<pose::GtPose> gts;    // all GT instances, in scene_gt order (also the occluders)
  std::vector<double> visib_fract;  // per gts entry, from scene_gt_info.json
  std::vector<cv::Rect> bbox_visib;  // per gts entry, scene_gt_info's bbox of the visible part (empty: none)
  std::vector<uint8_t> evaluated;   // per gts entry: selected for the evaluation
  int evaluated_count() const;
  // BOP's mask of the visible part of gts[gt]: SCENE/mask_visib/IM_GT.png (it may not exist: LM-O's test
  // split in ../shared has none).
  std::string mask_visib_path(size_t gt) const;
};

// The scene ids under DATASET/SPLIT/ (ascending); throws when there is none.
std::vector<int> dataset_scenes(const std::string& dataset, const std::string& split = kDefaultSplit);
// Throws std::invalid_argument for a split that is not a plain folder name (empty, ".", "..", a path).
void check_split(const std::string& split);
// DATASET/SPLIT/SCENE, as BOP names the folder (six digits); check_split's error for a bad split.
std::filesystem::path scene_path(const std::string& dataset, const std::string& split, int scene_id);
// Image im_id of a scene folder: the first of rgb/ then gray/ with .png, .jpg (BOP's PBR renders) or .tif
// that exists; the rgb/ .png path when none does (reading it then fails with that name).
std::string image_path(const std::filesystem::path& scene, int im_id);
// The images of one scene with their GT and the selection applied; images without a selected instance are
// left out (and not counted by max_images and skip_images). Throws std::runtime_error naming the file on
// missing or malformed dataset files.
std::vector<EvalImage> load_eval_images(const std::string& dataset, int scene_id,
                                        const EvalSelection& selection = {});

// Evaluation models of the given objects: points of models_eval/obj_ID.ply (models/ when the dataset has
// no models_eval/), diameter and symmetry from models/models_info.json.
std::map<int, pose::ObjectModel> load_eval_models(const std::string& dataset, const std::set<int>& obj_ids);

// Correspondences per entry of image.gts (in that order); entries not evaluated may be left empty, and an
// instance without correspondences counts as not found.
using CorrespondenceSource = std::function<std::vector<pose::Correspondences>(const EvalImage& image)>;

enum class OraclePoints {
  Decoded,  // the correspondence table's point for the rendered (u, v) classes: what a perfect network gives
  Exact,    // the interpolated surface point at the pixel
};
// Ground-truth correspondences: all GT objects of the image rendered together (occlusion among the modelled
// objects; unmodelled occluders are not seen) with Camera::from_K, so pixel i shows the point projecting to
// i (OpenCV convention, pose::DecodeOptions::pixel_centre 0) and the pixels go to PnP as they are. `models`
// must have been made with a projection for OraclePoints::Decoded; both must outlive the source.
CorrespondenceSource oracle_source(Renderer& renderer, ModelCache& models, OraclePoints points);

// The evaluated instances of an image with their correspondences, as pose::run_oracle_eval takes them.
std::vector<pose::OracleInstance> eval_instances(const EvalImage& image,
                                                 std::vector<pose::Correspondences> correspondences);

// The selected images of the given scenes (load_eval_images per scene, in order).
std::vector<EvalImage> load_eval_set(const std::string& dataset, const std::vector<int>& scenes,
                                     const EvalSelection& selection);
// The obj_ids of the evaluated instances.
std::set<int> evaluated_objects(const std::vector<EvalImage>& images);

// `source` over every image: the evaluated instances with their correspondences, in image order, and per
// instance the index of its image (into `images`). progress(images done, instances so far) after each.
struct EvalInstances {
  std::vector<pose::OracleInstance> instances;
  std::vector<size_t> image_of;
};
EvalInstances collect_eval_instances(const std::vector<EvalImage>& images, const CorrespondenceSource& source,
                                     const std::function<void(size_t, size_t)>& progress = {});

}  // namespace dpod::render
