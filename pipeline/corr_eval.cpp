#include "pipeline/corr_eval.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "pipeline/detector_training.h"
#include "runtime/network.h"
#include "runtime/ops/tensor_ops.h"
#include "runtime/sequence.h"

namespace dpod::render {

namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

void finish(CorrObjectStats& s, std::vector<double> errors) {
  s.iou = s.union_px > 0 ? double(s.intersection) / double(s.union_px) : kNaN;
  s.detection_rate = s.instances > 0 ? double(s.detected) / s.instances : kNaN;
  s.error = pose::error_stats(std::move(errors));
  if (s.error.count == 0) s.error.mean = s.error.median = s.error.std = s.error.max = kNaN;
}
}  // namespace

CorrAccumulator::CorrAccumulator(const std::vector<ModelObject>& objects, double min_coverage)
    : objects_(objects), min_coverage_(min_coverage) {
  for (const auto& o : objects) {
    Acc a;
    a.s.class_id = o.class_id, a.s.obj_id = o.obj_id, a.s.name = o.name, a.s.diameter = o.diameter;
    acc_.push_back(std::move(a));
  }
}

int CorrAccumulator::index_of(int class_id) const {
  for (size_t i = 0; i < objects_.size(); ++i)
    if (objects_[i].class_id == class_id) return int(i);
  return -1;
}

void CorrAccumulator::add(const GtMaps& gt, const std::vector<GtInstance>& instances, const HeadMaps& pred) {
  const cv::Size size = gt.cls.size();
  for (const cv::Mat* m : {&gt.instance, &pred.cls, &pred.u, &pred.v})
    if (m->size() != size || m->type() != CV_32S)
      throw std::invalid_argument("eval-corr: prediction and ground-truth maps differ in size or type");
  if (gt.xyz.size() != size || gt.xyz.type() != CV_32FC3)
    throw std::invalid_argument("eval-corr: ground-truth xyz map must be CV_32FC3 of the maps' size");
  std::vector<int> lut(256, -1);  // class id -> object index
  for (size_t i = 0; i < objects_.size(); ++i)
    if (objects_[i].class_id >= 0 && objects_[i].class_id < 256) lut[objects_[i].class_id] = int(i);
  auto index = [&](int c) { return c > 0 && c < 256 ? lut[c] : -1; };
  std::vector<int> visible(instances.size(), 0), covered(instances.size(), 0);
  for (int y = 0; y < size.height; ++y)
    for (int x = 0; x < size.width; ++x) {
      const int g = gt.cls.at<int>(y, x), p = pred.cls.at<int>(y, x);
      const int gi = index(g), pi = index(p);
      if (gi >= 0) ++acc_[gi].s.gt_px;
      if (pi >= 0) ++acc_[pi].s.pred_px;
      if (gi >= 0 && g == p) {
        Acc& a = acc_[gi];
        ++a.s.intersection;
        const Eigen::Vector3f* q = objects_[gi].table.lookup(pred.u.at<int>(y, x), pred.v.at<int>(y, x));
        if (!q) {
          ++a.s.invalid_cells;
        } else {
          const cv::Vec3f t = gt.xyz.at<cv::Vec3f>(y, x);
          a.errors.push_back((*q - Eigen::Vector3f(t[0], t[1], t[2])).norm());
        }
      }
      const int inst = gt.instance.at<int>(y, x);
      if (inst > 0 && size_t(inst) <= instances.size()) {
        ++visible[inst - 1];
        if (instances[inst - 1].class_id == p) ++covered[inst - 1];
      }
    }
  for (size_t k = 0; k < instances.size(); ++k) {
    const int i = index(instances[k].class_id);
    if (i < 0 || !instances[k].evaluated) continue;
    CorrObjectStats& s = acc_[i].s;
    if (visible[k] == 0) {
      ++s.skipped;
      continue;
    }
    ++s.instances;
    if (covered[k] >= min_coverage_ * visible[k]) ++s.detected;
  }
  ++images_;
}

CorrReport CorrAccumulator::report() const {
  CorrReport r;
  r.images = images_;
  r.min_coverage = min_coverage_;
  r.all.name = "all";
  std::vector<double> all_errors;
  for (const Acc& a : acc_) {
    CorrObjectStats s = a.s;
    s.union_px = s.gt_px + s.pred_px - s.intersection;
    finish(s, a.errors);
    all_errors.insert(all_errors.end(), a.errors.begin(), a.errors.end());
    r.all.gt_px += s.gt_px, r.all.pred_px += s.pred_px, r.all.intersection += s.intersection;
    r.all.union_px += s.union_px, r.all.instances += s.instances, r.all.detected += s.detected;
    r.all.skipped += s.skipped, r.all.invalid_cells += s.invalid_cells;
    r.objects.push_back(std::move(s));
  }
  finish(r.all, std::move(all_errors));
  return r;
}

