#include "pipeline/refiner_bop_data.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <stdexcept>

#include "pose/refine_pose.h"

namespace dpod::render {

nlohmann::json BopTrainingSource::to_json() const {
  if (!enabled()) return nullptr;
  return {{"dataset", dataset},         {"split", split},         {"max_images", max_images},
          {"skip_images", skip_images}, {"min_visib", min_visib}, {"jitter", jitter}};
}

BopTrainingSource BopTrainingSource::from_json(const nlohmann::json& j) {
  BopTrainingSource s;
  if (!j.is_object()) return s;
  s.dataset = j.value("dataset", std::string());
  s.split = j.value("split", kDefaultSplit);  // files from before the option: test/
  s.max_images = j.value("max_images", 0);
  s.skip_images = j.value("skip_images", 0);
  s.min_visib = j.value("min_visib", s.min_visib);
  s.jitter = j.value("jitter", true);
  return s;
}

namespace {

// Standard normal draws for the image noise: a table indexed by a xorshift, since std::normal_distribution
// per pixel would cost more than the rest of a step (8 images x 0.9 M values).
const std::vector<float>& gaussian_table() {
  static const std::vector<float> table = [] {
    std::mt19937_64 rng(0x6A09E667F3BCC909ull);
    std::normal_distribution<float> n(0.f, 1.f);
    std::vector<float> t(1 << 16);
    for (float& v : t) v = n(rng);
    return t;
  }();
  return table;
}

}  // namespace

void append_rgb(const cv::Mat& bgr, std::vector<float>& chw, std::mt19937_64* rng) {
  if (bgr.type() != CV_8UC3) throw std::runtime_error("refiner data: expects a CV_8UC3 image");
  const int H = bgr.rows, W = bgr.cols;
  const size_t plane = static_cast<size_t>(H) * W, base = chw.size();
  chw.resize(base + 3 * plane);
  float bright = 1, contrast = 1, sat = 1, sigma = 0;
  uint64_t state = 1;
  if (rng) {
    std::uniform_real_distribution<float> u(-1.f, 1.f);
    bright = 1 + 0.25f * u(*rng), contrast = 1 + 0.25f * u(*rng), sat = 1 + 0.3f * u(*rng);
    sigma = 0.03f * (0.5f + 0.5f * u(*rng));
    state = (*rng)() | 1;
  }
  const auto& gauss = gaussian_table();
  for (int y = 0; y < H; ++y) {
    const auto* row = bgr.ptr<cv::Vec3b>(y);
    for (int x = 0; x < W; ++x) {
      float c[3] = {row[x][2] / 255.0f, row[x][1] / 255.0f, row[x][0] / 255.0f};
      if (rng) {
        for (float& v : c) v = (v * bright - 0.5f) * contrast + 0.5f;
        const float luma = 0.299f * c[0] + 0.587f * c[1] + 0.114f * c[2];
        for (float& v : c) {
          state ^= state << 13, state ^= state >> 7, state ^= state << 17;
          v = std::clamp(luma + sat * (v - luma) + sigma * gauss[state & 0xFFFF], 0.f, 1.f);
        }
      }
      const size_t i = base + static_cast<size_t>(y) * W + x;
      for (int k = 0; k < 3; ++k) chw[i + k * plane] = c[k];
    }
  }
}

BopRefinerData::BopRefinerData(vk::Device& device, const BopTrainingSource& source,
                               const std::vector<RefinerObject>& objects)
    : device_(device), source_(source) {
  EvalSelection sel;  // eval's default visibility, so that --images / --skip-images split as dpod eval does
  sel.split = source.split;
  sel.max_images = source.max_images;
  sel.skip_images = source.skip_images;
  std::map<int, int> index;  // obj_id -> the refiner's object
  for (size_t i = 0; i < objects.size(); ++i) {
    index[objects[i].obj_id] = static_cast<int>(i);
    centres_.push_back(objects[i].centre);
  }
  for (int scene : dataset_scenes(source.dataset, source.split))
    for (auto& im : load_eval_images(source.dataset, scene, sel)) images_list_.push_back(std::move(im));
  for (size_t i = 0; i < images_list_.size(); ++i) {
    const EvalImage& im = images_list_[i];
    if (i > 0 && (im.width != width_ || im.height != height_))
      throw std::runtime_error(source.dataset + ": images of different sizes (" + std::to_string(width_) +
                               "x" + std::to_string(height_) + " and " + std::to_string(im.width) + "x" +
                               std::to_string(im.height) + "); train on one camera at a time");
    width_ = im.width, height_ = im.height;
    for (size_t g = 0; g < im.gts.size(); ++g) {
      const auto it = index.find(im.gts[g].obj_id);
      if (it != index.end() && im.visib_fract[g] >= source.min_visib) pool_.push_back({i, g, it->second});
    }
  }
  if (pool_.empty())
    throw std::runtime_error(
        source.dataset +
        ": no GT instance of the refiner's objects with visib_fract >= " + std::to_string(source.min_visib) +
        " in the " + std::to_string(images_list_.size()) + " selected images");
  bgr_.resize(images_list_.size());
}

const cv::Mat& BopRefinerData::bgr(size_t image) {
  cv::Mat& m = bgr_.at(image);
  if (m.empty()) {
    const EvalImage& im = images_list_[image];
    m = cv::imread(im.rgb_path, cv::IMREAD_COLOR);
    if (m.empty()) throw std::runtime_error("cannot read image " + im.rgb_path);
    if (m.cols != im.width || m.rows != im.height)
      throw std::runtime_error(im.rgb_path + " is " + std::to_string(m.cols) + "x" + std::to_string(m.rows) +
                               ", camera.json says " + std::to_string(im.width) + "x" +
                               std::to_string(im.height));
  }
  return m;
}

RefinerSample BopRefinerData::sample(int count, double rot_deg, double trans_frac, std::mt19937_64& rng) {
  std::uniform_int_distribution<size_t> pick(0, pool_.size() - 1);
  RefinerSample s;
  std::map<size_t, int> slice;  // image -> its slice in the batch, in order of first use
  for (int n = 0; n < count; ++n) {
    const Instance& inst = pool_[pick(rng)];
    const auto [it, added] = slice.emplace(inst.image, static_cast<int>(slice.size()));
    const EvalImage& im = images_list_[inst.image];
    const pose::GtPose& gt = im.gts[inst.gt];
    RefineItem item;
    item.object = inst.object;
    item.image = it->second;
    item.K = im.K;
    pose::perturb_pose(gt.R, gt.t, centres_[static_cast<size_t>(inst.object)], rot_deg, trans_frac, rng,
                       item.R, item.t);
    s.items.push_back(item);
    s.R.push_back(gt.R);
    s.t.push_back(gt.t);
  }
  std::vector<size_t> order(slice.size());
  for (const auto& [image, k] : slice) order[static_cast<size_t>(k)] = image;
  // One slice per drawn instance at most, so the tensor keeps its size from step to step (the slices after
  // the distinct images are zeros: no item points at them).
  const size_t slice_floats = 3 * static_cast<size_t>(width_) * height_;
  std::vector<float> chw;
  chw.reserve(static_cast<size_t>(count) * slice_floats);
  for (size_t image : order) append_rgb(bgr(image), chw, source_.jitter ? &rng : nullptr);
  const vk::Shape shape{count, 3, height_, width_};
  if (!images_ || images_->shape() != shape) images_ = std::make_unique<vk::Tensor>(device_, shape);
  chw.resize(static_cast<size_t>(count) * slice_floats, 0.f);
  images_->upload(chw);
  return s;
}

}  // namespace dpod::render
