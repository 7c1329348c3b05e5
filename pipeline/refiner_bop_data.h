// Real training data for the refiner (dpod train-refiner --dataset): the ground-truth instances of a BOP
// dataset's test images. Each step draws its crops' instances at random, their initial poses from the
// prior around the GT pose, and uploads the images they are in (one slice each, photometrically jittered
// as the synthetic images are) as the batch the refiner crops from. The GT comes from scene_gt.json,
// which instances are drawn from scene_gt_info.json's visib_fract, the intrinsics from scene_camera.json.
//
// The images are chosen per scene as `dpod eval` chooses them (the first `max_images` in im_id order
// after skipping `skip_images`, counting images with an instance at eval's default visibility), so a
// refiner trained with --images N is evaluated on held-out images with `dpod eval --skip-images N`.
#pragma once
#include <Eigen/Core>
#include <memory>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <random>
#include <string>
#include <vector>

#include "pipeline/bop_eval.h"
#include "pipeline/refiner.h"

namespace dpod::render {

// Real training images of a BOP dataset, for the refiner (here) and the detector (detector_bop_data.h).
struct BopTrainingSource {
  std::string dataset;     // "": synthetic training data
  std::string split = kDefaultSplit;  // the dataset's folder of scenes (test, train_pbr, ...)
  int max_images = 0;      // per scene, after the skipped ones; 0: all
  int skip_images = 0;     // per scene, the first ones left out
  double min_visib =
      0.3;  // refiner: instances less visible than this are not drawn (LM-O's are often occluded)
  bool jitter = true;      // brightness, contrast and saturation jitter and Gaussian noise per image
  bool enabled() const { return !dataset.empty(); }
  nlohmann::json to_json() const;
  static BopTrainingSource from_json(const nlohmann::json& j);  // {} or null: disabled
};

// The drawn instances: items[n] (object index, image slice, intrinsics, initial pose) with its true pose.
struct RefinerSample {
  std::vector<RefineItem> items;
  std::vector<Eigen::Matrix3d> R;
  std::vector<Eigen::Vector3d> t;
};

class BopRefinerData {
 public:
  // `objects`: the refiner's objects; instances of other objects are not drawn. Throws std::runtime_error
  // naming the problem: missing dataset files, no instance of a known object passing the selection, or
  // images of different sizes.
  BopRefinerData(vk::Device& device, const BopTrainingSource& source,
                 const std::vector<RefinerObject>& objects);

  // `count` instances drawn uniformly with replacement; their images are uploaded into images().
  RefinerSample sample(int count, double rot_deg, double trans_frac, std::mt19937_64& rng);
  const vk::Tensor& images() const { return *images_; }

  size_t instance_count() const { return pool_.size(); }
  size_t image_count() const { return images_list_.size(); }
  const std::vector<EvalImage>& eval_images() const { return images_list_; }

 private:
  const cv::Mat& bgr(size_t image);  // read on first use, then kept (LM-O's 100 images: 92 MB)
  vk::Device& device_;
  BopTrainingSource source_;
  std::vector<EvalImage> images_list_;
  std::vector<cv::Mat> bgr_;
  struct Instance {
    size_t image = 0, gt = 0;
    int object = 0;  // index into the refiner's objects
  };
  std::vector<Instance> pool_;
  std::vector<Eigen::Vector3d> centres_;  // per refiner object
  int width_ = 0, height_ = 0;
  std::unique_ptr<vk::Tensor> images_;
};

// BGR CV_8UC3 -> 3 x H x W RGB in [0, 1], appended to `chw`; with `rng`, jittered as the synthetic images
// are (SynthConfig's default ranges, in shaders/synth_composite.comp's order): brightness x 1 + U(-0.25,
// 0.25), contrast about 0.5 x 1 + U(-0.25, 0.25), saturation x 1 + U(-0.3, 0.3), Gaussian noise of sigma
// U(0, 0.03), clamped to [0, 1].
void append_rgb(const cv::Mat& bgr, std::vector<float>& chw, std::mt19937_64* rng);

}  // namespace dpod::render
