#include "pipeline/refiner.h"

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <stdexcept>

#include "pose/bop_io.h"
#include "pose/rotation_refit.h"
#include "pipeline/detector.h"
#include "pipeline/detector_model.h"
#include "runtime/ops/op_common.h"

namespace dpod::render {
namespace fs = std::filesystem;

namespace {
// Residuals beyond this many Huber scales (RefineItem::correspondence_px) are outliers to the rotation
// re-fit. Not tuned: with this factor, one re-fit after all iterations at scales of 1, 2 and 4 px gave the
// same 88.3% on the demo's --scenes 20.
constexpr double kRefitOutlierFactor = 5.0;

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}
}  // namespace

net::RefinerNetConfig RefinerModel::config() const {
  return net::RefinerNetConfig::from_json(network.metadata.value("config", nlohmann::json::object()));
}

const RefinerObject* RefinerModel::by_obj_id(int obj_id) const {
  const int i = index_of(obj_id);
  return i < 0 ? nullptr : &objects[static_cast<size_t>(i)];
}

int RefinerModel::index_of(int obj_id) const {
  for (size_t i = 0; i < objects.size(); ++i)
    if (objects[i].obj_id == obj_id) return static_cast<int>(i);
  return -1;
}

net::Description refiner_description(const RefinerModel& m) {
  net::Description d = m.network;
  d.metadata["format"] = "dpod-refiner";
  d.metadata["crop_scale"] = m.crop_scale;
  nlohmann::json objs = nlohmann::json::array();
  for (const auto& o : m.objects)
    objs.push_back({{"obj_id", o.obj_id},
                    {"name", o.name},
                    {"source", o.source},
                    {"diameter", o.diameter},
                    {"symmetric", o.symmetric},
                    {"centre", {o.centre.x(), o.centre.y(), o.centre.z()}}});
  d.metadata["objects"] = objs;
  return d;
}

RefinerModel refiner_model_from(net::Description d, const std::string& what) {
  if (d.metadata.value("format", std::string()) != "dpod-refiner")
    throw std::runtime_error(what +
                             ": a network file but not a dpod refiner (no \"format\": \"dpod-refiner\")");
  RefinerModel m;
  try {
    m.crop_scale = d.metadata.value("crop_scale", 1.5);
    for (const auto& j : d.metadata.at("objects")) {
      RefinerObject o;
      o.obj_id = j.at("obj_id").get<int>();
      o.name = j.value("name", std::string());
      o.source = j.value("source", std::string());
      o.diameter = j.at("diameter").get<double>();
      o.symmetric = j.value("symmetric", false);
      const auto c = j.at("centre").get<std::vector<double>>();
      if (c.size() != 3) throw std::runtime_error("object centre must have 3 values");
      o.centre = Eigen::Vector3d(c[0], c[1], c[2]);
      m.objects.push_back(o);
    }
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(what + ": malformed refiner metadata: " + e.what());
  }
  if (m.objects.empty()) throw std::runtime_error(what + ": the refiner has no objects");
  m.network = std::move(d);
  return m;
}

RefinerModel load_refiner_model(const std::string& path) {
  if (!fs::exists(path)) throw std::runtime_error("refiner model not found: " + path);
  if (!fs::is_regular_file(path)) throw std::runtime_error(path + ": not a regular file");
  RefinerModel m = refiner_model_from(net::load(path), path);
  m.file = path;
  return m;
}

void save_refiner_model(const RefinerModel& m, const std::string& path) {
  net::save(refiner_description(m), path);
}