GtMaps render_gt_maps(Renderer& renderer, const Camera& camera, const std::vector<Object>& objects,
                      int stride) {
  if (stride < 1) throw std::invalid_argument("render_gt_maps: stride must be >= 1");
  const int h = camera.height / stride, w = camera.width / stride;
  GtMaps g;
  g.cls = cv::Mat::zeros(h, w, CV_32S), g.u = cv::Mat::zeros(h, w, CV_32S),
  g.v = cv::Mat::zeros(h, w, CV_32S);
  g.instance = cv::Mat::zeros(h, w, CV_32S), g.xyz = cv::Mat::zeros(h, w, CV_32FC3);
  if (objects.empty()) return g;
  RenderOptions ro;
  ro.rgb = ro.depth = false;
  ro.xyz = true;
  ro.shading.unlit = true;
  const Frame f = renderer.render(camera, objects, ro);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const int sy = y * stride, sx = x * stride;
      const int inst = f.instance_id.at<uint16_t>(sy, sx);
      if (inst == 0) continue;
      g.instance.at<int>(y, x) = inst;
      g.cls.at<int>(y, x) = f.object_id.at<uint16_t>(sy, sx);
      const cv::Vec2b uv = f.uv.at<cv::Vec2b>(sy, sx);
      g.u.at<int>(y, x) = uv[0], g.v.at<int>(y, x) = uv[1];
      g.xyz.at<cv::Vec3f>(y, x) = f.xyz.at<cv::Vec3f>(sy, sx);
    }
  return g;
}

std::pair<int, int> training_input_size(const DetectorModel& model) {
  const auto& md = model.network.metadata;
  if (!md.contains("training") || !md["training"].contains("size"))
    throw std::runtime_error("eval-corr: the model has no training settings (metadata 'training.size')");
  return {md["training"]["size"][0].get<int>(), md["training"]["size"][1].get<int>()};
}

double training_view_scale(const DetectorModel& model) {
  const auto& md = model.network.metadata;
  if (!md.contains("training")) return 1;
  return DetectorTrainingSettings::from_json(md["training"]).view_scale;
}

std::pair<int, int> detector_input_size(const DetectorModel& model) {
  const auto [w, h] = training_input_size(model);
  const double s = training_view_scale(model);
  if (!(s >= 0.25 && s <= 8)) throw std::runtime_error("the model's view_scale is out of 0.25..8");
  return {int(std::lround(w * s)), int(std::lround(h * s))};
}

net::Description detector_network(const DetectorModel& model) {
  net::Description d = model.network;
  const auto [w, h] = detector_input_size(model);
  if (!d.layers.empty() && d.layers[0].type == "input" && d.layers[0].params.contains("shape")) {
    auto& shape = d.layers[0].params["shape"];
    if (shape.size() == 4) shape[2] = h, shape[3] = w;
  }
  return d;
}

SynthConfig training_synth_config(const DetectorModel& model) {
  training_input_size(model);  // the model has training settings
  return DetectorTrainingSettings::from_json(model.network.metadata["training"])
      .synth_config(int(model.objects.size()));
}

std::vector<SynthObject> synth_objects_of(Renderer& renderer, const DetectorModel& model,
                                          const std::string& objects_dir,
                                          std::vector<CorrespondenceModel>* models) {
  std::vector<SynthObject> out;
  for (const auto& o : model.objects) {
    std::string path = o.source;
    if (!objects_dir.empty())
      path = (std::filesystem::path(objects_dir) / std::filesystem::path(o.source).filename()).string();
    if (o.source.empty() || !std::filesystem::exists(path))
      throw std::runtime_error("object " + o.name + ": its CAD model '" + path +
                               "' (recorded at training: '" + o.source + "') is missing");
    auto cm = make_correspondence_model(load_model(path), o.projection);
    if (cm.table.valid != o.table.valid)
      throw std::runtime_error("object " + o.name + ": " + path +
                               " no longer gives the model's correspondence table (file changed?)");
    out.push_back(make_synth_object(renderer, cm, uint16_t(o.class_id)));
    out.back().symmetries = o.symmetries;
    if (models) models->push_back(std::move(cm));
  }
  return out;
}

cv::Mat resize_to_input(const cv::Mat& image, int W, int H) {
  if (image.cols == W && image.rows == H) return image;
  const double sx = double(W) / image.cols, sy = double(H) / image.rows;
  cv::Mat small;
  cv::resize(image, small, cv::Size(W, H), 0, 0, sx < 1 && sy < 1 ? cv::INTER_AREA : cv::INTER_LINEAR);
  return small;
}

