#include "pipeline/synthetic.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <limits>
#include <numeric>
#include <sstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "renderer/procedural_objects.h"
#include "runtime/sequence.h"

namespace dpod::render {
namespace fs = std::filesystem;

namespace {
constexpr double kPi = 3.14159265358979323846;
constexpr uint32_t kLocal = 16;  // 16x16 pixel tiles; z = batch image
constexpr size_t kMaxCachedBackgrounds = 64;

struct BackgroundPush {
  int32_t width, height;
  uint32_t seed;
  int32_t shapes, batch;
};
constexpr int kShapeStride = 3 + 4 * 64;  // vec4 per image in the shape buffer (synth_shapes.comp)
struct CompositePush {
  int32_t width, height, batch;
};
struct JitterParams {  // std430 layout of synth_composite.comp's Jitter
  float brightness, contrast, saturation, sigma;
  uint32_t key, pad[3];
};

bool is_image_file(const fs::path& p) {
  std::string e = p.extension().string();
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return e == ".png" || e == ".jpg" || e == ".jpeg" || e == ".bmp" || e == ".tif" || e == ".tiff";
}
}  // namespace

SynthObject make_synth_object(Renderer& renderer, const CorrespondenceModel& model, uint16_t class_id) {
  SynthObject o;
  o.mesh = renderer.upload(model.mesh);
  o.class_id = class_id;
  o.centre = 0.5f * (model.mesh.bbox_min + model.mesh.bbox_max);
  o.radius = 0.5f * (model.mesh.bbox_max - model.mesh.bbox_min).norm();
  return o;
}

Pose canonical_pose(const Pose& p, const std::vector<Eigen::Matrix4d>& symmetries) {
  // Compared on the members' traces (all members rather than the move from p), so that every member of
  // the class picks the same one.
  Pose best = p;
  for (const Eigen::Matrix4d& S : symmetries) {
    Pose q;
    q.R = p.R * S.topLeftCorner<3, 3>();
    q.t = p.t + p.R * S.topRightCorner<3, 1>();
    if (q.R.trace() > best.R.trace()) best = q;
  }
  return best;
}

std::vector<SynthObject> make_distractors(Renderer& renderer, int count, uint32_t seed) {
  std::vector<SynthObject> out;
  for (Mesh& m : build_distractors(count, seed)) {
    SynthObject o;
    o.centre = m.centre;
    for (const auto& p : m.positions) o.radius = std::max(o.radius, (p - o.centre).norm());
    o.mesh = renderer.upload(m);
    out.push_back(std::move(o));
  }
  return out;
}

Eigen::Matrix3d linemod_window_K(int width, int height, double view_scale) {
  const double vw = width * view_scale, vh = height * view_scale;
  Eigen::Matrix3d K = Camera().K();  // LineMOD's, for 640x480: scaled as SyntheticGenerator does
  K.row(0) *= vw / 640.0;
  K.row(1) *= vh / 480.0;
  K(0, 2) -= (vw - width) / 2, K(1, 2) -= (vh - height) / 2;  // the window at the view's centre
  return K;
}

Eigen::Matrix3d crop_K(int width, int height) {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  K(0, 0) = K(1, 1) = 5.0 * width;
  K(0, 2) = 0.5 * (width - 1), K(1, 2) = 0.5 * (height - 1);
  return K;
}

SyntheticGenerator::SyntheticGenerator(vk::Device& device, Renderer& renderer,
                                       std::vector<SynthObject> objects, SynthConfig config, uint64_t seed,
                                       std::vector<SynthObject> distractors)
    : device_(device),
      renderer_(renderer),
      objects_(std::move(objects)),
      distractors_(std::move(distractors)),
      config_(std::move(config)),
      rng_(seed) {
  if (objects_.empty()) throw std::invalid_argument("SyntheticGenerator: no objects");
  if (&renderer.device() != &device)
    throw std::invalid_argument("SyntheticGenerator: the renderer uses another device");
  const SynthConfig& c = config_;
  if (c.width <= 0 || c.height <= 0) throw std::invalid_argument("SyntheticGenerator: empty image size");
  if (c.min_objects < 0 || c.max_objects < c.min_objects)
    throw std::invalid_argument("SyntheticGenerator: need 0 <= min_objects <= max_objects");
  if (!(c.min_distance > 0 && c.max_distance >= c.min_distance))
    throw std::invalid_argument("SyntheticGenerator: need 0 < min_distance <= max_distance");
  if (c.max_fill != 0 && !(c.min_fill > 0 && c.max_fill >= c.min_fill && c.max_fill <= 2))
    throw std::invalid_argument("SyntheticGenerator: crops need 0 < min_fill <= max_fill <= 2");
  if (c.max_lights < 1 || c.max_lights > 8) throw std::invalid_argument("SyntheticGenerator: 1..8 lights");
  if (c.background_shapes < 0 || c.background_shapes > 64)
    throw std::invalid_argument("SyntheticGenerator: background_shapes must be 0..64");
  if (c.max_distractors < 0 || c.max_distractors > 64)
    throw std::invalid_argument("SyntheticGenerator: max_distractors must be 0..64");
  if (c.max_distractors > 0 && distractors_.empty())
    throw std::invalid_argument(
        "SyntheticGenerator: max_distractors needs distractor meshes (make_distractors)");
  for (const SynthObject& d : distractors_)
    if (!d.mesh) throw std::invalid_argument("SyntheticGenerator: a distractor has no mesh");
  for (size_t i = 0; i < objects_.size(); ++i) {
    SynthObject& o = objects_[i];
    if (!o.mesh)
      throw std::invalid_argument("SyntheticGenerator: object " + std::to_string(i) + " has no mesh");
    if (!o.mesh->has_correspondence())
      throw std::invalid_argument("SyntheticGenerator: object " + std::to_string(i) +
                                  " has no correspondence (upload the correspondence model's mesh)");
    if (o.class_id == 0) o.class_id = uint16_t(i + 1);
  }
  camera_ = Camera::from_K(c.K ? *c.K
                           : c.max_fill > 0 ? crop_K(c.width, c.height)
                                            : linemod_window_K(c.width, c.height, 1),
                           c.width, c.height);
  camera_.near_mm = 10.f;
  camera_.far_mm = std::max(10000.f, 4 * c.max_distance);
  if (!c.backgrounds.empty()) {
    std::stringstream folders(c.backgrounds);
    for (std::string folder; std::getline(folders, folder, ',');) {
      if (!fs::is_directory(folder))
        throw std::invalid_argument("SyntheticGenerator: no background folder " + folder);
      for (const auto& e : fs::recursive_directory_iterator(folder))
        if (e.is_regular_file() && is_image_file(e.path())) background_files_.push_back(e.path().string());
    }
    // Sorted, so that the file an index names does not depend on the file system's listing order.
    std::sort(background_files_.begin(), background_files_.end());
    if (background_files_.empty())
      throw std::invalid_argument("SyntheticGenerator: no images in " + c.backgrounds);
  }
  if (c.max_occluders < 0 || c.max_occluders > 16)
    throw std::invalid_argument("SyntheticGenerator: max_occluders must be 0..16");
  if (c.max_occluders > 0 && c.occluders.empty())
    throw std::invalid_argument("SyntheticGenerator: max_occluders needs an occluder folder");
  if (!c.occluders.empty() && c.max_occluders > 0) occluders_ = OccluderLibrary(c.occluders);
  if (!(c.scale_jitter >= 0 && c.scale_jitter < 1) || !(c.hue >= 0 && c.hue <= 0.5) || !(c.blur >= 0 && c.blur <= 1) ||
      !(c.motion_blur >= 0 && c.motion_blur <= 1))
    throw std::invalid_argument(
        "SyntheticGenerator: scale_jitter in [0, 1), hue in [0, 0.5], blur and motion_blur in [0, 1]");
}

double SyntheticGenerator::uniform() {
  return double(rng_() >> 11) * 0x1.0p-53;
}

int SyntheticGenerator::integer(int lo, int hi) {
  // Multiply-shift instead of std::uniform_int_distribution, whose algorithm the standard leaves open.
  const uint64_t span = uint64_t(hi - lo) + 1;
  return lo + int((unsigned __int128)(rng_()) * span >> 64);
}

Pose SyntheticGenerator::viewpoint_pose(const Eigen::Vector3d& centre, const Eigen::Vector3d& dir,
                                        double distance, double inplane, const Eigen::Vector2d& pixel,
                                        const Eigen::Matrix3d& K) {
  // Model z up in the image where it can be (look_at falls back to any orientation at the pole, where the
  // in-plane rotation makes every orientation equally likely anyway).
  const Pose look = look_at(centre + distance * dir, centre, Eigen::Vector3d::UnitZ());
  const Eigen::Matrix3d Rz = Eigen::AngleAxisd(inplane, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  // Turning the whole rig about the camera centre moves the object's image without changing where the
  // camera is relative to the object (still on the hemisphere) and keeps the perspective exact.
  const Eigen::Vector3d ray = (K.inverse() * Eigen::Vector3d(pixel.x(), pixel.y(), 1)).normalized();
  const Eigen::Matrix3d turn =
      Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), ray).toRotationMatrix();
  Pose p;
  p.R = turn * Rz * look.R;
  p.t = turn * Rz * look.t;
  return p;
}

