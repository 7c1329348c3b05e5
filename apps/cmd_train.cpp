// dpod train: trains the DPOD correspondence network on the Vulkan device from synthetic renders of the CAD
// models alone. The flags become the model's training settings and the steps run in
// pipeline/detector_training (the data of step k comes from a generator seeded with (seed, k), so --resume
// continues exactly where the checkpoint stopped; with --dataset part of each batch are real BOP images).
// Here: the progress line with loss terms, images/s and time left, and checkpoints (network, optimizer
// state, step) written atomically every few minutes, at the end and at Ctrl-C.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <memory>

#include "cli.h"
#include "pose/bop_io.h"
#include "pipeline/corr_eval.h"
#include "pipeline/detector_bop_data.h"
#include "pipeline/detector_training.h"
#include "pipeline/detector_model.h"
#include "pipeline/synthetic.h"
#include "pipeline/architectures.h"
#include "pipeline/trainer.h"
#include "train_loop.h"

using namespace dpod;
namespace fs = std::filesystem;

namespace {

std::pair<int, int> parse_size(const std::string& s) {
  int w = 0, h = 0;
  if (std::sscanf(s.c_str(), "%dx%d", &w, &h) != 2 || w <= 0 || h <= 0 || w % 16 || h % 16)
    throw cli::UsageError("--size expects WxH, both multiples of 16 (e.g. 320x240), got '" + s + "'");
  return {w, h};
}

// BOP's models_info.json in `folder`, when there is one.
std::map<int, pose::ModelInfo> models_info_in(const fs::path& folder) {
  const fs::path info_path = folder / "models_info.json";
  if (!fs::exists(info_path)) return {};
  return pose::read_models_info(info_path.string());
}

// Builds the objects (correspondence models and tables) from the CAD models.
std::vector<render::ModelObject> build_objects(const std::string& models,
                                               const render::CorrespondenceOptions& co,
                                               std::vector<render::CorrespondenceModel>& cms) {
  auto sources = render::list_model_sources(models);
  const std::map<int, pose::ModelInfo> info =
      models_info_in(fs::is_directory(models) ? fs::path(models) : fs::path(sources[0].path).parent_path());
  std::vector<render::ModelObject> objs;
  for (size_t i = 0; i < sources.size(); ++i) {
    std::printf("\rpreparing correspondence models %zu/%zu: %s   ", i + 1, sources.size(),
                sources[i].name.c_str());
    std::fflush(stdout);
    render::Mesh mesh = render::load_model(sources[i].path);
    cms.push_back(render::make_correspondence_model(mesh, co));
    render::ModelObject o;
    o.class_id = static_cast<int>(i + 1);
    o.obj_id = sources[i].obj_id;
    o.name = sources[i].name;
    o.source = sources[i].path;
    o.diameter = mesh.diameter;
    o.projection = cms.back().projection;  // the one used (auto picks per model)
    o.table = cms.back().table;
    auto it = info.find(o.obj_id);
    if (it != info.end()) {
      o.diameter = it->second.diameter;
      o.symmetric = it->second.symmetric();
      o.symmetries = it->second.symmetries_discrete;
    }
    objs.push_back(std::move(o));
  }
  std::printf("\n");
  return objs;
}

// Settings that may change on --resume (each change is recorded with its step); their defaults are
// DetectorTrainingSettings'.
struct Changeable {
  const char* flag;
  const char* key;
  bool integer = false;  // a whole number, stored as one
};
constexpr Changeable kChangeable[] = {{"lr", "lr"},
                                      {"uv-sigma", "uv_sigma"},
                                      {"head-lr-scale", "head_lr_scale"},
                                      {"uv-pixels", "uv_pixels", true},
                                      // More objects per image on resume: e.g. all of LM-O's 8, as in its
                                      // test images, once the first phase has learnt the masks.
                                      {"objects-per-image", "objects_per_image", true},
                                      // Distractor shapes per image (SynthConfig::max_distractors), e.g.
                                      // to fine-tune a detector that takes real clutter for objects.
                                      {"distractors", "distractors", true},
                                      // Real occluders per image from --occluders (SynthConfig::max_occluders).
                                      {"max-occluders", "max_occluders", true},
                                      // Symmetric objects at their canonical pose (SynthConfig); 0 or 1.
                                      {"canonical-symmetries", "canonical_symmetries", true},
                                      // Whole-image augmentations (SynthConfig): off unless given.
                                      {"scale-jitter", "scale_jitter"},
                                      {"hue", "hue"},
                                      {"blur", "blur"},
                                      {"motion-blur", "motion_blur"},
                                      // Training images as --size windows of views this many times larger
                                      // (objects that many times larger; detect runs at size x scale).
                                      {"view-scale", "view_scale"}};
// The value of a changeable setting as given; a fraction where a whole number is expected is refused
// rather than truncated.
nlohmann::json changeable_value(const cli::Args& a, const Changeable& s) {
  const double value = a.number(s.flag, 0);
  if (!s.integer) return value;
  if (value != std::floor(value) || std::abs(value) > 1e15)
    throw cli::UsageError(std::string("--") + s.flag + " expects a whole number");
  return int64_t(value);
}

// "--lr, --uv-sigma, ...": what may change on --resume, for the refusal of what may not.
std::string changeable_flags() {
  std::string flags;
  for (const auto& s : kChangeable) flags += (flags.empty() ? "--" : ", --") + std::string(s.flag);
  return flags + ", --distance";
}

// The settings' range checks (DetectorTrainingSettings::resolve) as usage errors.
void check_settings(const nlohmann::json& training) {
  try {
    render::DetectorTrainingSettings::from_json(training).resolve();
  } catch (const std::invalid_argument& e) {
    throw cli::UsageError(e.what());
  }
}

// --resume: the checkpoint, with the changeable settings given applied and each change recorded with the
// step it took effect ("lr_changes": ...); `cms` rebuilt as the first run built them.
render::DetectorModel resume_model(const cli::Args& a, const std::string& ckpt_path, uint64_t& seed,
                                   std::vector<render::CorrespondenceModel>& cms) {
  render::DetectorModel model = render::load_detector_model(ckpt_path);
  nlohmann::json& training = model.network.metadata.at("training");
  const int64_t start = train_loop::resume_step(a, training, seed);
  if (!training.contains("uv_pixels")) training["uv_pixels"] = 0;  // before the option: dense U/V heads
  if (!training.contains("canonical_symmetries")) training["canonical_symmetries"] = 0;  // as it drew them
  const nlohmann::json defaults = render::DetectorTrainingSettings{}.to_json();
  for (const auto& s : kChangeable)
    if (a.has(s.flag)) {
      const nlohmann::json from = training.value(s.key, defaults[s.key]);
      const nlohmann::json to = changeable_value(a, s);
      training[std::string(s.key) + "_changes"].push_back({{"step", start}, {"from", from}, {"to", to}});
      training[s.key] = to;
    }
  if (a.has("distance")) {  // e.g. to the working range of the camera the model is for
    const auto [dmin, dmax] = cli::parse_distance_range(a.str("distance"));
    training["distance_changes"].push_back(
        {{"step", start}, {"from", training.value("distance", defaults["distance"])}, {"to", {dmin, dmax}}});
    training["distance"] = {dmin, dmax};
  }
  check_settings(training);
  // The same (deterministic) construction as the first run, so the renders match the stored tables.
  render::CorrespondenceOptions co;
  co.projection = render::parse_projection(training.value("projection", std::string("auto")));
  for (auto& o : model.objects) {
    cms.push_back(render::make_correspondence_model(render::load_model(o.source), co));
    if (o.symmetric && o.symmetries.empty()) {  // a model from before they were stored: models_info's
      const auto info = models_info_in(fs::path(o.source).parent_path());
      if (auto it = info.find(o.obj_id); it != info.end()) o.symmetries = it->second.symmetries_discrete;
    }
  }
  std::printf("resuming %s at step %lld\n", ckpt_path.c_str(), static_cast<long long>(start));
  return model;
}

// --real-fraction: the real images' share of each batch with --dataset, checked against --batch and the
// synthetic images' options (which need some synthetic images).
double real_fraction_option(const cli::Args& a, const render::BopTrainingSource& bop, int batch) {
  const double real_fraction = a.number("real-fraction", 0.5);
  if (!bop.enabled() && a.has("real-fraction")) throw cli::UsageError("--real-fraction needs --dataset");
  if (!(real_fraction > 0 && real_fraction <= 1)) throw cli::UsageError("--real-fraction in (0, 1]");
  const std::string rf = a.has("real-fraction") ? a.str("real-fraction") : "0.5 (the default)";
  if (bop.enabled() && std::lround(real_fraction * batch) < 1)
    throw cli::UsageError("--real-fraction " + rf + " of --batch " + std::to_string(batch) +
                          " gives no real image per step");
  if (bop.enabled() && std::lround(real_fraction * batch) == batch)  // no synthetic image is made
    for (const char* k : {"backgrounds", "objects-per-image", "distance", "distractors"})
      if (a.has(k))
        throw cli::UsageError(std::string("--") + k + " is for synthetic images, and --real-fraction " + rf +
                              " leaves none");
  return real_fraction;
}

// A new run: the settings from the flags (checked before the slow part), the objects built from the CAD
// models, the network from its preset or on an imported encoder, --init's weights copied in.
render::DetectorModel new_model(const cli::Args& a, int batch, uint64_t seed,
                                std::vector<render::CorrespondenceModel>& cms) {
  auto [w, h] = parse_size(a.str("size", "320x240"));
  const auto [dmin, dmax] = cli::parse_distance_range(a.str("distance", "450:1100"));
  const std::string preset = a.str("preset", "small");
  if (preset != "small" && preset != "paper")
    throw cli::UsageError("--preset is small or paper, got '" + preset + "'");
  const render::BopTrainingSource bop = train_loop::bop_source(a, false);
  const double real_fraction = real_fraction_option(a, bop, batch);
  const int64_t head_width = a.integer("head-width", 0);
  if (head_width < 0 || head_width > 4096) throw cli::UsageError("--head-width expects 0..4096 (0: none)");
  if (a.has("encoder") && a.has("preset")) throw cli::UsageError("--preset and --encoder exclude each other");
  if (!a.has("encoder"))
    for (const char* k : {"taps", "freeze-through"})
      if (a.has(k)) throw cli::UsageError(std::string("--") + k + " needs --encoder");
  nlohmann::json training = {{"seed", seed},
                             {"batch", batch},
                             {"preset", preset},
                             {"size", {w, h}},
                             {"backgrounds", a.str("backgrounds")},
                             {"occluders", a.str("occluders")},
                             {"projection", a.str("projection", "auto")},
                             {"distance", {dmin, dmax}},
                             {"step", 0}};
  if (bop.enabled()) training["bop"] = bop.to_json(), training["real_fraction"] = real_fraction;
  if (a.has("encoder")) training["encoder"] = a.str("encoder");
  if (a.has("fill")) {  // object crops for the zoom stage; the range is checked by resolve()
    double lo = 0, hi = 0;
    if (std::sscanf(a.str("fill").c_str(), "%lf:%lf", &lo, &hi) != 2)
      throw cli::UsageError("--fill expects MIN:MAX (e.g. 0.45:0.85), got '" + a.str("fill") + "'");
    training["fill"] = {lo, hi};
  }
  for (const auto& s : kChangeable)
    if (a.has(s.flag)) training[s.key] = changeable_value(a, s);
  check_settings(training);  // options first: fail before the slow part

  render::DetectorModel model;
  render::CorrespondenceOptions co;
  co.projection = render::parse_projection(a.str("projection", "auto"));
  // With --dataset the objects default to the dataset's models.
  const std::string models = bop.enabled() && !a.has("models") ? (fs::path(bop.dataset) / "models").string()
                                                               : a.required("models");
  const net::Description encoder = a.has("encoder") ? train_loop::load_encoder(a) : net::Description{};
  model.objects = build_objects(models, co, cms);
  auto cfg = net::DpodNetConfig::from_preset(preset, static_cast<int>(model.objects.size()));
  cfg.width = w, cfg.height = h;
  cfg.width_base = static_cast<int>(a.integer("width", 0));
  cfg.head_width = static_cast<int>(head_width);
  model.network = a.has("encoder") ? train_loop::network_on_encoder(a, encoder, cfg, static_cast<uint32_t>(seed))
                                   : net::dpod_network(cfg, static_cast<uint32_t>(seed));
  training["preset"] = model.network.metadata.value("preset", cfg.preset);
  if (a.has("init")) {  // fine-tuning: start from another detector's weights (e.g. one for other objects)
    const std::string from = a.str("init");
    training["init"] = train_loop::init_from(model.network, render::load_detector_model(from).network, from);
  }
  model.network.metadata["training"] = training;
  return model;
}

// The options (all but --resume take a value).
const std::vector<std::string> kOptions = {
    "models",        "out",            "preset",            "backgrounds",   "steps",        "batch",
    "seed",          "size",           "lr",                "checkpoint-minutes",
    "device",        "projection",     "objects-per-image", "width",         "distance",     "uv-sigma",
    "head-lr-scale", "uv-pixels",      "init",              "head-width",    "dataset",      "split",
    "images",        "skip-images",    "jitter",            "real-fraction", "distractors",  "encoder",
    "taps",          "freeze-through", "occluders",         "max-occluders", "scale-jitter", "hue",
    "blur",          "motion-blur",    "view-scale",        "fill",          "canonical-symmetries"};

void print_setup(render::DetectorTraining& run, const render::DetectorModel& model, const std::string& out,
                 const vk::Device& dev) {
  const render::DetectorTrainingSettings& st = run.settings();
  if (const render::BopDetectorData* real = run.real_data())
    std::printf("real images: %s (%s), %zu images with %zu instances of the objects%s; %d of %d per batch\n",
                st.bop.dataset.c_str(), st.bop.split.c_str(), real->images().size(), real->instance_count(),
                st.bop.jitter ? ", jittered" : "", run.real_per_batch(), st.batch);
  const size_t all = run.trainer().parameter_count(), trained = run.trainer().trained_parameter_count();
  std::printf("%s: %zu objects, preset %s, %dx%d, batch %d, %zu parameters (%zu trained), device %s\n",
              out.c_str(), model.objects.size(), st.preset.c_str(), st.width, st.height, st.batch, all, trained,
              dev.info().name.c_str());
  std::string symmetric;
  for (const auto& o : model.objects)
    if (!o.symmetries.empty()) symmetric += (symmetric.empty() ? "" : ", ") + std::to_string(o.obj_id);
  if (!symmetric.empty())
    std::printf("objects with discrete symmetries: %s, drawn %s\n", symmetric.c_str(),
                st.canonical_symmetries ? "at their canonical poses"
                                        : "as sampled (--canonical-symmetries 0)");
}

// The steps from the checkpoint's (0 for a new run) to `steps`: the progress line with the loss terms'
// running means, checkpoints every `ckpt_minutes`, the end; with `profile` each shader's time in the first
// two steps.
int train_steps(render::DetectorTraining& run, int64_t steps, double ckpt_minutes, bool profile,
                const std::string& out, const std::string& ckpt_path) {
  const render::DetectorTrainingSettings& st = run.settings();
  auto save = [&](int64_t step, bool final_model) {
    render::save_detector_model(run.snapshot(step, true), ckpt_path);
    if (final_model) render::save_detector_model(run.snapshot(step, false), out);
  };
  if (st.step >= steps)
    std::printf("the checkpoint is at step %lld, --steps %lld: no training, the model is written from it\n",
                static_cast<long long>(st.step), static_cast<long long>(steps));
  train_loop::Loop loop(st.step, steps, ckpt_minutes);
  double data_s = 0, step_s = 0;
  train::LossTerms ema{};
  int64_t step = st.step;
  for (; loop.running(step); ++step) {
    const render::DetectorTraining::StepResult r = run.run_step(step);
    if (profile && step < st.step + 2) {
      std::printf("\n");
      for (const auto& [name, ms] : run.trainer().profile()) std::printf("  %-48s %9.2f ms\n", name.c_str(), ms);
    }
    data_s += r.data_s, step_s += r.step_s;
    const float k = step == st.step ? 1.0f : 0.05f;
    const train::LossTerms& l = r.loss;
    ema.mask += k * (l.mask - ema.mask), ema.u += k * (l.u - ema.u), ema.v += k * (l.v - ema.v);
    ema.total += k * (l.total - ema.total);
    const auto p = loop.tick(step);
    std::printf("\rstep %lld/%lld  loss %.3f (mask %.3f u %.3f v %.3f)  %.2f img/s (data %.0f%%)  left %s   ",
                static_cast<long long>(step + 1), static_cast<long long>(steps), ema.total, ema.mask, ema.u,
                ema.v, st.batch / p.per_step, 100.0 * data_s / (data_s + step_s), p.left.c_str());
    std::fflush(stdout);
    loop.checkpoint_if_due([&] { save(step + 1, false); });
  }
  return loop.finish(step, save, out, ckpt_path);
}

int run_train(const cli::Args& a) {
  a.allow_only(kOptions, {"resume"});
  const std::string out = a.required("out");
  const int64_t steps = a.integer("steps", 20000);
  const int batch = static_cast<int>(a.integer("batch", 4));
  uint64_t seed = static_cast<uint64_t>(a.integer("seed", 1));  // on --resume: the checkpoint's
  const double ckpt_minutes = a.number("checkpoint-minutes", 5.0);
  if (steps < 1 || batch < 1 || batch > 64) throw cli::UsageError("--steps >= 1 and --batch in 1..64");
  const bool resume = a.has("resume");
  // Settings that fix the network, its tables or its data layout.
  train_loop::refuse_on_resume(a,
                               {"models", "preset", "size", "batch", "width", "head-width", "projection",
                                "backgrounds", "init", "dataset", "split", "images", "skip-images", "jitter",
                                "real-fraction", "encoder", "taps", "freeze-through", "occluders", "fill"},
                               changeable_flags());
  const std::string ckpt_path = train_loop::checkpoint_path(a, out);

  vk::Device dev(a.str("device"));
  render::Renderer renderer(dev);
  std::vector<render::CorrespondenceModel> cms;
  render::DetectorModel model =
      resume ? resume_model(a, ckpt_path, seed, cms) : new_model(a, batch, seed, cms);
  model.network.metadata["training"]["steps"] = steps;
  const bool profile = std::getenv("DPOD_PROFILE") != nullptr;  // per-shader device time of the first steps
  render::DetectorTraining run(dev, renderer, model, cms, resume, profile);
  print_setup(run, model, out, dev);
  return train_steps(run, steps, ckpt_minutes, profile, out, ckpt_path);
}

}  // namespace