void image_to_chw(const cv::Mat& bgr, int W, int H, std::vector<float>& chw) {
  if (bgr.empty() || bgr.type() != CV_8UC3)
    throw std::invalid_argument("image_to_chw: expects a CV_8UC3 image");
  const cv::Mat small = resize_to_input(bgr, W, H);
  chw.resize(size_t(3) * H * W);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const cv::Vec3b p = small.at<cv::Vec3b>(y, x);
      for (int c = 0; c < 3; ++c) chw[(size_t(c) * H + y) * W + x] = p[2 - c] / 255.f;  // BGR -> RGB
    }
}

Eigen::Matrix3d scale_intrinsics(const Eigen::Matrix3d& K0, double sx, double sy) {
  Eigen::Matrix3d K = K0;
  K(0, 0) *= sx, K(0, 1) *= sx, K(1, 1) *= sy;
  K(0, 2) = (K(0, 2) + 0.5) * sx - 0.5, K(1, 2) = (K(1, 2) + 0.5) * sy - 0.5;
  return K;
}

namespace {
void check_objects(const DetectorModel& model) {
  if (model.objects.empty()) throw std::runtime_error("eval-corr: the model has no objects");
}
}  // namespace

CorrReport eval_corr_synthetic(vk::Device& device, Renderer& renderer, const DetectorModel& model,
                               const std::vector<SynthObject>& objects, const SynthConfig& config, int images,
                               uint64_t seed, const CorrProgress& progress, int batch) {
  check_objects(model);
  if (objects.size() != model.objects.size())
    throw std::invalid_argument("eval_corr_synthetic: one SynthObject per model object");
  if (images < 1 || batch < 1) throw std::invalid_argument("eval_corr_synthetic: images and batch >= 1");
  std::vector<SynthObject> synth = objects;
  for (size_t i = 0; i < synth.size(); ++i) synth[i].class_id = uint16_t(model.objects[i].class_id);
  // The ground truth is rendered again from the poses and the generator's camera: images zoomed, shifted or
  // occluded on the host would no longer match it.
  SynthConfig clean = config;
  clean.scale_jitter = 0, clean.max_occluders = 0;
  SyntheticGenerator gen(
      device, renderer, synth, clean, seed,
      config.max_distractors > 0 ? make_distractors(renderer) : std::vector<SynthObject>{});
  HeadPredictor predictor(device, model.network);
  const int stride = predictor.stride(config.width, config.height);
  CorrAccumulator acc(model.objects);
  for (int done = 0; done < images;) {
    const int b = std::min(batch, images - done);
    SynthBatch sb = gen.next_batch(b);
    const auto pred = predictor.predict(sb.image);
    for (int i = 0; i < b; ++i) {
      std::vector<Object> objs;
      std::vector<GtInstance> inst;
      for (size_t k = 0; k < sb.info[i].instances.size(); ++k) {
        const SynthInstance& si = sb.info[i].instances[k];
        objs.push_back({synth[si.object].mesh, si.R, si.t, si.class_id, uint16_t(k + 1)});
        inst.push_back({si.class_id, true});
      }
      for (const SynthInstance& d : sb.info[i].distractors) {  // they occlude the objects
        objs.push_back({gen.distractors()[size_t(d.object)].mesh, d.R, d.t, 0, uint16_t(objs.size() + 1)});
        inst.push_back({0, false});
      }
      acc.add(render_gt_maps(renderer, sb.camera, objs, stride), inst, pred[i]);
    }
    done += b;
    if (progress) progress(done, images, "synthetic seed " + std::to_string(seed));
  }
  return acc.report();
}

CorrReport eval_corr_bop(vk::Device& device, Renderer& renderer, const DetectorModel& model,
                         ModelCache& models, const std::vector<EvalImage>& images,
                         const CorrProgress& progress) {
  check_objects(model);
  const auto [W, H] = detector_input_size(model);
  HeadPredictor predictor(device, detector_network(model));
  const int stride = predictor.stride(W, H);
  std::map<int, int> class_of;  // obj_id -> class id
  for (const auto& o : model.objects) class_of[o.obj_id] = o.class_id;
  CorrAccumulator acc(model.objects);
  vk::Tensor input(device, {1, 3, H, W});
  std::vector<float> chw(size_t(3) * H * W);
  for (size_t n = 0; n < images.size(); ++n) {
    const EvalImage& im = images[n];
    cv::Mat bgr = cv::imread(im.rgb_path, cv::IMREAD_COLOR);
    if (bgr.empty()) throw std::runtime_error("cannot read image " + im.rgb_path);
    image_to_chw(bgr, W, H, chw);
    input.upload(chw);
    const auto pred = predictor.predict(input);
    const Eigen::Matrix3d K = scale_intrinsics(im.K, double(W) / bgr.cols, double(H) / bgr.rows);
    std::vector<Object> objs;
    std::vector<GtInstance> inst;
    for (size_t k = 0; k < im.gts.size(); ++k) {
      const auto it = class_of.find(im.gts[k].obj_id);
      const int c = it == class_of.end() ? 0 : it->second;
      objs.push_back({models.gpu(im.gts[k].obj_id), im.gts[k].R, im.gts[k].t, uint16_t(c), uint16_t(k + 1)});
      inst.push_back({c, k < im.evaluated.size() && im.evaluated[k] != 0});
    }
    acc.add(render_gt_maps(renderer, Camera::from_K(K, W, H), objs, stride), inst, pred[0]);
    if (progress)
      progress(n + 1, images.size(),
               "scene " + std::to_string(im.scene_id) + " image " + std::to_string(im.im_id));
  }
  return acc.report();
}