std::vector<RefinerObject> refiner_objects(const std::string& models, std::vector<Mesh>* meshes) {
  const auto sources = list_model_sources(models);
  std::map<int, pose::ModelInfo> info;
  const fs::path info_path =
      (fs::is_directory(models) ? fs::path(models) : fs::path(sources[0].path).parent_path()) /
      "models_info.json";
  if (fs::exists(info_path)) info = pose::read_models_info(info_path.string());
  std::vector<RefinerObject> out;
  for (const auto& s : sources) {
    Mesh mesh = load_model(s.path);
    RefinerObject o;
    o.obj_id = s.obj_id;
    o.name = s.name;
    o.source = s.path;
    o.diameter = mesh.diameter;
    o.centre = mesh.centre.cast<double>();
    if (auto it = info.find(o.obj_id); it != info.end()) {
      o.diameter = it->second.diameter;
      o.symmetric = it->second.symmetric();
    }
    out.push_back(o);
    if (meshes) meshes->push_back(std::move(mesh));
  }
  return out;
}

namespace {

// A CAD model's recorded path: as it is, else (when relative) from the model file's folder or its parent.
std::string find_source(const std::string& source, const std::string& model_file) {
  if (source.empty()) return {};
  if (fs::exists(source)) return source;
  if (fs::path(source).is_absolute() || model_file.empty()) return {};
  const fs::path dir = fs::absolute(model_file).parent_path();
  for (const fs::path& base : {dir, dir.parent_path()})
    if (fs::exists(base / source)) return (base / source).string();
  return {};
}

}  // namespace

std::vector<Mesh> load_refiner_meshes(const RefinerModel& m, const std::string& models,
                                      const std::string& dataset) {
  std::map<int, std::string> paths;
  if (!models.empty())
    for (const auto& s : list_model_sources(models)) paths[s.obj_id] = s.path;
  std::vector<Mesh> out;
  for (const auto& o : m.objects) {
    std::string path;
    if (!models.empty()) {
      auto it = paths.find(o.obj_id);
      if (it == paths.end())
        throw std::runtime_error(models + ": no model for object " + std::to_string(o.obj_id));
      path = it->second;
    } else if (const std::string found = find_source(o.source, m.file); !found.empty()) {
      path = found;
    } else if (!dataset.empty()) {
      char name[32];
      std::snprintf(name, sizeof name, "obj_%06d.ply", o.obj_id);
      path = (fs::path(dataset) / "models" / name).string();
    }
    if (path.empty() || !fs::exists(path))
      throw std::runtime_error(
          "refiner object " + std::to_string(o.obj_id) + ": CAD model " + o.source + " not found" +
          (m.file.empty() ? std::string() : " (nor beside " + m.file + ")") + ": pass --models DIR");
    out.push_back(load_model(path));
  }
  return out;
}

void record_crops(vk::Sequence& seq, const vk::Tensor& images, const vk::Tensor& crops, vk::Tensor& out) {
  const vk::Shape& is = images.shape();
  const vk::Shape& os = out.shape();
  vk::ops::check_shape(is.rank() == 4 && is.c() == 3 && os.rank() == 4 && os.c() == 3 && os.h() == os.w() &&
                           crops.numel() == 4 * os.n(),
                       "crop",
                       "images " + is.str() + ", crops " + crops.shape().str() + ", output " + os.str());
  struct {
    int32_t N, B, H, W, S;
  } p{static_cast<int32_t>(os.n()), static_cast<int32_t>(is.n()), static_cast<int32_t>(is.h()),
      static_cast<int32_t>(is.w()), static_cast<int32_t>(os.w())};
  const auto& pl = images.device().pipeline("crop_bilinear.comp", 3, sizeof(p), {8, 8, 1});
  seq.dispatch(pl, {&images.buffer(), &crops.buffer(), &out.buffer()}, &p, sizeof(p), (p.S + 7) / 8,
               (p.S + 7) / 8, static_cast<uint32_t>(3 * p.N));
}

void upload_bgr(const cv::Mat& bgr, vk::Tensor& out) {
  if (bgr.type() != CV_8UC3) throw std::runtime_error("refiner: expects a CV_8UC3 image");
  const int H = bgr.rows, W = bgr.cols;
  std::vector<float> chw(static_cast<size_t>(3) * H * W);
  for (int y = 0; y < H; ++y) {
    const auto* row = bgr.ptr<cv::Vec3b>(y);
    for (int x = 0; x < W; ++x)
      for (int c = 0; c < 3; ++c) chw[(static_cast<size_t>(c) * H + y) * W + x] = row[x][2 - c] / 255.0f;
  }
  out.upload(chw);
}

