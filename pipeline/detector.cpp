#include "pipeline/detector.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "runtime/tensor.h"

namespace dpod::render {

namespace {
using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}
}  // namespace

const DetectedInstance* DetectionResult::best(int obj_id) const {
  const DetectedInstance* b = nullptr;
  for (const auto& d : instances)
    if (d.pose.obj_id == obj_id && (!b || d.pose.confidence > b->pose.confidence)) b = &d;
  return b;
}

Detector::Detector(vk::Device& device, const DetectorModel& model, DetectorOptions options)
    : model_(model), options_(options) {
  if (model.objects.empty()) throw std::runtime_error("detector: the model has no objects");
  std::tie(width_, height_) = detector_input_size(model);
  predictor_ = std::make_unique<HeadPredictor>(device, detector_network(model), options_.sparse_heads);
  stride_ = predictor_->stride(width_, height_);
  input_ = std::make_unique<vk::Tensor>(device, vk::Shape{1, 3, height_, width_});
  for (const auto& o : model.objects) {
    tables_[o.class_id] = o.table;
    class_to_obj_[o.class_id] = o.obj_id;
  }
}

Detector::~Detector() = default;

bool Detector::predictor_sparse() const {
  return predictor_->sparse();
}

DetectionResult Detector::detect(const cv::Mat& bgr, const Eigen::Matrix3d& K) {
  if (bgr.empty() || bgr.type() != CV_8UC3) throw std::invalid_argument("detector: expects a CV_8UC3 image");
  auto t0 = Clock::now();
  image_to_chw(bgr, width_, height_, chw_);
  input_->upload(chw_);
  const double upload = ms_since(t0);
  t0 = Clock::now();
  std::vector<HeadMaps> maps = predictor_->predict(*input_);
  const double network = ms_since(t0);
  DetectionResult r = detect_from_maps(std::move(maps.at(0)), K, bgr.size());
  r.times.upload = upload, r.times.network = network;
  return r;
}

double Detector::head_pixel_px(cv::Size original_size) const {
  return stride_ * std::max(double(original_size.width) / width_, double(original_size.height) / height_);
}

DetectionResult Detector::detect_from_maps(HeadMaps maps, const Eigen::Matrix3d& K,
                                           cv::Size original_size) const {
  const cv::Size head(width_ / stride_, height_ / stride_);
  for (const cv::Mat* m : {&maps.cls, &maps.u, &maps.v})
    if (m->size() != head || m->type() != CV_32S)
      throw std::invalid_argument("detector: head maps must be CV_32S of " + std::to_string(head.width) +
                                  "x" + std::to_string(head.height));
  if (original_size.width < 1 || original_size.height < 1)
    throw std::invalid_argument("detector: empty original image size");
  DetectionResult r;
  r.input_width = width_, r.input_height = height_;
  r.scale_x = double(width_) / original_size.width, r.scale_y = double(height_) / original_size.height;
  auto t0 = Clock::now();
  cv::Mat u8, v8;
  maps.u.convertTo(u8, CV_8U);  // saturating; the heads have 256 classes
  maps.v.convertTo(v8, CV_8U);
  pose::DecodeOptions dec;
  dec.min_region_px = options_.min_region_px;
  dec.pixel_scale = stride_;
  dec.pixel_centre = 0.5 - 0.5 * stride_;  // map pixel x at input pixel stride * x
  std::vector<pose::Region> regions = pose::decode_regions(maps.cls, u8, v8, tables_, dec);
  r.regions = int(regions.size());
  // Input pixels back to the original image: the inverse of cv::resize's x' = (x + 0.5) s - 0.5, so the
  // original K applies and the RANSAC threshold is in original pixels.
  const float ix = float(1 / r.scale_x), iy = float(1 / r.scale_y);
  for (auto& reg : regions) {
    for (auto& p : reg.correspondences.pixels) p = {(p.x() + 0.5f) * ix - 0.5f, (p.y() + 0.5f) * iy - 0.5f};
    const cv::Rect b = reg.bbox;
    reg.bbox =
        cv::Rect(int(b.x * ix), int(b.y * iy), int(std::ceil(b.width * ix)), int(std::ceil(b.height * iy)));
  }
  r.times.decode = ms_since(t0);
  t0 = Clock::now();
  pose::RansacPnpOptions ransac = options_.ransac;
  if (options_.threshold_head_px > 0)
    ransac.threshold_px = options_.threshold_head_px * head_pixel_px(original_size);
  for (auto& reg : regions) {
    std::optional<pose::Detection> d = pose::estimate_pose(reg.correspondences, K, ransac);
    if (!d) continue;
    d->class_id = reg.class_id;
    const auto id = class_to_obj_.find(reg.class_id);
    d->obj_id = id == class_to_obj_.end() ? reg.class_id : id->second;
    d->bbox = reg.bbox;
    r.instances.push_back({*d, std::move(reg.correspondences)});
  }
  sort_instances(r.instances);
  r.times.pnp = ms_since(t0);
  r.maps = std::move(maps);
  return r;
}

void sort_instances(std::vector<DetectedInstance>& instances) {
  std::stable_sort(instances.begin(), instances.end(), [](const auto& a, const auto& b) {
    return a.pose.obj_id != b.pose.obj_id ? a.pose.obj_id < b.pose.obj_id
                                          : a.pose.confidence > b.pose.confidence;
  });
}

