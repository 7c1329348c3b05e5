// Real training data for the detector (dpod train --dataset): the images of a BOP dataset, resized to the
// network's input size as dpod eval and eval-corr feed them (K scaled alike, pipeline/corr_eval.h), jittered
// as the synthetic images are (append_rgb), with the ID mask and (u, v) targets rendered from the GT poses
// through the detector's own correspondence meshes, so that a class means the point of the model's table.
//
// GT instances of objects the detector does not know are drawn as occluders (class 0) from the dataset's
// models. Occluders that are not annotated at all (LM-O's benchvise) are cut out with BOP's mask_visib
// files where the split has them (SCENE/mask_visib/IM_GT.png: what of the instance is visible): a pixel of
// the render that is mostly outside its instance's visible mask becomes background. With those masks,
// unknown GT objects without a model in DIR/models are not drawn (the cut removes what they hide). Without
// them (LM-O's test split in ../shared), the pixels such occluders hide keep the label of the object behind
// them. The images are chosen per scene as dpod eval chooses them (BopTrainingSource: --split, --images /
// --skip-images), so a detector trained with --images N is evaluated on held-out images with
// `eval --skip-images N` and `eval-corr --skip-images N`.
#pragma once
#include <memory>
#include <optional>
#include <random>
#include <vector>

#include "pipeline/bop_eval.h"
#include "renderer/bop_scene.h"
#include "pipeline/refiner_bop_data.h"
#include "pipeline/synthetic.h"

namespace dpod::render {

class BopDetectorData {
 public:
  // `objects` (class ids and correspondence meshes) with their BOP ids `obj_ids`, in the same order; the
  // targets are made at width x height (the network's input), objects with symmetries at the canonical_pose
  // of their GT pose (SynthObject::symmetries: give them only where the training draws canonical poses).
  // Throws std::runtime_error naming the problem: missing dataset files, or no image with an instance of
  // the detector's objects.
  BopDetectorData(Renderer& renderer, const BopTrainingSource& source, std::vector<SynthObject> objects,
                  std::vector<int> obj_ids, int width, int height);

  // Draws `count` images uniformly with replacement and writes them into slices [first, first + count) of
  // the batch tensors: image B x 3 x H x W in [0, 1] (jittered when the source says so), mask, u and v
  // B x 1 x H x W class values as floats (as SynthBatch's; u = v = 0 off the objects). Returns the indices
  // of the drawn images into images().
  std::vector<size_t> fill(int count, int first, vk::Tensor& image, vk::Tensor& mask, vk::Tensor& u,
                           vk::Tensor& v, std::mt19937_64& rng);

  const std::vector<EvalImage>& images() const { return images_; }
  size_t instance_count() const { return instances_; }  // GT instances of the detector's objects

 private:
  struct Cached {
    cv::Mat bgr;       // resized to the input size
    cv::Mat class_id;  // CV_16U
    cv::Mat uv;        // CV_8UC2
  };
  // Read and rendered on first use, then kept, for the first kMaxCached images drawn (at 320 x 240 about
  // 0.5 MB each: LM-O's 100 images take 50 MB, and the bound 1 GB).
  Cached cached(size_t image);
  // Whether the image's scene has BOP's visible masks (SCENE/mask_visib/).
  static bool has_visible_masks(const EvalImage& im);
  // Sets class 0 where a known instance (`instance` id k + 1 of the render) is mostly outside its mask_visib.
  void cut_to_visible(const EvalImage& im, const cv::Mat& instance, cv::Mat& class_id) const;
  static constexpr size_t kMaxCached = 2048;
  size_t cached_ = 0;

  Renderer& renderer_;
  BopTrainingSource source_;
  std::vector<SynthObject> objects_;
  std::vector<int> obj_ids_;
  int width_, height_;
  std::vector<EvalImage> images_;
  size_t instances_ = 0;
  std::vector<std::optional<Cached>> cache_;
  std::unique_ptr<ModelCache> occluders_;  // the dataset's models of the objects the detector does not know
  std::unique_ptr<vk::Tensor> staging_[4];
};

}  // namespace dpod::render