Refiner::Refiner(vk::Device& device, Renderer& renderer, const RefinerModel& model,
                 const std::vector<Mesh>& meshes, vk::ops::AdamParams adam)
    : device_(device),
      renderer_(renderer),
      objects_(model.objects),
      crop_scale_(model.crop_scale),
      crop_(model.config().crop),
      rotation_(pose::rotation_correction_from(model.config().rotation)) {
  if (meshes.size() != objects_.size())
    throw std::runtime_error("refiner: " + std::to_string(meshes.size()) + " meshes for " +
                             std::to_string(objects_.size()) + " objects");
  for (const auto& m : meshes) {
    if (!m.correspondence.empty()) {
      meshes_.push_back(renderer.upload(m));
      continue;
    }
    // The synthetic generator draws only meshes with correspondence coordinates (it renders the detector's
    // (u, v) targets); the refiner never reads them, so constant ones do.
    Mesh copy = m;
    copy.correspondence.assign(m.positions.size(), Eigen::Vector3f::Zero());
    meshes_.push_back(renderer.upload(copy));
  }
  graph_ = std::make_unique<train::PoseGraph>(device, model.network, adam);
}

Refiner::~Refiner() = default;

std::vector<pose::RefineFrame> Refiner::prepare(const vk::Tensor& images,
                                                const std::vector<RefineItem>& items, RefineTimes* times,
                                                bool render) {
  if (items.empty()) return {};
  const int N = static_cast<int>(items.size()), S = crop_;
  graph_->bind(N);
  std::vector<pose::RefineFrame> frames;
  std::vector<float> crop_params, q0, p0;
  for (const auto& it : items) {
    if (it.object < 0 || it.object >= static_cast<int>(objects_.size()))
      throw std::runtime_error("refiner: object index " + std::to_string(it.object) + " out of range");
    const RefinerObject& o = objects_[static_cast<size_t>(it.object)];
    frames.push_back(pose::refine_frame(it.R, it.t, o.centre, o.diameter, it.K, crop_scale_, S));
    frames.back().rotation = rotation_;
    const pose::RefineFrame& f = frames.back();
    crop_params.insert(crop_params.end(), {static_cast<float>(it.image), static_cast<float>(f.x0),
                                           static_cast<float>(f.y0), static_cast<float>(f.step)});
    for (int k = 0; k < 4; ++k) q0.push_back(static_cast<float>(f.q0[k]));
    p0.push_back(static_cast<float>(f.X0.x() / f.X0.z()));
    p0.push_back(static_cast<float>(f.X0.y() / f.X0.z()));
  }
  auto t0 = std::chrono::steady_clock::now();
  if (!crops_ || crops_->numel() != 4 * N) crops_ = std::make_unique<vk::Tensor>(device_, vk::Shape{N, 4});
  crops_->upload(crop_params);
  graph_->input("q0").upload(q0);
  graph_->input("p0").upload(p0);
  {
    vk::Sequence seq(device_);
    record_crops(seq, images, *crops_, graph_->input("image"));
    seq.submit();
  }
  if (times) times->crop += ms_since(t0);
  if (!render) return frames;
  t0 = std::chrono::steady_clock::now();
  RenderOptions opt;
  opt.rgb = opt.depth = opt.ids = opt.uv = false;
  opt.tensors = true;
  std::vector<DeviceFrame> rendered;
  // slot[i]: the rendering of item i. The bias probe repeats each item (same object, pose and intrinsics,
  // so the same rendering): it is drawn once.
  std::vector<size_t> slot(items.size());
  for (size_t i = 0; i < items.size(); ++i) {
    slot[i] = rendered.size();
    for (size_t j = 0; j < i; ++j)
      if (items[j].object == items[i].object && items[j].R == items[i].R && items[j].t == items[i].t &&
          items[j].K == items[i].K) {
        slot[i] = slot[j];
        break;
      }
    if (slot[i] != rendered.size()) continue;
    Object obj;
    obj.mesh = meshes_[static_cast<size_t>(items[i].object)];
    obj.R = items[i].R;
    obj.t = items[i].t;
    const Camera cam = Camera::from_K(pose::crop_K(frames[i]), S, S);
    rendered.push_back(std::move(*renderer_.render(cam, {obj}, opt).device));
  }
  vk::Sequence copy(device_);
  const uint64_t bytes = static_cast<uint64_t>(3) * S * S * 4;
  for (size_t i = 0; i < items.size(); ++i)
    copy.copy(rendered[slot[i]].rgb.buffer(), graph_->input("render").buffer(), bytes, 0, i * bytes);
  copy.submit();
  if (times) times->render += ms_since(t0);
  return frames;
}

