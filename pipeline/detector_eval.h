// The trained detector as a correspondence source of the BOP pose evaluation (`dpod eval --model`), with
// the paper's detector figures gathered on the way: per image every detection (score = inlier ratio, the
// region's box) and the GT boxes (scene_gt_info's bbox_visib) for the detection AP, and the 3D error of
// the correspondences each GT instance was given against the exact surface points of a render of the GT
// poses at the network's input size, looked up at the correspondences' own head pixels.
#pragma once
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "pipeline/bop_eval.h"
#include "pipeline/corr_eval.h"
#include "pipeline/detector.h"
#include "pipeline/zoom.h"
#include "pose/detection_ap.h"

namespace dpod::render {

struct DetectorEvalFigures {
  std::vector<pose::GtBox> gt_boxes;
  std::vector<pose::ScoredBox> detections;
  std::map<int, CorrespondenceCheck> corr;  // by obj_id
  StageTimes times;                         // summed over the images
  size_t images = 0;
};

class DetectorEvalSource {
 public:
  // `models_dir`: the dataset's models (the GT render). Each GT instance gets the correspondences of its
  // object's most confident region in the image (none: not found).
  DetectorEvalSource(vk::Device& device, const DetectorModel& model, const std::string& models_dir,
                     DetectorOptions options);
  ~DetectorEvalSource();
  // Valid while this object lives; each call detects in the image and adds to figures().
  CorrespondenceSource source();
  std::vector<pose::Correspondences> correspondences(const EvalImage& image);
  const DetectorEvalFigures& figures() const { return figures_; }
  Detector& detector() { return *detector_; }
  // A zoom stage (pipeline/zoom.h) re-detects every detection in a crop before the figures are taken.
  void set_zoom(std::unique_ptr<ZoomStage> zoom);
  // With a zoom stage: crop around the GT boxes (scene_gt_info's bbox_visib of every GT instance the model
  // knows) instead of the first network's detections, which then does not run. Measures the zoom network
  // alone; the detection AP is then that of given boxes.
  void set_zoom_on_gt_boxes(bool on) { zoom_on_gt_boxes_ = on; }
  ZoomStage* zoom() { return zoom_.get(); }
  ModelCache& models() { return *models_; }

 private:
  // One instance per known GT instance with its bbox_visib and no pose (zoom on GT boxes).
  DetectionResult gt_box_result(const EvalImage& im, cv::Size size) const;

  const DetectorModel& model_;
  std::unique_ptr<Detector> detector_;
  std::unique_ptr<ZoomStage> zoom_;
  bool zoom_on_gt_boxes_ = false;
  std::unique_ptr<Renderer> renderer_;
  std::unique_ptr<ModelCache> models_;
  std::map<int, int> class_of_;  // obj_id -> class id; other objects only occlude in the GT render
  DetectorEvalFigures figures_;
};

// The paper's detector table: detection AP and the correspondence error per object, and a mean line (AP:
// mean over the objects; errors: pooled over all correspondences). The errors go into `json`, which is
// pose::detection_ap_json(ap) (objects in the same order).
std::string format_detector_table(const pose::DetectionApReport& ap,
                                  const std::map<int, CorrespondenceCheck>& corr, nlohmann::json& json);

}  // namespace dpod::render
