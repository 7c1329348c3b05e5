// Correspondence quality of a trained DPOD network, behind `dpod eval-corr` (the DPOD paper's table of mask
// and correspondence accuracy): per object the mask IoU, the detection rate and the 3D correspondence error.
//
// Everything is measured at the heads' resolution (half the input): head pixel (x, y) stands for input
// pixel (stride x, stride y), the pixel the training labels are sampled at (shaders/head_labels.comp), and
// the ground truth comes from renders of the GT poses at the input size, sampled the same way.
//   mask IoU      per object class c over all images: |pred = c and GT = c| / |pred = c or GT = c|
//   detection     a GT instance counts as detected when the predicted class equals its object's class on
//                 at least `min_coverage` (default 30%) of the instance's visible head pixels; instances
//                 with no visible head pixel are skipped (counted apart)
//   error (mm)    on the pixels where GT and prediction both say c: |table_c(u, v) - x|, the distance between
//                 the correspondence table's point of the predicted (u, v) and the exact surface point x
//                 rendered there (pixels whose predicted cell is invalid in the table are counted apart)
#pragma once
#include <cstdint>
#include <functional>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "pose/metrics.h"
#include "pose/ransac_pnp.h"
#include "pipeline/bop_eval.h"
#include "pipeline/detector_model.h"
#include "pipeline/head_predictor.h"
#include "renderer/renderer.h"
#include "pipeline/synthetic.h"

namespace dpod::render {

// Ground truth: the classes (u, v only where the meshes carry a correspondence), the instance (index + 1
// into the image's object list, 0 = none) and the exact model-frame point (CV_32FC3, mm).
struct GtMaps : HeadMaps {
  cv::Mat instance, xyz;
};
// One rendered GT instance: its class (0 = not a modelled object: an occluder only) and whether it is
// scored for detection.
struct GtInstance {
  int class_id = 0;
  bool evaluated = true;
};

struct CorrObjectStats {
  int class_id = 0, obj_id = 0;
  std::string name;
  double diameter = 0;
  int64_t gt_px = 0, pred_px = 0, intersection = 0, union_px = 0;
  double iou = 0;                                // NaN when the class is neither in the GT nor predicted
  int instances = 0, detected = 0, skipped = 0;  // skipped: evaluated instances without a visible head pixel
  double detection_rate = 0;                     // NaN without instances
  int64_t invalid_cells = 0;                     // agreeing pixels whose predicted (u, v) cell is invalid
  pose::ErrorStats error;                        // mm, over the agreeing pixels with a valid cell
};

struct CorrReport {
  std::vector<CorrObjectStats> objects;  // in class order
  CorrObjectStats all;                   // pooled over the objects (IoU from the summed counts)
  size_t images = 0;
  double min_coverage = 0.3;
};

class CorrAccumulator {
 public:
  explicit CorrAccumulator(const std::vector<ModelObject>& objects, double min_coverage = 0.3);
  // gt and pred of one image (same size); instances[k] describes instance id k + 1 of gt.instance.
  void add(const GtMaps& gt, const std::vector<GtInstance>& instances, const HeadMaps& pred);
  CorrReport report() const;

