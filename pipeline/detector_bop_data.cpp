#include "pipeline/detector_bop_data.h"

#include <algorithm>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "pipeline/corr_eval.h"
#include "runtime/sequence.h"

namespace dpod::render {

BopDetectorData::BopDetectorData(Renderer& renderer, const BopTrainingSource& source,
                                 std::vector<SynthObject> objects, std::vector<int> obj_ids, int width,
                                 int height)
    : renderer_(renderer),
      source_(source),
      objects_(std::move(objects)),
      obj_ids_(std::move(obj_ids)),
      width_(width),
      height_(height) {
  if (objects_.empty() || objects_.size() != obj_ids_.size())
    throw std::invalid_argument("BopDetectorData: one BOP id per object, at least one object");
  if (width_ < 1 || height_ < 1) throw std::invalid_argument("BopDetectorData: empty input size");
  EvalSelection sel;  // eval's default selection, so that --images / --skip-images split as dpod eval does
  sel.split = source.split;
  sel.max_images = source.max_images;
  sel.skip_images = source.skip_images;
  for (int scene : dataset_scenes(source.dataset, source.split))
    for (auto& im : load_eval_images(source.dataset, scene, sel)) {
      size_t known = 0;
      for (const auto& gt : im.gts)
        known += std::find(obj_ids_.begin(), obj_ids_.end(), gt.obj_id) != obj_ids_.end();
      if (known == 0) continue;  // nothing to learn from it
      instances_ += known;
      images_.push_back(std::move(im));
    }
  if (images_.empty())
    throw std::runtime_error(source.dataset + ": no selected image shows one of the detector's objects");
  cache_.resize(images_.size());
}

bool BopDetectorData::has_visible_masks(const EvalImage& im) {
  return std::filesystem::is_directory(std::filesystem::path(im.scene_path) / "mask_visib");
}

void BopDetectorData::cut_to_visible(const EvalImage& im, const cv::Mat& instance, cv::Mat& class_id) const {
  if (!has_visible_masks(im)) return;
  for (size_t k = 0; k < im.gts.size(); ++k) {
    if (std::find(obj_ids_.begin(), obj_ids_.end(), im.gts[k].obj_id) == obj_ids_.end()) continue;
    // A scene with visible masks has them for every instance (BOP writes them all); a missing one would
    // leave that instance uncut, and unknown occluders without a model (below) undrawn: refused.
    const std::string path = im.mask_visib_path(k);
    if (!std::filesystem::exists(path))
      throw std::runtime_error(path +
                               " is missing (the scene has mask_visib/, so every instance needs its mask)");
    const cv::Mat visib = cv::imread(path, cv::IMREAD_GRAYSCALE);
    if (visib.empty()) throw std::runtime_error("cannot read mask " + path);
    if (visib.cols != im.width || visib.rows != im.height)
      throw std::runtime_error(path + " is " + std::to_string(visib.cols) + "x" + std::to_string(visib.rows) +
                               ", its image " + std::to_string(im.width) + "x" + std::to_string(im.height));
    // The fraction of each input pixel's image pixels that are visible, as the image itself is resized;
    // a pixel counts as the object's when most of it is.
    cv::Mat small;
    cv::resize(visib, small, class_id.size(), 0, 0, cv::INTER_AREA);
    for (int y = 0; y < class_id.rows; ++y)
      for (int x = 0; x < class_id.cols; ++x)
        if (instance.at<uint16_t>(y, x) == k + 1 && small.at<uint8_t>(y, x) < 128)
          class_id.at<uint16_t>(y, x) = 0;
  }
}

BopDetectorData::Cached BopDetectorData::cached(size_t index) {
  std::optional<Cached>& c = cache_.at(index);
  if (c) return *c;
  const EvalImage& im = images_[index];
  const cv::Mat bgr = cv::imread(im.rgb_path, cv::IMREAD_COLOR);
  if (bgr.empty()) throw std::runtime_error("cannot read image " + im.rgb_path);
  if (bgr.cols != im.width || bgr.rows != im.height)
    throw std::runtime_error(im.rgb_path + " is " + std::to_string(bgr.cols) + "x" +
                             std::to_string(bgr.rows) + ", its camera says " + std::to_string(im.width) +
                             "x" + std::to_string(im.height));
  Cached out;
  const double sx = double(width_) / bgr.cols, sy = double(height_) / bgr.rows;
  out.bgr = resize_to_input(bgr, width_, height_);  // as inference resizes it
  std::vector<Object> drawn;
  const bool masks = has_visible_masks(im);
  for (size_t k = 0; k < im.gts.size(); ++k) {
    const pose::GtPose& gt = im.gts[k];
    const auto it = std::find(obj_ids_.begin(), obj_ids_.end(), gt.obj_id);
    std::shared_ptr<const GpuMesh> mesh;
    uint16_t class_id = 0;
    Pose pose{gt.R, gt.t};
    if (it != obj_ids_.end()) {
      const SynthObject& o = objects_[size_t(it - obj_ids_.begin())];
      mesh = o.mesh, class_id = o.class_id;
      pose = canonical_pose(pose, o.symmetries);  // targets as the synthetic images draw them
    } else {
      if (!occluders_)
        occluders_ = std::make_unique<ModelCache>(
            renderer_, (std::filesystem::path(source_.dataset) / "models").string());
      // With visible masks the cut removes what this object hides, so it is drawn only when its model is
      // there (BOP's LM-O train_pbr is LM's, with all 15 LM objects; LM-O's models/ has 8). Without them it
      // must be drawn, and a missing model is an error naming the file.
      if (masks && !std::filesystem::exists(occluders_->path(gt.obj_id))) continue;
      mesh = occluders_->gpu(gt.obj_id);
    }
    drawn.push_back({mesh, pose.R, pose.t, class_id, uint16_t(k + 1)});
  }
  RenderOptions opt;
  opt.rgb = opt.depth = false;
  const Frame f =
      renderer_.render(Camera::from_K(scale_intrinsics(im.K, sx, sy), width_, height_), drawn, opt);
  out.class_id = f.object_id, out.uv = f.uv;
  cut_to_visible(im, f.instance_id, out.class_id);
  if (cached_ < kMaxCached) c = out, ++cached_;  // past that, read and render again when drawn
  return out;
}

std::vector<size_t> BopDetectorData::fill(int count, int first, vk::Tensor& image, vk::Tensor& mask,
                                          vk::Tensor& u, vk::Tensor& v, std::mt19937_64& rng) {
  const int64_t B = image.shape()[0];
  if (count < 1 || first < 0 || first + count > B)
    throw std::invalid_argument("BopDetectorData::fill: slices outside the batch");
  for (const vk::Tensor* t : {&image, &mask, &u, &v})
    if (t->shape()[0] != B || t->shape()[2] != height_ || t->shape()[3] != width_ ||
        t->shape()[1] != (t == &image ? 3 : 1))
      throw std::invalid_argument("BopDetectorData::fill: batch tensors of another shape");
  std::uniform_int_distribution<size_t> pick(0, images_.size() - 1);
  std::vector<size_t> drawn(static_cast<size_t>(count));
  for (size_t& d : drawn) d = pick(rng);
  const size_t plane = size_t(width_) * height_;
  std::vector<float> rgb, labels[3];
  rgb.reserve(size_t(count) * 3 * plane);
  for (auto& l : labels) l.reserve(size_t(count) * plane);
  for (size_t index : drawn) {
    const Cached c = cached(index);
    append_rgb(c.bgr, rgb, source_.jitter ? &rng : nullptr);
    for (int y = 0; y < height_; ++y)
      for (int x = 0; x < width_; ++x) {
        const uint16_t id = c.class_id.at<uint16_t>(y, x);
        const cv::Vec2b q = c.uv.at<cv::Vec2b>(y, x);
        labels[0].push_back(float(id));
        labels[1].push_back(id ? float(q[0]) : 0.f);
        labels[2].push_back(id ? float(q[1]) : 0.f);
      }
  }
  vk::Tensor* dst[4] = {&image, &mask, &u, &v};
  const std::vector<float>* src[4] = {&rgb, &labels[0], &labels[1], &labels[2]};
  vk::Sequence seq(image.device());
  for (int k = 0; k < 4; ++k) {
    const vk::Shape shape{count, k == 0 ? 3 : 1, height_, width_};
    if (!staging_[k] || staging_[k]->shape() != shape)
      staging_[k] = std::make_unique<vk::Tensor>(image.device(), shape);
    staging_[k]->upload(*src[k]);
    const uint64_t slice = uint64_t(shape[1]) * plane * sizeof(float);
    seq.copy(staging_[k]->buffer(), dst[k]->buffer(), slice * count, 0, slice * first);
  }
  seq.submit();
  return drawn;
}

}  // namespace dpod::render