void check_correspondences(const GtMaps& gt, int instance_id, const pose::Correspondences& c, double sx,
                           double sy, int stride, CorrespondenceCheck& out) {
  if (gt.instance.type() != CV_32S || gt.xyz.type() != CV_32FC3 || gt.xyz.size() != gt.instance.size())
    throw std::invalid_argument(
        "check_correspondences: GT instance (CV_32S) and xyz (CV_32FC3) maps expected");
  for (size_t k = 0; k < c.size(); ++k) {
    // Original pixel -> input pixel (cv::resize's x' = (x + 0.5) s - 0.5) -> head pixel.
    const int x = int(std::lround(((c.pixels[k].x() + 0.5) * sx - 0.5) / stride));
    const int y = int(std::lround(((c.pixels[k].y() + 0.5) * sy - 0.5) / stride));
    if (x < 0 || y < 0 || x >= gt.instance.cols || y >= gt.instance.rows ||
        gt.instance.at<int>(y, x) != instance_id) {
      ++out.off_instance;
      continue;
    }
    const cv::Vec3f p = gt.xyz.at<cv::Vec3f>(y, x);
    out.errors.push_back((c.points[k] - Eigen::Vector3f(p[0], p[1], p[2])).norm());
  }
}

std::string format_corr_table(const CorrReport& r) {
  std::string out;
  char line[256];
  std::snprintf(line, sizeof line, "%-5s %-4s %-16s %7s %16s %9s %9s %9s %9s %8s\n", "class", "obj", "name",
                "IoU", "detected", "err mean", "median", "std", "pixels", "invalid");
  out += line;
  auto row = [&](const CorrObjectStats& s, bool total) {
    char det[32], cls[8], obj[8];
    std::snprintf(det, sizeof det, "%d/%d %5.1f%%", s.detected, s.instances, 100.0 * s.detection_rate);
    std::snprintf(cls, sizeof cls, "%d", s.class_id);
    std::snprintf(obj, sizeof obj, "%d", s.obj_id);
    std::snprintf(line, sizeof line, "%-5s %-4s %-16.16s %7.3f %16s %9.2f %9.2f %9.2f %9zu %8lld\n",
                  total ? "" : cls, total ? "" : obj, s.name.c_str(), s.iou, det, s.error.mean,
                  s.error.median, s.error.std, s.error.count, static_cast<long long>(s.invalid_cells));
    out += line;
  };
  for (const auto& s : r.objects) row(s, false);
  row(r.all, true);
  std::snprintf(line, sizeof line,
                "%zu images; IoU and errors (mm) at the heads' resolution; detected: predicted class on >= "
                "%.0f%% of the instance's visible head pixels\n",
                r.images, 100 * r.min_coverage);
  out += line;
  return out;
}

nlohmann::json corr_report_json(const CorrReport& r) {
  auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  auto one = [&](const CorrObjectStats& s) {
    return nlohmann::json{{"class_id", s.class_id},
                          {"obj_id", s.obj_id},
                          {"name", s.name},
                          {"diameter", s.diameter},
                          {"iou", num(s.iou)},
                          {"gt_px", s.gt_px},
                          {"pred_px", s.pred_px},
                          {"intersection_px", s.intersection},
                          {"union_px", s.union_px},
                          {"instances", s.instances},
                          {"detected", s.detected},
                          {"skipped_no_visible_px", s.skipped},
                          {"detection_rate", num(s.detection_rate)},
                          {"error_mm",
                           {{"count", s.error.count},
                            {"mean", num(s.error.mean)},
                            {"median", num(s.error.median)},
                            {"std", num(s.error.std)},
                            {"max", num(s.error.max)}}},
                          {"invalid_cells", s.invalid_cells}};
  };
  nlohmann::json j;
  j["images"] = r.images;
  j["min_coverage"] = r.min_coverage;
  j["objects"] = nlohmann::json::array();
  for (const auto& s : r.objects) j["objects"].push_back(one(s));
  j["all"] = one(r.all);
  return j;
}

}  // namespace dpod::render