SynthImageInfo SyntheticGenerator::sample_image() {
  const SynthConfig& c = config_;
  SynthImageInfo info;
  const int classes = int(objects_.size());
  const int count = std::min(integer(c.min_objects, c.max_objects), classes);
  // Distinct classes per image (partial Fisher-Yates), so that a mask class is one instance.
  std::vector<int> order(classes);
  std::iota(order.begin(), order.end(), 0);
  for (int i = 0; i < count; ++i) std::swap(order[i], order[integer(i, classes - 1)]);
  const Eigen::Matrix3d K = camera_.K();
  const double f = std::max(K(0, 0), K(1, 1)), W = c.width, H = c.height;
  const double z_min = std::sin(std::clamp<double>(c.min_elevation_deg, 0, 90) * kPi / 180);
  std::vector<std::pair<Eigen::Vector2d, double>> placed;  // image centre and radius (px) so far
  double first_distance = 0;                                // crops: the distractors' reference
  for (int i = 0; i < count; ++i) {
    const SynthObject& o = objects_[order[i]];
    // Uniform on the spherical cap z >= z_min: z uniform (Archimedes), azimuth uniform.
    const double z = uniform(z_min, 1), phi = uniform(0, 2 * kPi), s = std::sqrt(std::max(0.0, 1 - z * z));
    const Eigen::Vector3d dir(s * std::cos(phi), s * std::sin(phi), z);
    const bool crop = c.max_fill > 0;
    // Crops: the apparent size is drawn and the distance follows from it.
    const double fill = crop ? uniform(c.min_fill, c.max_fill) : 0;
    const double distance =
        crop ? f * o.radius / std::max(0.5 * fill * std::min(W, H), 1.0) : uniform(c.min_distance, c.max_distance);
    const double inplane = uniform(c.min_inplane_deg, c.max_inplane_deg) * kPi / 180;
    // Keep the bounding sphere's image inside the frame; centre objects too large for it. A crop's first
    // object is at the centre, the others anywhere (cut by the frame).
    const double r_px = f * o.radius / distance;
    const double mx = crop ? (i == 0 ? 0.4 * W : 0) : std::min(r_px, W / 2);
    const double my = crop ? (i == 0 ? 0.4 * H : 0) : std::min(r_px, H / 2);
    Eigen::Vector2d pixel(uniform(mx, W - mx), uniform(my, H - my));
    if (crop && i == 0) first_distance = distance;
    // The closest placed object, as distance / (sum of the two radii): min_separation asks for at least it.
    auto separation = [&](const Eigen::Vector2d& at) {
      double s = std::numeric_limits<double>::infinity();
      for (const auto& [centre, radius] : placed) s = std::min(s, (at - centre).norm() / (r_px + radius));
      return s;
    };
    // Rejection sampling; when no try is far enough (large objects in a small frame), the try farthest
    // from the others stands rather than the last one, so the scene is as little buried as it can be.
    double best = separation(pixel);
    for (int attempt = 1; c.min_separation > 0 && attempt < 64 && best < c.min_separation; ++attempt) {
      const Eigen::Vector2d candidate(uniform(mx, W - mx), uniform(my, H - my));
      const double s = separation(candidate);
      if (s > best) best = s, pixel = candidate;
    }
    placed.emplace_back(pixel, r_px);
    Pose p = viewpoint_pose(o.centre.cast<double>(), dir, distance, inplane, pixel, K);
    if (c.canonical_symmetries) p = canonical_pose(p, o.symmetries);
    info.instances.push_back({order[i], o.class_id, p.R, p.t});
  }
  // Lights around the camera, in front of and a little behind it, 1-3 m away; colours near white.
  Shading& sh = info.shading;
  const int lights = integer(1, c.max_lights);
  sh.lights.clear();
  for (int i = 0; i < lights; ++i) {
    Light l;
    l.position =
        Eigen::Vector3f(float(uniform(-1500, 1500)), float(uniform(-1500, 1500)), float(uniform(-500, 800)));
    const float intensity = float(uniform(0.6, 1.1) / std::sqrt(double(lights)));
    for (int k = 0; k < 3; ++k) l.color[k] = intensity * float(uniform(0.75, 1.0));
    sh.lights.push_back(l);
  }
  const float ambient = float(uniform(c.min_ambient, c.max_ambient));
  for (int k = 0; k < 3; ++k) sh.ambient[k] = ambient * float(uniform(0.85, 1.0));
  sh.diffuse = float(uniform(0.5, 0.9));
  sh.specular = float(uniform(0.0, 0.4));
  sh.shininess = float(uniform(8, 64));
  info.brightness = float(1 + uniform(-c.brightness, c.brightness));
  info.contrast = float(1 + uniform(-c.contrast, c.contrast));
  info.saturation = float(1 + uniform(-c.saturation, c.saturation));
  info.noise_sigma = float(uniform(0, c.noise));
  if (!background_files_.empty()) info.background = integer(0, int(background_files_.size()) - 1);
  // Last, so that without distractors the engine's sequence is the one it always was.
  const int distractors = c.max_distractors > 0 ? integer(0, c.max_distractors) : 0;
  const Eigen::Matrix3d Kinv = K.inverse();
  for (int i = 0; i < distractors; ++i) {
    SynthInstance d;
    d.object = integer(0, int(distractors_.size()) - 1);
    // Uniform rotation (Shoemake), centre on the ray through a uniform pixel at the objects' distances.
    const double u1 = uniform(), u2 = uniform(0, 2 * kPi), u3 = uniform(0, 2 * kPi);
    const double a = std::sqrt(1 - u1), b = std::sqrt(u1);
    d.R = Eigen::Quaterniond(a * std::sin(u2), a * std::cos(u2), b * std::sin(u3), b * std::cos(u3))
              .toRotationMatrix();
    const double px = uniform(0, W), py = uniform(0, H);
    const Eigen::Vector3d ray = (Kinv * Eigen::Vector3d(px, py, 1)).normalized();
    const double distance = c.max_fill > 0 ? first_distance * uniform(0.7, 1.4)
                                           : uniform(c.min_distance, c.max_distance);
    d.t = distance * ray - d.R * distractors_[size_t(d.object)].centre.cast<double>();
    info.distractors.push_back(d);
  }
  sample_occluders_and_augment(info, K);  // last again: without them, the sequence is unchanged
  return info;
}

