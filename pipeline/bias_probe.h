// The refiner's bias probe. A refiner network is not exact where it should do nothing: at the true pose
// its outputs are a small, systematic correction (measured on the demo refiner from the true poses: about
// 0.9 degrees and 1 mm per iteration, always in the same direction, so iterating walks away from the truth).
// The probe asks the network what it says when the estimate is perfect: the image with the object replaced
// by its rendering at the estimate. Refiner::refine runs the real crop and the probe side by side and
// removes the probe's correction from the real one, which leaves the part that comes from the image.
//
// Making the probe: the pixels of the object as seen (the detector's pixels, when there are some) and the
// rendered silhouette are erased, filled from the surrounding pixels (a normalised Gaussian blur), and the
// rendering at the estimate is painted in. Erasing matters: a probe that still shows the real object
// beside the rendered one pulls the correction towards it.
#pragma once
#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <vector>

namespace dpod::render {

struct ProbeRegion {
  std::vector<Eigen::Vector2f> pixels;  // where the object was seen (image pixels); may be empty
  float pixel_radius = 1;               // radius of each pixel's disc (the detector's head stride / 2)
};

// `image`: 3 x H x W planes, RGB in [0, 1] (one image of a batch tensor's download). `rgb` (CV_8UC3 RGB)
// and `object_id` (CV_16U, 0 = empty) are the rendering of the object at the estimate, H x W.
// `projected_diameter`: the object's diameter in pixels at the estimate; it scales the erase margin when
// there are no pixels, and the fill's blur. Returns the probe, 3 x H x W.
std::vector<float> bias_probe(const float* image, int width, int height, const cv::Mat& rgb,
                              const cv::Mat& object_id, const ProbeRegion& seen, double projected_diameter);

}  // namespace dpod::render