 private:
  struct Acc {
    CorrObjectStats s;
    std::vector<double> errors;
  };
  int index_of(int class_id) const;  // -1 for unknown classes
  const std::vector<ModelObject>& objects_;
  std::vector<Acc> acc_;
  double min_coverage_;
  size_t images_ = 0;
};

// Renders `objects` (object_id = class id, 0 for occluders; instance_id = index + 1) with `camera` at the
// input size and samples every `stride`-th pixel into head-resolution maps.
GtMaps render_gt_maps(Renderer& renderer, const Camera& camera, const std::vector<Object>& objects,
                      int stride);

// The 3D error of a detector's correspondences for one GT instance (`dpod eval --model`): each
// correspondence's model point against the exact surface point rendered at its pixel. `gt` is
// render_gt_maps of the GT poses at the detector's input size and stride, so the lookup hits the very
// pixel the correspondence came from: the detector maps input pixel x' to original x = (x' + 0.5) / sx -
// 0.5 (DetectionResult::scale_x, scale_y), inverted here. Pixels where the GT shows another instance or
// nothing are counted apart (a region spilling over its object, or a wrong object's region).
struct CorrespondenceCheck {
  std::vector<double> errors;  // mm, one per correspondence on the instance
  int64_t off_instance = 0;
};
void check_correspondences(const GtMaps& gt, int instance_id, const pose::Correspondences& c, double sx,
                           double sy, int stride, CorrespondenceCheck& out);

using CorrProgress = std::function<void(size_t done, size_t total, const std::string& what)>;

// An image resized to the network's input width x height: INTER_AREA when shrinking in both directions, else
// INTER_LINEAR (the same image when it has that size). Training on real images resizes them this way too.
cv::Mat resize_to_input(const cv::Mat& image, int width, int height);
// One BGR (CV_8UC3) image as the network's input: resize_to_input, RGB in [0, 1], planar (C x H x W) into
// `chw`.
void image_to_chw(const cv::Mat& bgr, int width, int height, std::vector<float>& chw);
// The intrinsics of an image resized by (sx, sy): cv::resize maps pixel centres x' = (x + 0.5) s - 0.5.
Eigen::Matrix3d scale_intrinsics(const Eigen::Matrix3d& K, double sx, double sy);

// The generator settings of the model's training (metadata "training": size, objects_per_image,
// backgrounds); throws when the model has none.
SynthConfig training_synth_config(const DetectorModel& model);
// The generator objects, rebuilt from the CAD models the model was trained on (ModelObject::source; with
// `objects_dir`, the file of the same name in that folder: a model shipped beside its objects, as the
// demo's). The rebuilt tables must be the stored ones, or the (u, v) classes would mean other points; the
// correspondence models go to `models` when given.
std::vector<SynthObject> synth_objects_of(Renderer& renderer, const DetectorModel& model,
                                          const std::string& objects_dir = "",
                                          std::vector<CorrespondenceModel>* models = nullptr);
// The input size the network was trained at (metadata "training" size).
std::pair<int, int> training_input_size(const DetectorModel& model);
// Metadata "training" view_scale (default 1): the training images were size-sized windows of views
// view_scale times larger (LineMOD's K scaled to the view), so objects appeared that many times larger than
// in a photograph resized to the training size.
double training_view_scale(const DetectorModel& model);
// The size a photograph is resized to for the network: the training size times its view scale (so the
// objects appear at the size they were trained at; the network is fully convolutional).
std::pair<int, int> detector_input_size(const DetectorModel& model);
// The model's network for photographs: its input layer takes detector_input_size (the training size
// times the view scale) instead of the training size.
net::Description detector_network(const DetectorModel& model);

// Held-out synthetic images: `images` images of a SyntheticGenerator(config, seed) over `objects` (one per
// model object, in the same order, made from the same correspondence models as the tables).
CorrReport eval_corr_synthetic(vk::Device& device, Renderer& renderer, const DetectorModel& model,
                               const std::vector<SynthObject>& objects, const SynthConfig& config, int images,
                               uint64_t seed, const CorrProgress& progress = {}, int batch = 4);

// BOP images: RGB resized to the network's input size (K scaled alike), GT from renders of all GT poses
// (meshes from `models`; objects the model does not know only occlude). Instances flagged evaluated in
// the image (visib_fract selection) and of a modelled object are scored for detection.
CorrReport eval_corr_bop(vk::Device& device, Renderer& renderer, const DetectorModel& model,
                         ModelCache& models, const std::vector<EvalImage>& images,
                         const CorrProgress& progress = {});

std::string format_corr_table(const CorrReport& report);
nlohmann::json corr_report_json(const CorrReport& report);

}  // namespace dpod::render
