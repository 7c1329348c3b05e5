#include "pipeline/detector_eval.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <opencv2/imgcodecs.hpp>

#include "pose/metrics.h"

namespace dpod::render {

DetectorEvalSource::DetectorEvalSource(vk::Device& device, const DetectorModel& model,
                                       const std::string& models_dir, DetectorOptions options)
    : model_(model),
      detector_(std::make_unique<Detector>(device, model, options)),
      renderer_(std::make_unique<Renderer>(device)),
      models_(std::make_unique<ModelCache>(*renderer_, models_dir)) {
  for (const auto& o : model.objects) class_of_[o.obj_id] = o.class_id;
}

DetectorEvalSource::~DetectorEvalSource() = default;

CorrespondenceSource DetectorEvalSource::source() {
  return [this](const EvalImage& im) { return correspondences(im); };
}

void DetectorEvalSource::set_zoom(std::unique_ptr<ZoomStage> zoom) { zoom_ = std::move(zoom); }

DetectionResult DetectorEvalSource::gt_box_result(const EvalImage& im, cv::Size size) const {
  DetectionResult r;
  r.input_width = detector_->input_width(), r.input_height = detector_->input_height();
  r.scale_x = double(r.input_width) / size.width, r.scale_y = double(r.input_height) / size.height;
  for (size_t i = 0; i < im.gts.size(); ++i) {
    const auto c = class_of_.find(im.gts[i].obj_id);
    if (c == class_of_.end() || i >= im.bbox_visib.size() || im.bbox_visib[i].area() <= 0) continue;
    DetectedInstance d;
    d.pose.obj_id = im.gts[i].obj_id, d.pose.class_id = c->second;
    d.pose.bbox = im.bbox_visib[i];
    r.instances.push_back(std::move(d));
  }
  return r;
}

std::vector<pose::Correspondences> DetectorEvalSource::correspondences(const EvalImage& im) {
  const cv::Mat bgr = cv::imread(im.rgb_path, cv::IMREAD_COLOR);
  if (bgr.empty()) throw std::runtime_error("cannot read image " + im.rgb_path);
  DetectionResult r = zoom_ && zoom_on_gt_boxes_ ? gt_box_result(im, bgr.size()) : detector_->detect(bgr, im.K);
  if (zoom_) zoom_->apply(bgr, im.K, r);
  StageTimes& times = figures_.times;
  times.upload += r.times.upload, times.network += r.times.network;
  times.decode += r.times.decode, times.pnp += r.times.pnp;
  ++figures_.images;
  const int image = im.scene_id * 1000000 + im.im_id;
  for (const auto& d : r.instances)
    figures_.detections.push_back({image, d.pose.obj_id, d.pose.bbox, d.pose.confidence});
  // GT boxes of the objects the model knows; instances not evaluated (too little visible, not a target)
  // are ignored boxes, so finding them is no false positive.
  for (size_t i = 0; i < im.gts.size(); ++i)
    if (class_of_.count(im.gts[i].obj_id))
      figures_.gt_boxes.push_back({image, im.gts[i].obj_id, im.bbox_visib[i], !im.evaluated[i]});
  std::vector<pose::Correspondences> out(im.gts.size());
  std::vector<const DetectedInstance*> given(im.gts.size(), nullptr);
  for (size_t i = 0; i < im.gts.size(); ++i)
    if (im.evaluated[i])
      if ((given[i] = r.best(im.gts[i].obj_id))) out[i] = given[i]->correspondences;
  if (std::none_of(given.begin(), given.end(), [](auto* g) { return g != nullptr; })) return out;
  const int W = detector_->input_width(), H = detector_->input_height();
  const Eigen::Matrix3d K = scale_intrinsics(im.K, r.scale_x, r.scale_y);
  std::vector<Object> objs;
  for (size_t k = 0; k < im.gts.size(); ++k) {
    const auto c = class_of_.find(im.gts[k].obj_id);
    objs.push_back({models_->gpu(im.gts[k].obj_id), im.gts[k].R, im.gts[k].t,
                    uint16_t(c == class_of_.end() ? 0 : c->second), uint16_t(k + 1)});
  }
  // The zoom's correspondences sit on its crops' grids, finer than the first network's heads: checked at
  // the original image's pixels (a head cell of the first network is 4 x 4 of LM-O's, so looking them up
  // there added up to 2 px of error and counted pixels near the edge as off the object).
  const bool fine = zoom_ != nullptr;
  const int stride = fine ? 1 : detector_->stride();
  const Camera camera = fine ? Camera::from_K(im.K, bgr.cols, bgr.rows) : Camera::from_K(K, W, H);
  const GtMaps gt = render_gt_maps(*renderer_, camera, objs, stride);
  for (size_t i = 0; i < im.gts.size(); ++i)
    if (given[i])
      check_correspondences(gt, int(i + 1), given[i]->correspondences, fine ? 1.0 : r.scale_x,
                            fine ? 1.0 : r.scale_y, stride, figures_.corr[im.gts[i].obj_id]);
  return out;
}

std::string format_detector_table(const pose::DetectionApReport& ap,
                                  const std::map<int, CorrespondenceCheck>& corr, nlohmann::json& json) {
  std::string out =
      "detector: AP at box IoU >= 0.5 against scene_gt_info's bbox_visib (score = inlier ratio, greedy by\n"
      "score, VOC all-point); correspondence error (mm) of each GT instance's correspondences against the\n"
      "GT render's exact surface points at their pixels; off: correspondences on another instance or none\n";
  char line[256];
  std::snprintf(line, sizeof line, "%8s %8s %6s %5s %5s %7s %9s %9s %9s %9s %8s\n", "object", "GT boxes",
                "dets", "TP", "FP", "AP", "corrs", "err mean", "median", "std", "off");
  out += line;
  auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  auto row = [&](const std::string& name, const pose::ObjectAp& o, const std::vector<double>& errors,
                 int64_t off) {
    const pose::ErrorStats e = pose::error_stats(errors);
    const double nan = std::numeric_limits<double>::quiet_NaN();
    const double mean = e.count ? e.mean : nan, median = e.count ? e.median : nan, sd = e.count ? e.std : nan;
    std::snprintf(line, sizeof line, "%8s %8d %6d %5d %5d %6.1f%% %9zu %9.2f %9.2f %9.2f %8lld\n",
                  name.c_str(), o.gts, o.detections, o.true_positives, o.false_positives, 100 * o.ap, e.count,
                  mean, median, sd, static_cast<long long>(off));
    out += line;
    return nlohmann::json{{"count", e.count},
                          {"mean", num(mean)},
                          {"median", num(median)},
                          {"std", num(sd)},
                          {"off_instance", off}};
  };
  static const CorrespondenceCheck none;
  std::vector<double> all_errors;
  int64_t all_off = 0;
  pose::ObjectAp total;
  total.ap = ap.mean_ap;
  for (size_t i = 0; i < ap.objects.size(); ++i) {
    const pose::ObjectAp& o = ap.objects[i];
    const auto c = corr.find(o.obj_id);
    const CorrespondenceCheck& k = c == corr.end() ? none : c->second;
    all_errors.insert(all_errors.end(), k.errors.begin(), k.errors.end());
    all_off += k.off_instance;
    total.gts += o.gts, total.detections += o.detections;
    total.true_positives += o.true_positives, total.false_positives += o.false_positives;
    json["objects"][i]["correspondence_error_mm"] =
        row(std::to_string(o.obj_id), o, k.errors, k.off_instance);
  }
  json["correspondence_error_mm"] = row("mean", total, all_errors, all_off);
  return out;
}


}  // namespace dpod::render