bool SyntheticGenerator::host_augment() const {
  const SynthConfig& c = config_;
  return c.max_occluders > 0 || c.scale_jitter > 0 || c.hue > 0 || c.blur > 0 || c.motion_blur > 0;
}

void SyntheticGenerator::sample_occluders_and_augment(SynthImageInfo& info, const Eigen::Matrix3d& K) {
  const SynthConfig& c = config_;
  if (c.max_occluders > 0 && !info.instances.empty()) {
    const int n = integer(0, c.max_occluders);
    for (int i = 0; i < n; ++i) {
      const SynthInstance& target = info.instances[size_t(integer(0, int(info.instances.size()) - 1))];
      const SynthObject& o = objects_[size_t(target.object)];
      const Eigen::Vector3d centre = target.R * o.centre.cast<double>() + target.t;
      const double r_px = K(0, 0) * o.radius / std::max(centre.z(), 1.0);
      OccluderDraw d;
      d.instance = integer(0, int(occluders_.size()) - 1);
      d.size_px = float(2 * r_px * uniform(0.5, 1.5));
      d.cx = float(K(0, 0) * centre.x() / centre.z() + K(0, 2) + r_px * uniform(-1, 1));
      d.cy = float(K(1, 1) * centre.y() / centre.z() + K(1, 2) + r_px * uniform(-1, 1));
      d.flip = uniform() < 0.5;
      info.occluders.push_back(d);
    }
  }
  ImageAugment& a = info.augment;
  if (c.scale_jitter > 0) {
    a.zoom = float(1 + uniform(-c.scale_jitter, c.scale_jitter));
    a.shift_x = float(uniform(-0.5, 0.5) * c.scale_jitter * c.width);
    a.shift_y = float(uniform(-0.5, 0.5) * c.scale_jitter * c.height);
  }
  if (c.hue > 0) a.hue = float(uniform(-c.hue, c.hue));
  if (c.blur > 0 && uniform() < c.blur) a.blur_sigma = float(uniform(0.3, 1.5));
  if (c.motion_blur > 0 && uniform() < c.motion_blur) {
    a.motion_length = float(uniform(3, 9));
    a.motion_angle = float(uniform(0, kPi));
  }
}