std::vector<pose::RefineOutputs> Refiner::run(bool training, RefineTimes* times) {
  const auto t0 = std::chrono::steady_clock::now();
  graph_->forward(training);
  std::vector<std::vector<float>> o;
  for (size_t k = 0; k < 3; ++k) o.push_back(graph_->output(k).download());
  std::vector<pose::RefineOutputs> out(static_cast<size_t>(graph_->batch()));
  for (size_t n = 0; n < out.size(); ++n) {
    for (int k = 0; k < 4; ++k) out[n][k] = o[0][4 * n + k];
    out[n][4] = o[1][n];
    out[n][5] = o[2][2 * n];
    out[n][6] = o[2][2 * n + 1];
  }
  if (times) times->network += ms_since(t0);
  return out;
}

void Refiner::refine(const vk::Tensor& image, std::vector<RefineItem>& items, int iterations,
                     RefineTimes* times) {
  // The refiner crops around the projected centre of the object, so it needs that centre in front of the
  // camera (a PnP pose from few or wrong correspondences may not have it); the network's z output is a
  // depth ratio, so a refined pose keeps it there.
  constexpr double kMinDepth = 1.0;  // mm
  std::vector<size_t> active;
  for (size_t i = 0; i < items.size(); ++i) {
    RefineItem& it = items[i];
    it.iterations_done = 0;
    if (it.object < 0 || it.object >= static_cast<int>(objects_.size()))
      throw std::runtime_error("refiner: object index " + std::to_string(it.object) + " out of range");
    if (it.correspondences && !(it.correspondence_px > 0))
      throw std::invalid_argument("refiner: an item's correspondence_px must be > 0");
    const Eigen::Vector3d X0 = it.R * objects_[static_cast<size_t>(it.object)].centre + it.t;
    if (it.R.allFinite() && it.t.allFinite() && it.K.allFinite() && X0.z() > kMinDepth) active.push_back(i);
  }
  std::vector<float> host;  // the images, for the probes
  if (probe_ && !active.empty()) host = image.download();
  for (int round = 0; round < iterations && !active.empty(); ++round) {
    std::vector<RefineItem> batch;
    for (size_t i : active) batch.push_back(items[i]);
    const size_t N = batch.size();
    if (probe_) batch.resize(2 * N);  // batch[N + k]: item k at the same pose in its probe image
    const vk::Tensor& input = probe_ ? probe_images(image, host, batch, times) : image;  // fills batch[N, 2N)
    const auto frames = prepare(input, batch, times);
    const auto out = run(false, times);
    std::vector<size_t> next;
    for (size_t k = 0; k < N; ++k) {
      const Eigen::Matrix3d R0 = batch[k].R;
      const Eigen::Vector3d t0 = batch[k].t;
      pose::apply_refinement(frames[k], out[k], batch[k].R, batch[k].t);
      if (probe_) {
        // The probe's correction D (probe pose = D * estimate) comes off the real one: pose = D^-1 * refined.
        Eigen::Matrix3d Rp = R0;
        Eigen::Vector3d tp = t0;
        pose::apply_refinement(frames[N + k], out[N + k], Rp, tp);
        const Eigen::Matrix3d Dt = (Rp * R0.transpose()).transpose();
        const Eigen::Vector3d dt = tp - Rp * R0.transpose() * t0;
        batch[k].R = Dt * batch[k].R;
        batch[k].t = Dt * (batch[k].t - dt);
      }
      if (!batch[k].R.allFinite() || !batch[k].t.allFinite()) continue;  // keeps the last pose
      RefineItem& it = items[active[k]];
      it.R = batch[k].R, it.t = batch[k].t;
      if (refit_ && it.correspondences) {
        const auto start = std::chrono::steady_clock::now();  // t0 above is the pose's translation
        pose::RotationRefitOptions o;
        o.huber_px = it.correspondence_px;
        o.max_residual_px = kRefitOutlierFactor * it.correspondence_px;
        pose::refit_rotation(*it.correspondences, it.K, objects_[static_cast<size_t>(it.object)].centre, it.R,
                             it.t, o);
        if (times) times->refit += ms_since(start);
      }
      ++it.iterations_done;
      next.push_back(active[k]);
    }
    active = std::move(next);
  }
}

