// The zoom stage: a second DPOD network, trained on object crops (`dpod train --fill MIN:MAX`: every object
// sized to a fraction of the crop), re-detects each object the first network found, in a crop of the
// original image around the object's box at the crop network's input size. LM-O's objects are 40-120 px wide
// in its 640x480 photographs, so a 320x240 network with heads at half resolution sees them 5-15 head pixels
// wide; the crop network sees them ~40 head pixels wide, with ~10x more correspondences for PnP.
//
// A crop is an exact pinhole camera: crop pixel p' = S (p - o) for original pixel p (pixel centres at whole
// numbers, OpenCV's convention), so its intrinsics are K' = A K with A = [S 0 -S ox; 0 S -S oy; 0 0 1], and the
// pose the crop network finds is the pose in the original camera. Its correspondences and box are mapped back
// to the original image's pixels.
#pragma once
#include <Eigen/Core>
#include <memory>
#include <vector>
#include <opencv2/core.hpp>

#include "pipeline/detector.h"

namespace dpod::render {

// A square-pixel window of the original image: its top-left pixel centre (x0, y0) and the original pixels
// per crop pixel's inverse, scale = crop pixels per original pixel.
struct CropWindow {
  double x0 = 0, y0 = 0;
  double scale = 1;
};

// The window of a width x height crop centred on `box` (original pixels), the box's longer side times
// `context` mapped to the crop's shorter side.
CropWindow crop_window(const cv::Rect& box, double context, int width, int height);
// K' = A K (see above).
Eigen::Matrix3d crop_intrinsics(const Eigen::Matrix3d& K, const CropWindow& w);
// The crop (CV_8UC3, width x height) of a BGR image: bilinear, edges replicated, the image low-passed first
// when the crop shrinks it (scale < 1), so that a large object is not aliased.
cv::Mat crop_image(const cv::Mat& bgr, const CropWindow& w, int width, int height);
// A crop pixel back in the original image.
Eigen::Vector2f uncrop_pixel(const Eigen::Vector2f& p, const CropWindow& w);

// The crop context of a zoom model: the box side to crop side ratio that puts an object at the middle of the
// fill range it trained on (its visible box taken as 0.7 of its bounding sphere's diameter). Throws when
// `model` is not a zoom model (no "fill" in its training settings).
double zoom_context(const DetectorModel& model);

class ZoomStage {
 public:
  // `crop_model` must be a zoom model with the first network's objects (same obj_ids).
  ZoomStage(vk::Device& device, const DetectorModel& crop_model, DetectorOptions options = {});
  ~ZoomStage();

  // Replaces every instance of `result` by the crop network's detection of the object at the centre of
  // the crop around the instance's box (its largest region near the centre, whatever its class: the crop
  // sees the object 4-8 times larger than the first network did): object, pose, confidence, inliers,
  // correspondences and box, in the original image's pixels. Instances whose crop has no detection stay as
  // they were. The crops' network time is added to result.times.network, their decoding and
  // PnP to decode and pnp. `overlays`: each crop's detection_overlay (the crop with its boxes, mask and
  // (u, v) maps), in the order of result's instances before the call.
  void apply(const cv::Mat& bgr, const Eigen::Matrix3d& K, DetectionResult& result,
             std::vector<cv::Mat>* overlays = nullptr);

  double context() const { return context_; }
  void set_context(double c) { context_ = c; }
  Detector& detector() { return *detector_; }
  int crops() const { return crops_; }          // crops run so far
  int confirmed() const { return confirmed_; }  // of them, those whose detection replaced the first one

 private:
  std::unique_ptr<Detector> detector_;
  double context_ = 2;
  int crops_ = 0, confirmed_ = 0;
};

}  // namespace dpod::render
