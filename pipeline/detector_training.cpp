#include "pipeline/detector_training.h"

#include <chrono>
#include <cmath>
#include <random>
#include <stdexcept>

#include "pipeline/architectures.h"
#include "pipeline/encoder_net.h"
#include "pipeline/settings_version.h"

namespace dpod::render {

namespace {

template <typename T>
void read(const nlohmann::json& j, const char* key, T& into) {
  if (j.contains(key) && !j[key].is_null()) into = j[key].get<T>();
}

void require(bool ok, const std::string& what) {
  if (!ok) throw std::invalid_argument(what);
}

bool whole(double x) {
  return x == std::floor(x) && std::abs(x) < 1e15;
}

}  // namespace

DetectorTrainingSettings DetectorTrainingSettings::from_json(const nlohmann::json& t) {
  DetectorTrainingSettings s;
  if (!t.is_object()) throw std::runtime_error("the model's training settings are not a JSON object");
  check_settings_version(t, "the model's training settings");
  s.json = t;
  read(t, "seed", s.seed);
  read(t, "batch", s.batch);
  if (t.contains("size")) s.width = t["size"].at(0).get<int>(), s.height = t["size"].at(1).get<int>();
  read(t, "preset", s.preset);
  read(t, "encoder", s.encoder);
  read(t, "projection", s.projection);
  read(t, "backgrounds", s.backgrounds);
  read(t, "occluders", s.occluders);
  if (t.contains("distance"))
    s.min_distance = t["distance"].at(0).get<double>(), s.max_distance = t["distance"].at(1).get<double>();
  read(t, "lr", s.lr);
  read(t, "uv_sigma", s.uv_sigma);
  read(t, "head_lr_scale", s.head_lr_scale);
  if (t.contains("uv_pixels")) s.uv_pixels = int64_t(t["uv_pixels"].get<double>());
  if (t.contains("objects_per_image")) s.objects_per_image = int(t["objects_per_image"].get<double>());
  if (t.contains("distractors")) s.distractors = int(t["distractors"].get<double>());
  if (t.contains("max_occluders")) s.max_occluders = int(t["max_occluders"].get<double>());
  if (t.contains("canonical_symmetries"))
    s.canonical_symmetries = int(t["canonical_symmetries"].get<double>());
  read(t, "scale_jitter", s.scale_jitter);
  read(t, "hue", s.hue);
  read(t, "blur", s.blur);
  read(t, "motion_blur", s.motion_blur);
  read(t, "view_scale", s.view_scale);
  if (t.contains("fill")) s.min_fill = t["fill"].at(0).get<double>(), s.max_fill = t["fill"].at(1).get<double>();
  s.bop = BopTrainingSource::from_json(t.value("bop", nlohmann::json()));
  read(t, "real_fraction", s.real_fraction);
  read(t, "step", s.step);
  read(t, "steps", s.steps);
  return s;
}

nlohmann::json DetectorTrainingSettings::to_json() const {
  nlohmann::json t = json;
  write_settings_version(t);
  t["seed"] = seed, t["batch"] = batch, t["size"] = {width, height}, t["preset"] = preset;
  t["projection"] = projection, t["backgrounds"] = backgrounds, t["occluders"] = occluders;
  t["distance"] = {min_distance, max_distance};
  t["lr"] = lr, t["uv_sigma"] = uv_sigma, t["head_lr_scale"] = head_lr_scale, t["uv_pixels"] = uv_pixels;
  t["objects_per_image"] = objects_per_image, t["distractors"] = distractors;
  t["max_occluders"] = max_occluders, t["canonical_symmetries"] = canonical_symmetries;
  t["scale_jitter"] = scale_jitter, t["hue"] = hue, t["blur"] = blur, t["motion_blur"] = motion_blur;
  t["view_scale"] = view_scale;
  if (max_fill > 0) t["fill"] = {min_fill, max_fill};
  if (!encoder.empty()) t["encoder"] = encoder;
  if (bop.enabled()) t["bop"] = bop.to_json(), t["real_fraction"] = real_fraction;
  t["step"] = step, t["steps"] = steps;
  return t;
}

void DetectorTrainingSettings::resolve() {
  require(batch >= 1 && batch <= 64, "--batch expects 1..64");
  require(width > 0 && height > 0 && width % 16 == 0 && height % 16 == 0,
          "--size expects WxH, both multiples of 16");
  require(min_distance > 0 && max_distance > min_distance, "--distance expects MIN:MAX with 0 < MIN < MAX");
  require(objects_per_image >= 1 && objects_per_image <= 255,
          "--objects-per-image expects a whole number in 1..255");
  require(distractors >= 0 && distractors <= 64, "--distractors expects 0..64 per image");
  require(max_occluders >= 0 && max_occluders <= 64, "--max-occluders expects 0..64 per image");
  require(canonical_symmetries == 0 || canonical_symmetries == 1, "--canonical-symmetries expects 0 or 1");
  require(lr > 0 && std::isfinite(lr), "--lr expects a positive number");
  require(uv_sigma >= 0 && uv_sigma <= 64, "--uv-sigma expects 0..64 classes");
  require(head_lr_scale > 0 && head_lr_scale <= 1000, "--head-lr-scale expects (0, 1000]");
  require(view_scale >= 0.25 && view_scale <= 8 && std::fmod(width * view_scale, 16) == 0 &&
              std::fmod(height * view_scale, 16) == 0,
          "--view-scale expects 0.25..8 with size x scale a multiple of 16 (e.g. 2 for " +
              std::to_string(width) + "x" + std::to_string(height) + "), got " +
              nlohmann::json(view_scale).dump());
  require(view_scale == 1 || !bop.enabled(), "--view-scale is for synthetic images only, not with --dataset");
  require(!bop.enabled() || (real_fraction > 0 && real_fraction <= 1), "--real-fraction in (0, 1]");
  require(max_fill == 0 || (min_fill > 0 && min_fill <= max_fill && max_fill <= 2),
          "--fill expects MIN:MAX with 0 < MIN <= MAX <= 2 (the objects' diameter over the crop's side)");
  require(max_fill == 0 || (view_scale == 1 && !bop.enabled()),
          "--fill trains on synthetic object crops: not with --view-scale or --dataset");
  // The default, half the batch's head pixels (the heads run at half resolution), drops none in the demo's
  // scenes and halves the heads' cost; sparse scenes (LM-O) can take far fewer.
  if (uv_pixels < 0) uv_pixels = int64_t(batch) * (height / 2) * (width / 2) / 2;
  require(uv_pixels <= 100000000 && whole(double(uv_pixels)),
          "--uv-pixels expects a whole number >= 0 (0: every head pixel)");
}

SynthConfig DetectorTrainingSettings::synth_config(int object_count) const {
  SynthConfig sc;
  sc.width = width, sc.height = height;
  if (view_scale != 1) sc.K = linemod_window_K(width, height, view_scale);
  sc.backgrounds = backgrounds;
  sc.max_objects = std::min(objects_per_image, object_count);
  sc.max_distractors = distractors;
  sc.occluders = occluders;
  sc.max_occluders = occluders.empty() ? 0 : max_occluders;
  sc.scale_jitter = float(scale_jitter), sc.hue = float(hue), sc.blur = float(blur);
  sc.motion_blur = float(motion_blur);
  sc.min_distance = float(min_distance), sc.max_distance = float(max_distance);
  sc.min_fill = float(min_fill), sc.max_fill = float(max_fill);
  sc.canonical_symmetries = canonical_symmetries == 1;
  return sc;
}

int DetectorTrainingSettings::real_per_batch() const {
  return bop.enabled() ? int(std::lround(real_fraction * batch)) : 0;
}

uint64_t training_step_seed(uint64_t seed, int64_t step) {
  uint64_t z = seed * 0x9E3779B97F4A7C15ull + static_cast<uint64_t>(step) + 0x632BE59BD9B4E019ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

void copy_synth_batch(vk::Device& dev, const SynthBatch& b, vk::Tensor& image, vk::Tensor& mask, vk::Tensor& u,
                      vk::Tensor& v) {
  vk::Sequence copy(dev);
  copy.copy(b.image.buffer(), image.buffer(), b.image.numel() * 4);
  copy.copy(b.mask.buffer(), mask.buffer(), b.mask.numel() * 4);
  copy.copy(b.u.buffer(), u.buffer(), b.u.numel() * 4);
  copy.copy(b.v.buffer(), v.buffer(), b.v.numel() * 4);
  copy.submit();
}

DetectorTraining::DetectorTraining(vk::Device& device, Renderer& renderer, const DetectorModel& model,
                                   const std::vector<CorrespondenceModel>& cms, bool restore_optimizer,
                                   bool profile)
    : device_(device), renderer_(renderer), model_(model) {
  if (!model.network.metadata.contains("training"))
    throw std::runtime_error("the model has no training settings (metadata 'training')");
  if (cms.size() != model.objects.size())
    throw std::invalid_argument("DetectorTraining: one correspondence model per object");
  settings_ = DetectorTrainingSettings::from_json(model.network.metadata["training"]);
  settings_.resolve();
  model_.network.metadata["training"] = settings_.to_json();
  for (size_t i = 0; i < cms.size(); ++i) {
    synth_.push_back(make_synth_object(renderer, cms[i], static_cast<uint16_t>(model.objects[i].class_id)));
    // Only where canonical poses are drawn: the synthetic generator and the real images' targets alike.
    if (settings_.canonical_symmetries == 1) synth_.back().symmetries = model.objects[i].symmetries;
  }
  synth_config_ = settings_.synth_config(int(model.objects.size()));
  if (synth_config_.max_distractors > 0) distractors_ = make_distractors(renderer);
  const int B = settings_.batch, W = settings_.width, H = settings_.height;
  // Real images (bop): the last real_per_batch() slices of every batch, the rest synthetic.
  if (settings_.bop.enabled()) {
    std::vector<int> obj_ids;
    for (const auto& o : model.objects) obj_ids.push_back(o.obj_id);
    real_ = std::make_unique<BopDetectorData>(renderer, settings_.bop, synth_, obj_ids, W, H);
    n_real_ = settings_.real_per_batch();
  }
  vk::ops::AdamParams adam;
  adam.lr = float(settings_.lr);
  train::LossWeights lw;
  lw.uv_sigma = float(settings_.uv_sigma);
  lw.uv_pixels = static_cast<int>(settings_.uv_pixels);
  // The classifier heads (the network's outputs) may learn faster than the rest (head_lr_scale).
  std::map<std::string, float> lr_scales;
  for (const auto& o : model.network.outputs) lr_scales[o] = float(settings_.head_lr_scale);
  trainer_ = std::make_unique<train::GraphTrainer>(device, model.network, lw, adam,
                                                   net::frozen_layers(model.network), lr_scales);
  trainer_->set_profiling(profile);
  if (restore_optimizer) trainer_->restore_optimizer(model.network);
  image_ = std::make_unique<vk::Tensor>(device, vk::Shape{B, 3, H, W});
  mask_ = std::make_unique<vk::Tensor>(device, vk::Shape{B, 1, H, W});
  u_ = std::make_unique<vk::Tensor>(device, vk::Shape{B, 1, H, W});
  v_ = std::make_unique<vk::Tensor>(device, vk::Shape{B, 1, H, W});
  trainer_->bind(*image_, *mask_, *u_, *v_);
}

DetectorTraining::~DetectorTraining() = default;

DetectorTraining::StepResult DetectorTraining::run_step(int64_t step) {
  using clock = std::chrono::steady_clock;
  const int B = settings_.batch;
  const auto ta = clock::now();
  if (n_real_ < B) {  // synthetic slices first
    SyntheticGenerator gen(device_, renderer_, synth_, synth_config_,
                           training_step_seed(settings_.seed, step), distractors_);
    copy_synth_batch(device_, gen.next_batch(B - n_real_), *image_, *mask_, *u_, *v_);
  }
  if (real_) {  // its own stream per step, so that a resumed run draws the same images
    std::mt19937_64 rng(training_step_seed(settings_.seed ^ 0x7265616C696D6773ull, step));
    real_->fill(n_real_, B - n_real_, *image_, *mask_, *u_, *v_, rng);
  }
  const auto tb = clock::now();
  StepResult r;
  r.loss = trainer_->step();
  const auto tc = clock::now();
  if (!std::isfinite(r.loss.total))
    throw std::runtime_error("the loss became " + std::to_string(r.loss.total) + " at step " +
                             std::to_string(step));
  r.data_s = std::chrono::duration<double>(tb - ta).count();
  r.step_s = std::chrono::duration<double>(tc - tb).count();
  return r;
}

DetectorModel DetectorTraining::snapshot(int64_t steps_done, bool with_optimizer) const {
  DetectorModel m = model_;
  nlohmann::json training = model_.network.metadata["training"];
  training["step"] = steps_done;
  m.network = trainer_->export_description(with_optimizer);
  m.network.metadata["training"] = training;
  return m;
}

}  // namespace dpod::render