void SyntheticGenerator::apply_host_augment(SynthBatch& batch) {
  const int W = config_.width, H = config_.height;
  const size_t plane = size_t(W) * H;
  std::vector<float> image = batch.image.download(), mask = batch.mask.download(), u = batch.u.download(),
                     v = batch.v.download();
  for (size_t b = 0; b < batch.info.size(); ++b) {
    const SynthImageInfo& info = batch.info[b];
    if (info.occluders.empty() && info.augment.identity()) continue;
    cv::Mat planes[3], rgb;
    for (int k = 0; k < 3; ++k) planes[k] = cv::Mat(H, W, CV_32F, image.data() + (b * 3 + k) * plane);
    cv::merge(planes, 3, rgb);
    cv::Mat m(H, W, CV_32F, mask.data() + b * plane), mu(H, W, CV_32F, u.data() + b * plane),
        mv(H, W, CV_32F, v.data() + b * plane);
    for (const OccluderDraw& d : info.occluders) occluders_.paste(d, rgb, {&m, &mu, &mv});
    apply_augment(info.augment, rgb, {&m, &mu, &mv});
    cv::split(rgb, planes);  // back into the planar buffer (planes point into it)
  }
  batch.image.upload(image);
  batch.mask.upload(mask);
  batch.u.upload(u);
  batch.v.upload(v);
}