DetectorModel load_model_file(const std::string& path) {
  if (!std::filesystem::exists(path)) throw std::runtime_error("model file not found: " + path);
  if (!std::filesystem::is_regular_file(path)) throw std::runtime_error("not a model file: " + path);
  try {
    return load_detector_model(path);
  } catch (const std::exception& e) {
    throw std::runtime_error("cannot load the DPOD model " + path + ": " + e.what());
  }
}

std::vector<Eigen::Vector3f> table_box_corners(const pose::CorrespondenceTable& table) {
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(1e30f), hi = -lo;
  for (size_t i = 0; i < table.points.size(); ++i)
    if (i < table.valid.size() && table.valid[i])
      lo = lo.cwiseMin(table.points[i]), hi = hi.cwiseMax(table.points[i]);
  if (lo.x() > hi.x()) return {};
  std::vector<Eigen::Vector3f> c;
  for (int k = 0; k < 8; ++k)
    c.emplace_back(k & 1 ? hi.x() : lo.x(), k & 2 ? hi.y() : lo.y(), k & 4 ? hi.z() : lo.z());
  return c;
}

void draw_box(cv::Mat& image, const std::vector<Eigen::Vector3f>& corners, const Eigen::Matrix3d& R,
              const Eigen::Vector3d& t, const Eigen::Matrix3d& K, const cv::Scalar& colour, int thickness) {
  if (corners.size() != 8) return;
  std::vector<cv::Point> p(8);
  for (int k = 0; k < 8; ++k) {
    const Eigen::Vector3d c = R * corners[k].cast<double>() + t;
    if (c.z() <= 1) return;  // behind the camera: nothing sensible to draw
    const Eigen::Vector3d q = K * c;
    p[k] = cv::Point(int(std::lround(q.x() / q.z())), int(std::lround(q.y() / q.z())));
  }
  for (int a = 0; a < 8; ++a)
    for (int bit : {1, 2, 4})
      if (!(a & bit)) cv::line(image, p[a], p[a | bit], colour, thickness, cv::LINE_AA);
}

cv::Mat colour_classes(const cv::Mat& cls, cv::Size size) {
  cv::Mat out(cls.size(), CV_8UC3, cv::Scalar(0, 0, 0));
  for (int y = 0; y < cls.rows; ++y)
    for (int x = 0; x < cls.cols; ++x) {
      const int c = cls.at<int>(y, x);
      if (c <= 0) continue;
      // Well separated hues per class id.
      const uint32_t h = uint32_t(c) * 2654435761u;
      out.at<cv::Vec3b>(y, x) = cv::Vec3b(uint8_t(64 + (h >> 8) % 192), uint8_t(64 + (h >> 16) % 192),
                                          uint8_t(64 + (h >> 24) % 192));
    }
  cv::Mat big;
  cv::resize(out, big, size, 0, 0, cv::INTER_NEAREST);
  return big;
}

cv::Mat class_map_image(const cv::Mat& map, const cv::Mat& cls, cv::Size size) {
  cv::Mat g(map.size(), CV_8U, cv::Scalar(0));
  for (int y = 0; y < map.rows; ++y)
    for (int x = 0; x < map.cols; ++x)
      if (cls.at<int>(y, x) > 0) g.at<uint8_t>(y, x) = uint8_t(std::clamp(map.at<int>(y, x), 0, 255));
  cv::Mat c, big;
  cv::applyColorMap(g, c, cv::COLORMAP_JET);
  c.setTo(cv::Scalar(0, 0, 0), cls <= 0);
  cv::resize(c, big, size, 0, 0, cv::INTER_NEAREST);
  return big;
}

cv::Mat detection_overlay(const cv::Mat& bgr, const DetectionResult& r, const DetectorModel& model,
                          const Eigen::Matrix3d& K, const std::vector<pose::GtPose>* gts) {
  cv::Mat img = bgr.clone();
  auto corners = [&](int obj_id) -> std::vector<Eigen::Vector3f> {
    for (const auto& o : model.objects)
      if (o.obj_id == obj_id) return table_box_corners(o.table);
    return {};
  };
  if (gts)
    for (const auto& g : *gts) draw_box(img, corners(g.obj_id), g.R, g.t, K, cv::Scalar(0, 200, 0));
  for (const auto& d : r.instances) {
    draw_box(img, corners(d.pose.obj_id), d.pose.R, d.pose.t, K, cv::Scalar(255, 80, 0));
    char label[64];
    std::snprintf(label, sizeof label, "%d %.2f", d.pose.obj_id, d.pose.confidence);
    cv::putText(img, label, d.pose.bbox.tl() + cv::Point(0, -3), cv::FONT_HERSHEY_SIMPLEX, 0.45,
                cv::Scalar(255, 80, 0), 1, cv::LINE_AA);
  }
  const cv::Size s = bgr.size();
  cv::Mat row;
  cv::hconcat(
      std::vector<cv::Mat>{img, colour_classes(r.maps.cls, s), class_map_image(r.maps.u, r.maps.cls, s),
                           class_map_image(r.maps.v, r.maps.cls, s)},
      row);
  return row;
}

}  // namespace dpod::render
