// dpod::Device, dpod::Detector and dpod::Refiner over the pipeline's Detector and Refiner (pipeline/), with
// the options the command line uses by default (dpod detect), so that a program gets what `dpod detect`
// prints for the same image.
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <string>

#include "api_internal.h"
#include "pipeline/detector.h"
#include "pipeline/refiner.h"
#include "pipeline/zoom.h"

namespace dpod {

namespace api {

Eigen::Matrix3d checked_K(const Matrix3& K) {
  for (double v : K)
    if (!std::isfinite(v)) throw Error("K has a value that is not finite");
  if (!(K[0] > 0 && K[4] > 0)) throw Error("K: the focal lengths K[0][0] and K[1][1] must be > 0");
  if (K[6] != 0 || K[7] != 0 || K[8] != 1) throw Error("K: the last row must be (0, 0, 1)");
  return to_eigen(K);
}

cv::Mat to_bgr(const ImageView& image) {
  constexpr int kMaxSide = 16384;
  if (!image.data) throw Error("the image has no data (null pointer)");
  if (image.width <= 0 || image.height <= 0 || image.width > kMaxSide || image.height > kMaxSide)
    throw Error("image size " + std::to_string(image.width) + "x" + std::to_string(image.height) +
                ": expects 1 to 16384 pixels a side");
  const size_t row = size_t(image.width) * 3, stride = image.stride ? image.stride : row;
  if (stride < row)
    throw Error("image stride " + std::to_string(stride) + " bytes is shorter than a row of " +
                std::to_string(row));
  const cv::Mat view(image.height, image.width, CV_8UC3, const_cast<std::uint8_t*>(image.data), stride);
  if (image.order == ChannelOrder::BGR) return view;  // the caller's pixels, read during the call only
  cv::Mat bgr;
  cv::cvtColor(view, bgr, cv::COLOR_RGB2BGR);
  return bgr;
}

}  // namespace api

using api::guarded;

Device::Device(const std::string& selector)
    : impl_(guarded([&] { return std::make_shared<Impl>(selector); })) {}
Device::~Device() = default;
std::string Device::name() const {
  return impl_->device.info().name;
}
std::vector<std::string> Device::list() {
  return guarded([] {
    std::vector<std::string> names;
    for (const auto& d : vk::list_devices()) names.push_back(d.name);
    return names;
  });
}

namespace {

// The objects of a detector or refiner model (both have obj_id, name, diameter and symmetric).
template <class Objects>
std::vector<ObjectInfo> object_infos(const Objects& objects) {
  std::vector<ObjectInfo> out;
  for (const auto& o : objects) out.push_back({o.obj_id, o.name, o.diameter, o.symmetric});
  return out;
}

}  // namespace

struct Detector::Impl {
  Impl(std::shared_ptr<Device::Impl> d, const std::string& path, const DetectorSettings& s)
      : device(std::move(d)), model(render::load_model_file(path)) {
    if (s.ransac_iterations < 1) throw Error("DetectorSettings::ransac_iterations must be >= 1");
    if (!(s.threshold_px >= 0)) throw Error("DetectorSettings::threshold_px must be >= 0");
    if (s.min_region_px < 1) throw Error("DetectorSettings::min_region_px must be >= 1");
    render::DetectorOptions o;
    o.ransac.iterations = s.ransac_iterations;
    if (s.threshold_px > 0)
      o.ransac.threshold_px = s.threshold_px;
    else
      o.threshold_head_px = 1;  // as dpod detect: one head pixel, in the image's pixels
    o.min_region_px = s.min_region_px;
    detector = std::make_unique<render::Detector>(device->device, model, o);
    if (!s.zoom_model.empty()) {
      zoom_model = render::load_model_file(s.zoom_model);
      try {
        zoom = std::make_unique<render::ZoomStage>(device->device, zoom_model, o);
      } catch (const std::runtime_error& e) {
        throw Error(s.zoom_model + ": " + e.what());
      }
    }
  }
  std::shared_ptr<Device::Impl> device;
  render::DetectorModel model, zoom_model;  // the detector and zoom keep references: declared before them
  std::unique_ptr<render::Detector> detector;
  std::unique_ptr<render::ZoomStage> zoom;
  StageTimes times;
};

Detector::Detector(const Device& device, const std::string& model_path, const DetectorSettings& settings)
    : impl_(guarded([&] { return std::make_unique<Impl>(device.impl_, model_path, settings); })) {}
Detector::~Detector() = default;
Detector::Detector(Detector&&) noexcept = default;
Detector& Detector::operator=(Detector&&) noexcept = default;

std::vector<Detection> Detector::detect(const ImageView& image, const Matrix3& K) {
  return guarded([&] {
    const cv::Mat bgr = api::to_bgr(image);
    const Eigen::Matrix3d k = api::checked_K(K);
    render::DetectionResult r = impl_->detector->detect(bgr, k);
    if (impl_->zoom) impl_->zoom->apply(bgr, k, r);
    impl_->times = {r.times.upload, r.times.network, r.times.decode, r.times.pnp, 0};
    const double spacing = impl_->detector->head_pixel_px(bgr.size());
    std::vector<Detection> out;
    for (const auto& inst : r.instances) {
      const pose::Detection& p = inst.pose;
      Detection d;
      d.object_id = p.obj_id;
      if (const render::ModelObject* o = impl_->model.by_class(p.class_id)) d.name = o->name;
      d.pose = {api::from_eigen(p.R), api::from_eigen(p.t)};
      d.confidence = p.confidence;
      d.box = {p.bbox.x, p.bbox.y, p.bbox.width, p.bbox.height};
      d.inliers = p.inliers;
      for (size_t i = 0; i < inst.correspondences.size(); ++i) {
        const auto& px = inst.correspondences.pixels[i];
        const auto& pt = inst.correspondences.points[i];
        d.image_points.push_back({px.x(), px.y()});
        d.model_points.push_back({pt.x(), pt.y(), pt.z()});
      }
      d.point_spacing_px = spacing;
      out.push_back(std::move(d));
    }
    return out;
  });
}

std::vector<ObjectInfo> Detector::objects() const {
  return object_infos(impl_->model.objects);
}
int Detector::input_width() const {
  return impl_->detector->input_width();
}
int Detector::input_height() const {
  return impl_->detector->input_height();
}
StageTimes Detector::last_times() const {
  return impl_->times;
}

struct Refiner::Impl {
  Impl(std::shared_ptr<Device::Impl> d, const std::string& path, const std::string& models)
      : device(std::move(d)),
        loaded(device->device, path, models),
        model(loaded.model),
        refiner(loaded.refiner) {}
  std::shared_ptr<Device::Impl> device;
  render::LoadedRefiner loaded;
  const render::RefinerModel& model;
  render::Refiner& refiner;
  StageTimes times;
};

Refiner::Refiner(const Device& device, const std::string& model_path, const std::string& models)
    : impl_(guarded([&] { return std::make_unique<Impl>(device.impl_, model_path, models); })) {}
Refiner::~Refiner() = default;
Refiner::Refiner(Refiner&&) noexcept = default;
Refiner& Refiner::operator=(Refiner&&) noexcept = default;

// As render::refine_detections (what dpod detect --refine does), from the public detections.
int Refiner::refine(const ImageView& image, const Matrix3& K, std::vector<Detection>& detections,
                    int iterations) {
  return guarded([&] {
    if (iterations < 0 || iterations > 100) throw Error("refine: iterations must be 0..100");
    const cv::Mat bgr = api::to_bgr(image);
    const Eigen::Matrix3d k = api::checked_K(K);
    std::vector<pose::Correspondences> corr(detections.size());
    std::vector<render::RefineItem> items;
    std::vector<size_t> which;
    for (size_t i = 0; i < detections.size(); ++i) {
      const Detection& d = detections[i];
      const int o = impl_->model.index_of(d.object_id);
      if (o < 0) continue;
      if (d.image_points.size() != d.model_points.size())
        throw Error("refine: detection " + std::to_string(i) + " has " +
                    std::to_string(d.image_points.size()) + " image points but " +
                    std::to_string(d.model_points.size()) + " model points");
      items.push_back({o, 0, k, api::to_eigen(d.pose.R), api::to_eigen(d.pose.t)});
      for (size_t j = 0; j < d.image_points.size(); ++j)
        corr[i].add({d.image_points[j][0], d.image_points[j][1]},
                    {d.model_points[j][0], d.model_points[j][1], d.model_points[j][2]});
      if (corr[i].size()) {
        const double spacing = d.point_spacing_px > 0 ? d.point_spacing_px : 1.0;
        items.back().seen.pixels = corr[i].pixels;
        items.back().seen.pixel_radius = float(spacing);
        items.back().correspondences = &corr[i];
        items.back().correspondence_px = spacing;
      }
      which.push_back(i);
    }
    impl_->times = {};
    if (items.empty() || iterations == 0) return 0;
    render::RefineTimes rt;
    impl_->refiner.refine(bgr, items, iterations, &rt);
    impl_->times.refine = rt.total();
    int refined = 0;
    for (size_t k2 = 0; k2 < items.size(); ++k2) {
      detections[which[k2]].pose = {api::from_eigen(items[k2].R), api::from_eigen(items[k2].t)};
      refined += items[k2].iterations_done > 0;
    }
    return refined;
  });
}

std::vector<ObjectInfo> Refiner::objects() const {
  return object_infos(impl_->model.objects);
}
StageTimes Refiner::last_times() const {
  return impl_->times;
}

}  // namespace dpod
