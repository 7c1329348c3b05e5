// What the synthetic training images need to look like photographs, applied on the host to a composited
// batch (pipeline/synthetic): real occluders (instances of COCO-style photographs cut out by their polygons
// and pasted over the objects, background in the targets), then a random scale and shift of the whole image
// (targets warped alike), a hue rotation, Gaussian blur and motion blur (image only).
#pragma once
#include <map>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace dpod::render {

// One occluder drawn for an image: an instance of the library, its size and place.
struct OccluderDraw {
  int instance = 0;      // index into OccluderLibrary::instances()
  float size_px = 0;     // the instance's longer side in the image
  float cx = 0, cy = 0;  // its centre (pixels)
  bool flip = false;     // mirrored left-right
};

// Whole-image augmentations drawn for an image; the identity by default.
struct ImageAugment {
  float zoom = 1, shift_x = 0, shift_y = 0;   // about the centre; shifts in pixels
  float hue = 0;                              // turns (1 = 360 degrees)
  float blur_sigma = 0;                       // Gaussian, pixels; 0 = none
  float motion_length = 0, motion_angle = 0;  // pixels, radians; length < 2 = none
  bool identity() const {
    return zoom == 1 && shift_x == 0 && shift_y == 0 && hue == 0 && blur_sigma == 0 && motion_length < 2;
  }
};

// Instances with polygons: FOLDER/labels/NAME.txt (YOLO-seg: "CLASS x1 y1 x2 y2 ..." normalised to [0, 1])
// for FOLDER/images/NAME.jpg|png. Instances smaller than `min_area` of their image are left out.
class OccluderLibrary {
 public:
  OccluderLibrary() = default;
  explicit OccluderLibrary(const std::string& folder, double min_area = 0.01);
  size_t size() const { return instances_.size(); }
  bool empty() const { return instances_.empty(); }
  // Pastes instance `d` into `rgb` (CV_32FC3 in [0, 1]) and clears `targets` (CV_32F planes) under it.
  void paste(const OccluderDraw& d, cv::Mat& rgb, std::vector<cv::Mat*> targets);

 private:
  struct Instance {
    int file = 0;
    std::vector<cv::Point2f> polygon;  // normalised
  };
  const cv::Mat& image(int file);  // decoded RGB 8-bit, cached (bounded)
  std::vector<std::string> files_;
  std::vector<Instance> instances_;
  std::map<int, cv::Mat> cache_;
};

// Applies `a` to an image (CV_32FC3 RGB in [0, 1]) and its targets (CV_32F class maps: nearest-neighbour).
void apply_augment(const ImageAugment& a, cv::Mat& rgb, std::vector<cv::Mat*> targets);

}  // namespace dpod::render
