#include "pipeline/zoom.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "pipeline/detector_training.h"

namespace dpod::render {

CropWindow crop_window(const cv::Rect& box, double context, int width, int height) {
  if (width < 1 || height < 1) throw std::invalid_argument("crop_window: empty crop size");
  if (!(context > 0)) throw std::invalid_argument("crop_window: the context must be > 0");
  const double side = std::max({double(box.width), double(box.height), 1.0}) * context;
  CropWindow w;
  w.scale = std::min(width, height) / side;
  // The box's centre (pixel centres at whole numbers) at the crop's centre.
  const double cx = box.x + 0.5 * box.width - 0.5, cy = box.y + 0.5 * box.height - 0.5;
  w.x0 = cx - 0.5 * (width - 1) / w.scale;
  w.y0 = cy - 0.5 * (height - 1) / w.scale;
  return w;
}

Eigen::Matrix3d crop_intrinsics(const Eigen::Matrix3d& K, const CropWindow& w) {
  Eigen::Matrix3d A = Eigen::Matrix3d::Identity();
  A(0, 0) = A(1, 1) = w.scale;
  A(0, 2) = -w.scale * w.x0, A(1, 2) = -w.scale * w.y0;
  return A * K;
}

cv::Mat crop_image(const cv::Mat& bgr, const CropWindow& w, int width, int height) {
  if (bgr.empty() || bgr.type() != CV_8UC3) throw std::invalid_argument("crop_image: expects a CV_8UC3 image");
  cv::Mat src = bgr;
  if (w.scale < 0.8) {  // anti-aliasing: about half a crop pixel of blur in original pixels
    const double sigma = 0.5 * std::sqrt(1 / (w.scale * w.scale) - 1);
    cv::GaussianBlur(bgr, src, cv::Size(), sigma, sigma, cv::BORDER_REPLICATE);
  }
  const cv::Matx23d M(w.scale, 0, -w.scale * w.x0, 0, w.scale, -w.scale * w.y0);
  cv::Mat out;
  cv::warpAffine(src, out, M, cv::Size(width, height), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  return out;
}

Eigen::Vector2f uncrop_pixel(const Eigen::Vector2f& p, const CropWindow& w) {
  return {float(p.x() / w.scale + w.x0), float(p.y() / w.scale + w.y0)};
}

double zoom_context(const DetectorModel& model) {
  const auto& md = model.network.metadata;
  const DetectorTrainingSettings s =
      DetectorTrainingSettings::from_json(md.value("training", nlohmann::json::object()));
  if (!(s.max_fill > 0))
    throw std::runtime_error("not a zoom model: it was not trained on object crops (dpod train --fill)");
  return 1 / (0.7 * 0.5 * (s.min_fill + s.max_fill));
}

namespace {

// The crop's detection of the object the crop is centred on: the largest region (most correspondences)
// weighted by its box centre's distance to the crop's centre (Gaussian, sigma a quarter of the crop). Its
// class may differ from the first network's: the crop sees the object 4-8 times larger.
const DetectedInstance* centre_instance(const DetectionResult& c, int W, int H) {
  const DetectedInstance* best = nullptr;
  double best_score = 0;
  const double sigma = 0.25 * std::min(W, H);
  for (const DetectedInstance& d : c.instances) {
    const cv::Rect& b = d.pose.bbox;
    const double dx = b.x + 0.5 * b.width - 0.5 * W, dy = b.y + 0.5 * b.height - 0.5 * H;
    const double score =
        double(d.pose.correspondences) * std::exp(-(dx * dx + dy * dy) / (2 * sigma * sigma));
    if (score > best_score) best_score = score, best = &d;
  }
  return best;
}

}  // namespace

ZoomStage::ZoomStage(vk::Device& device, const DetectorModel& crop_model, DetectorOptions options)
    : context_(zoom_context(crop_model)) {
  detector_ = std::make_unique<Detector>(device, crop_model, options);
}

ZoomStage::~ZoomStage() = default;

void ZoomStage::apply(const cv::Mat& bgr, const Eigen::Matrix3d& K, DetectionResult& result,
                      std::vector<cv::Mat>* overlays) {
  const int W = detector_->input_width(), H = detector_->input_height();
  for (DetectedInstance& inst : result.instances) {
    const CropWindow w = crop_window(inst.pose.bbox, context_, W, H);
    const cv::Mat cropped = crop_image(bgr, w, W, H);
    const Eigen::Matrix3d Kc = crop_intrinsics(K, w);
    const DetectionResult c = detector_->detect(cropped, Kc);
    if (overlays) overlays->push_back(detection_overlay(cropped, c, detector_->model(), Kc));
    ++crops_;
    result.times.upload += c.times.upload, result.times.network += c.times.network;
    result.times.decode += c.times.decode, result.times.pnp += c.times.pnp;
    const DetectedInstance* found = centre_instance(c, W, H);
    if (!found) continue;
    ++confirmed_;
    DetectedInstance z = *found;
    for (auto& p : z.correspondences.pixels) p = uncrop_pixel(p, w);
    const Eigen::Vector2f a = uncrop_pixel({float(z.pose.bbox.x), float(z.pose.bbox.y)}, w);
    const Eigen::Vector2f b = uncrop_pixel({float(z.pose.bbox.br().x), float(z.pose.bbox.br().y)}, w);
    z.pose.bbox = cv::Rect(cv::Point(int(std::floor(a.x())), int(std::floor(a.y()))),
                           cv::Point(int(std::ceil(b.x())), int(std::ceil(b.y()))));
    inst = std::move(z);
  }
  sort_instances(result.instances);
}

}  // namespace dpod::render