DPOD_COMMAND(
    "train",
    "--models DIR|FILES --out MODEL [--preset small|paper] [--backgrounds DIR] [--steps N] [--batch B] "
    "[--seed S] [--size WxH] [--distance MIN:MAX] [--lr LR] [--uv-sigma CLASSES] [--head-lr-scale S] "
    "[--uv-pixels M] [--objects-per-image N] [--distractors N] [--init MODEL] [--width W] [--head-width N] "
    "[--dataset DIR [--split test] [--images N] [--skip-images N] [--real-fraction F] [--jitter on|off]] "
    "[--encoder NET.dpod|MODEL.onnx [--taps S2,S4,S8,S16] [--freeze-through LAYER|auto|none]] "
    "[--occluders DIR [--max-occluders 3]] [--scale-jitter S] [--hue H] [--blur P] [--motion-blur P] "
    "[--view-scale S] [--fill MIN:MAX] [--canonical-symmetries 1|0] [--resume] [--checkpoint-minutes M] "
    "[--projection auto|spherical|cylindrical] [--device D]",
    "Train the DPOD correspondence network on synthetic renders of the models; with --dataset, a fraction "
    "(default 0.5) of every batch are real images of a BOP dataset with targets rendered from their GT poses "
    "(--models then defaults to DIR/models; --images / --skip-images choose the images per scene as dpod "
    "eval "
    "does, so eval --skip-images N holds out what --images N trained on); --view-scale 2 trains on --size "
    "windows of views twice as large, and detect then runs the network at twice --size; --fill 0.45:0.85 "
    "trains a zoom model on object crops (each object's diameter that fraction of the crop's side), for "
    "detect/eval --zoom; --canonical-symmetries 1 (default of new runs) renders objects with BOP "
    "symmetries_discrete at one canonical pose of each look, so that a look has one (u, v) target",
    run_train);