const vk::Tensor& Refiner::probe_images(const vk::Tensor& images, const std::vector<float>& host,
                                        std::vector<RefineItem>& batch, RefineTimes* times) {
  // The network only sees each item's crop, so each item gets the part of its image under the crop (with
  // the sampling footprint) and its probe of that part, side by side in a small tensor, and intrinsics
  // shifted to match: the real crops are the same as from the whole image, and the probes cost a render and
  // a composite of that part only.
  const auto t0 = std::chrono::steady_clock::now();
  const vk::Shape& is = images.shape();
  const int B = static_cast<int>(is.n()), H = static_cast<int>(is.h()), W = static_cast<int>(is.w());
  const size_t N = batch.size() / 2, plane = static_cast<size_t>(H) * W;
  std::vector<cv::Rect> rois(N);
  int Wm = 1, Hm = 1;
  for (size_t k = 0; k < N; ++k) {
    const RefineItem& it = batch[k];
    if (it.image < 0 || it.image >= B) throw std::runtime_error("refiner: image index out of range");
    const RefinerObject& o = objects_[static_cast<size_t>(it.object)];
    const pose::RefineFrame f =
        pose::refine_frame(it.R, it.t, o.centre, o.diameter, it.K, crop_scale_, crop_);
    const double pad = f.step + 2, x = f.c0.x() - 0.5 * f.side - pad, y = f.c0.y() - 0.5 * f.side - pad;
    const double side = f.side + 2 * pad + 1;
    // Clamped first in doubles: an estimate's crop may lie anywhere; one off the image is empty (and reads
    // zeros, as from the whole image).
    const double x0 = std::clamp(std::floor(x), 0.0, double(W)),
                 y0 = std::clamp(std::floor(y), 0.0, double(H));
    const double x1 = std::clamp(std::ceil(x + side), 0.0, double(W)),
                 y1 = std::clamp(std::ceil(y + side), 0.0, double(H));
    rois[k] = cv::Rect(int(x0), int(y0), int(x1 - x0), int(y1 - y0));
    Wm = std::max(Wm, rois[k].width), Hm = std::max(Hm, rois[k].height);
  }
  const size_t part = static_cast<size_t>(3) * Hm * Wm;
  std::vector<float> all(2 * N * part, 0.0f);
  RenderOptions opt;
  opt.depth = opt.uv = false;
  for (size_t k = 0; k < N; ++k) {
    RefineItem& it = batch[k];
    const cv::Rect& r = rois[k];
    std::vector<float> real(static_cast<size_t>(3) * r.area());
    const float* src = host.data() + static_cast<size_t>(it.image) * 3 * plane;
    for (int c = 0; c < 3; ++c)
      for (int y = 0; y < r.height; ++y)
        std::copy_n(src + c * plane + static_cast<size_t>(r.y + y) * W + r.x, r.width,
                    real.data() + (static_cast<size_t>(c) * r.height + y) * r.width);
    std::vector<float> probe = real;
    if (!r.empty()) {
      Object obj;
      obj.mesh = meshes_[static_cast<size_t>(it.object)];
      obj.R = it.R;
      obj.t = it.t;
      const Frame f =
          renderer_.render(Camera::from_K(it.K, W, H).crop(r.x, r.y, r.width, r.height), {obj}, opt);
      const RefinerObject& o = objects_[static_cast<size_t>(it.object)];
      const double pd = 0.5 * (it.K(0, 0) + it.K(1, 1)) * o.diameter / (it.R * o.centre + it.t).z();
      ProbeRegion seen = it.seen;
      for (auto& p : seen.pixels) p -= Eigen::Vector2f(float(r.x), float(r.y));
      probe = bias_probe(real.data(), r.width, r.height, f.rgb, f.object_id, seen, pd);
    }
    for (int n = 0; n < 2; ++n) {
      const std::vector<float>& from = n == 0 ? real : probe;
      float* to = all.data() + (2 * k + static_cast<size_t>(n)) * part;
      for (int c = 0; c < 3; ++c)
        for (int y = 0; y < r.height; ++y)
          std::copy_n(from.data() + (static_cast<size_t>(c) * r.height + y) * r.width, r.width,
                      to + (static_cast<size_t>(c) * Hm + y) * Wm);
    }
    it.K(0, 2) -= r.x * it.K(2, 2), it.K(1, 2) -= r.y * it.K(2, 2);  // pixel x - r.x, y - r.y
    it.image = static_cast<int>(2 * k);
    batch[N + k] = it;
    batch[N + k].image = static_cast<int>(2 * k + 1);
  }
  const vk::Shape shape{static_cast<int>(2 * N), 3, Hm, Wm};
  if (!probes_ || probes_->shape() != shape) probes_ = std::make_unique<vk::Tensor>(device_, shape);
  probes_->upload(all);
  if (times) times->probe += ms_since(t0);
  return *probes_;
}