cv::Mat SyntheticGenerator::background_crop(int index) {
  auto it = background_cache_.find(index);
  if (it == background_cache_.end()) {
    // A bounded cache: decoding dominates otherwise; eviction never changes the output, only the cost.
    if (background_cache_.size() >= kMaxCachedBackgrounds) background_cache_.erase(background_cache_.begin());
    cv::Mat bgr = cv::imread(background_files_[index], cv::IMREAD_COLOR);
    if (bgr.empty()) throw std::runtime_error("SyntheticGenerator: cannot read " + background_files_[index]);
    cv::Mat rgb;
    cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
    it = background_cache_.emplace(index, rgb).first;
  }
  const cv::Mat& img = it->second;
  // A random crop of the target's aspect ratio, 40-100% of the largest one that fits, then resized.
  const double aspect = double(config_.width) / config_.height;
  const double max_w = std::min<double>(img.cols, img.rows * aspect);
  const double scale = uniform(0.4, 1.0);
  const int cw = std::max(1, int(max_w * scale)), ch = std::max(1, int(max_w * scale / aspect));
  const int x0 = integer(0, std::max(0, img.cols - cw)), y0 = integer(0, std::max(0, img.rows - ch));
  const bool flip = uniform() < 0.5;
  cv::Mat crop = img(cv::Rect(x0, y0, std::min(cw, img.cols - x0), std::min(ch, img.rows - y0))), out;
  cv::resize(crop, out, cv::Size(config_.width, config_.height), 0, 0,
             crop.cols > config_.width ? cv::INTER_AREA : cv::INTER_LINEAR);
  if (flip) cv::flip(out, out, 1);
  return out;
}

