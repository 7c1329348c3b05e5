// The DPOD detector: one image in, a pose per detected object instance out. The image is resized to the
// network's input size (K scaled alike, pipeline/corr_eval.h), the network runs on the device, the argmax
// of its three heads gives the ID mask and the (u, v) class maps at half resolution, pose::decode_regions
// splits the mask into instances and looks their pixels up in the model's correspondence tables, and
// RANSAC-PnP estimates each instance's pose. Poses are model-to-camera in mm (BOP's cam_R_m2c, cam_t_m2c)
// and do not depend on the resize; bounding boxes and correspondence pixels are given in the original
// image's pixels. Head pixel (x, y) stands for input pixel (stride x, stride y), the pixel the training
// labels are sampled at (shaders/head_labels.comp), in the OpenCV convention of Camera::from_K.
#pragma once
#include <Eigen/Core>
#include <map>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "pose/bop_io.h"
#include "pose/estimate.h"
#include "pipeline/corr_eval.h"
#include "pipeline/detector_model.h"
#include "pipeline/head_predictor.h"

namespace dpod::render {

struct DetectorOptions {
  pose::RansacPnpOptions ransac;
  // > 0: the RANSAC inlier threshold in head pixels, converted per image to original pixels (overrides
  // ransac.threshold_px). The correspondences are only as fine as the heads' grid: at 1 original px a
  // model whose heads see 4 x 4 original pixels (LM-O: 640x480 -> 320x240 input, stride 2) finds no pose.
  double threshold_head_px = 0;
  int min_region_px = 50;  // head pixels: smaller mask regions are noise
  // U and V heads on the mask's object pixels only (pipeline/head_predictor.h); false runs them everywhere
  // (needed when another mask replaces the network's, as demo --oracle mask does).
  bool sparse_heads = true;
};

// Wall time (ms) of the stages of one image.
struct StageTimes {
  double upload = 0;   // resize, RGB [0, 1] planar, upload to the device
  double network = 0;  // forward, argmax of the heads, download of the maps
  double decode = 0;   // regions and table look-ups
  double pnp = 0;      // RANSAC-PnP of all regions
  double total() const { return upload + network + decode + pnp; }
};

struct DetectedInstance {
  pose::Detection pose;                   // obj_id, class_id, R, t, confidence, bbox (original pixels)
  pose::Correspondences correspondences;  // pixels in the original image (its K)
};

struct DetectionResult {
  std::vector<DetectedInstance> instances;  // by obj_id, then decreasing confidence
  HeadMaps maps;                            // the network's output at the heads' resolution
  int input_width = 0, input_height = 0;    // network input size
  double scale_x = 1, scale_y = 1;          // input pixels per original pixel
  int regions = 0;                          // mask regions decoded (some may have no pose)
  StageTimes times;
  // The most confident detection of an object, or nullptr.
  const DetectedInstance* best(int obj_id) const;
};

class Detector {
 public:
  Detector(vk::Device& device, const DetectorModel& model, DetectorOptions options = {});
  ~Detector();

  // bgr: CV_8UC3 of any size; K: its intrinsics.
  DetectionResult detect(const cv::Mat& bgr, const Eigen::Matrix3d& K);
  // Decoding and PnP of given head maps (CV_32S, input size / stride) for an image of original_size with
  // intrinsics K: the second half of detect(), e.g. for ground-truth maps (a perfect network).
  DetectionResult detect_from_maps(HeadMaps maps, const Eigen::Matrix3d& K, cv::Size original_size) const;

  int input_width() const { return width_; }
  int input_height() const { return height_; }
  int stride() const { return stride_; }
  // One head pixel in pixels of an image of original_size (the larger of its two sides).
  double head_pixel_px(cv::Size original_size) const;
  bool predictor_sparse() const;  // the U and V heads run on object pixels only
  const DetectorModel& model() const { return model_; }
  DetectorOptions& options() { return options_; }

 private:
  const DetectorModel& model_;
  DetectorOptions options_;
  std::unique_ptr<HeadPredictor> predictor_;
  std::unique_ptr<vk::Tensor> input_;
  std::vector<float> chw_;
  pose::TableSet tables_;
  std::map<int, int> class_to_obj_;
  int width_ = 0, height_ = 0, stride_ = 1;
};

// Orders detections by obj_id, then decreasing confidence (DetectionResult::instances' order).
void sort_instances(std::vector<DetectedInstance>& instances);

// load_detector_model with the failure named: missing file, not a regular file, not a DPOD model.
DetectorModel load_model_file(const std::string& path);

// The 8 corners of an object's 3D bounding box (model frame, mm), from its correspondence table's points.
std::vector<Eigen::Vector3f> table_box_corners(const pose::CorrespondenceTable& table);
// Draws the projected 3D box (12 edges) of `corners` in pose (R, t) with K onto `image`.
void draw_box(cv::Mat& image, const std::vector<Eigen::Vector3f>& corners, const Eigen::Matrix3d& R,
              const Eigen::Vector3d& t, const Eigen::Matrix3d& K, const cv::Scalar& colour,
              int thickness = 2);
// The class map in colours (0 black) and a (u or v) class map in the jet colour map (black off the mask),
// CV_8UC3, resized (nearest) to
// `size`.
// The detect overlay: the image with the projected 3D boxes (detections blue with obj_id and confidence,
// ground truth green when given), then the ID mask, the u and the v map, side by side (CV_8UC3).
cv::Mat detection_overlay(const cv::Mat& bgr, const DetectionResult& result, const DetectorModel& model,
                          const Eigen::Matrix3d& K, const std::vector<pose::GtPose>* gts = nullptr);
cv::Mat colour_classes(const cv::Mat& cls, cv::Size size);
cv::Mat class_map_image(const cv::Mat& map, const cv::Mat& cls, cv::Size size);

}  // namespace dpod::render