void Refiner::refine(const cv::Mat& bgr, std::vector<RefineItem>& items, int iterations, RefineTimes* times) {
  if (!image_ || image_->shape() != vk::Shape{1, 3, bgr.rows, bgr.cols})
    image_ = std::make_unique<vk::Tensor>(device_, vk::Shape{1, 3, bgr.rows, bgr.cols});
  upload_bgr(bgr, *image_);
  for (auto& it : items) it.image = 0;
  refine(*image_, items, iterations, times);
}

double refine_detections(Refiner& refiner, const RefinerModel& model, const cv::Mat& bgr,
                         const Eigen::Matrix3d& K, DetectionResult& r, int iterations, size_t* count) {
  std::vector<RefineItem> items;
  std::vector<DetectedInstance*> which;
  // Original pixels per head pixel.
  const double head_stride =
      r.maps.cls.empty() || r.scale_x <= 0 ? 1.0 : double(r.input_width) / r.maps.cls.cols / r.scale_x;
  for (auto& d : r.instances)
    if (const int o = model.index_of(d.pose.obj_id); o >= 0) {
      items.push_back({o, 0, K, d.pose.R, d.pose.t});
      // The detector's pixels, each the centre of a head pixel: discs of a head pixel's side, which close
      // the gaps between them.
      items.back().seen.pixels = d.correspondences.pixels;
      items.back().seen.pixel_radius = static_cast<float>(head_stride);
      items.back().correspondences = &d.correspondences;
      items.back().correspondence_px = head_stride;
      which.push_back(&d);
    }
  RefineTimes rt;
  refiner.refine(bgr, items, iterations, &rt);
  for (size_t k = 0; k < items.size(); ++k) which[k]->pose.R = items[k].R, which[k]->pose.t = items[k].t;
  if (count) *count += items.size();
  return rt.total();
}

}  // namespace dpod::render