SynthBatch SyntheticGenerator::next_batch(int B) {
  if (B <= 0) throw std::invalid_argument("SyntheticGenerator::next_batch: batch size must be positive");
  const int W = config_.width, H = config_.height;
  const int64_t plane = int64_t(W) * H;
  SynthBatch batch{vk::Tensor(device_, {B, 3, H, W}),
                   vk::Tensor(device_, {B, 1, H, W}),
                   vk::Tensor(device_, {B, 1, H, W}),
                   vk::Tensor(device_, {B, 1, H, W}),
                   vk::Tensor(device_, {B, 3, H, W}),
                   camera_,
                   {}};
  using Clock = std::chrono::steady_clock;
  auto ms_since = [](Clock::time_point t) {
    return std::chrono::duration<double, std::milli>(Clock::now() - t).count();
  };
  auto t0 = Clock::now();
  // Host sampling first, in a fixed order, so the stream does not depend on the device work below.
  std::vector<JitterParams> jitter(B);
  std::vector<float> host_bg;
  for (int b = 0; b < B; ++b) {
    SynthImageInfo info = sample_image();
    jitter[b] = {info.brightness,  info.contrast,    info.saturation,
                 info.noise_sigma, uint32_t(rng_()), {0, 0, 0}};
    if (info.background >= 0) {
      if (host_bg.empty()) host_bg.resize(size_t(B) * 3 * plane);
      cv::Mat rgb = background_crop(info.background), f;
      rgb.convertTo(f, CV_32FC3, 1.0 / 255);
      cv::Mat planes[3];
      for (int k = 0; k < 3; ++k)
        planes[k] = cv::Mat(H, W, CV_32F, host_bg.data() + (size_t(b) * 3 + k) * plane);
      cv::split(f, planes);  // writes straight into the planar host buffer
    }
    batch.info.push_back(std::move(info));
  }
  const uint32_t bg_seed = uint32_t(rng_());
  if (!host_bg.empty()) batch.background.upload(host_bg);
  batch.sample_ms = ms_since(t0);
  t0 = Clock::now();

  // One render pass per image; the frames' device tensors live until the batch's sequence has run.
  std::vector<DeviceFrame> frames;
  frames.reserve(B);
  RenderOptions opt;
  opt.rgb = opt.depth = opt.ids = opt.uv = opt.xyz = false;
  opt.tensors = true;
  for (int b = 0; b < B; ++b) {
    std::vector<Object> objs;
    const auto& inst = batch.info[b].instances;
    for (size_t i = 0; i < inst.size(); ++i)
      objs.push_back(
          {objects_[inst[i].object].mesh, inst[i].R, inst[i].t, inst[i].class_id, uint16_t(i + 1)});
    const auto& dis = batch.info[b].distractors;
    for (size_t i = 0; i < dis.size(); ++i)
      objs.push_back(
          {distractors_[dis[i].object].mesh, dis[i].R, dis[i].t, 0, uint16_t(inst.size() + i + 1)});
    opt.shading = batch.info[b].shading;
    frames.push_back(std::move(*renderer_.render(camera_, objs, opt).device));
  }

  batch.render_ms = ms_since(t0);
  t0 = Clock::now();
  vk::Tensor rgb(device_, {B, 3, H, W}), ids(device_, {B, 2, H, W}), uv(device_, {B, 2, H, W});
  vk::Buffer params(device_, sizeof(JitterParams) * B);
  params.write(jitter.data(), sizeof(JitterParams) * B);
  vk::Sequence seq(device_);
  for (int b = 0; b < B; ++b) {
    seq.copy(frames[b].rgb.buffer(), rgb.buffer(), 3 * plane * 4, 0, uint64_t(b) * 3 * plane * 4);
    seq.copy(frames[b].ids.buffer(), ids.buffer(), 2 * plane * 4, 0, uint64_t(b) * 2 * plane * 4);
    seq.copy(frames[b].uv.buffer(), uv.buffer(), 2 * plane * 4, 0, uint64_t(b) * 2 * plane * 4);
  }
  const uint32_t gx = (W + kLocal - 1) / kLocal, gy = (H + kLocal - 1) / kLocal;
  std::unique_ptr<vk::Buffer> shapes;
  if (host_bg.empty()) {
    shapes = std::make_unique<vk::Buffer>(device_, uint64_t(B) * kShapeStride * 16);
    const auto& draw = device_.pipeline("synth_shapes.comp", 1, sizeof(BackgroundPush), {65, 1, 1});
    const auto& paint =
        device_.pipeline("synth_background.comp", 2, sizeof(BackgroundPush), {kLocal, kLocal, 1});
    BackgroundPush bp{W, H, bg_seed, config_.background_shapes, B};
    seq.dispatch(draw, {shapes.get()}, &bp, sizeof bp, 1, uint32_t(B));
    seq.dispatch(paint, {&batch.background.buffer(), shapes.get()}, &bp, sizeof bp, gx, gy, uint32_t(B));
  }
  seq.barrier();
  const auto& comp = device_.pipeline("synth_composite.comp", 9, sizeof(CompositePush), {kLocal, kLocal, 1});
  CompositePush cp{W, H, B};
  seq.dispatch(comp,
               {&rgb.buffer(), &ids.buffer(), &uv.buffer(), &batch.background.buffer(), &params,
                &batch.image.buffer(), &batch.mask.buffer(), &batch.u.buffer(), &batch.v.buffer()},
               &cp, sizeof cp, gx, gy, uint32_t(B));
  seq.submit();
  if (host_augment()) apply_host_augment(batch);
  batch.composite_ms = ms_since(t0);
  return batch;
}

}  // namespace dpod::render
