// dpod train-refiner: trains the DPOD refiner (pipeline/refiner_train.h) on synthetic images of the CAD
// models, or on the real images of a BOP dataset (--dataset): the initial pose of each crop drawn around the
// true one (--rot-noise degrees, --trans-noise x the distance), loss L1 ADD(-S) over up to --points model
// points. As dpod train: a progress line, checkpoints (MODEL.ckpt: weights, running statistics, Adam state,
// step) written atomically every few minutes, at the end and at Ctrl-C, and --resume continues exactly (step
// k's data comes from (seed, k)).
#include <cstdio>
#include <filesystem>

#include "cli.h"
#include "pipeline/refiner_train.h"
#include "train_loop.h"

using namespace dpod;
namespace fs = std::filesystem;

namespace {

// The meshes of a model's objects, from their source files (or, with --models, that folder or list).
std::vector<render::Mesh> load_meshes(const render::RefinerModel& m) {
  std::vector<render::Mesh> meshes;
  for (const auto& o : m.objects) {
    if (!fs::exists(o.source))
      throw std::runtime_error("object " + std::to_string(o.obj_id) + ": CAD model " + o.source +
                               " not found");
    meshes.push_back(render::load_model(o.source));
  }
  return meshes;
}

// The training data's settings of a new run, checked.
render::RefinerTrainConfig train_config(const cli::Args& a) {
  render::RefinerTrainConfig tc;
  tc.batch = static_cast<int>(a.integer("batch", 8));
  tc.rot_deg = a.number("rot-noise", 15);
  tc.trans_frac = a.number("trans-noise", 0.1);
  tc.points = static_cast<int>(a.integer("points", 10000));
  tc.crops_per_image = static_cast<int>(a.integer("crops-per-image", 1));
  try {
    tc.validate();  // --batch and --crops-per-image together
  } catch (const std::invalid_argument& e) {
    throw cli::UsageError(std::string("--crops-per-image: ") + e.what());
  }
  const std::string size = a.str("size", "320x240");
  if (std::sscanf(size.c_str(), "%dx%d", &tc.synth.width, &tc.synth.height) != 2 || tc.synth.width < 32 ||
      tc.synth.height < 32)
    throw cli::UsageError("--size expects WxH (e.g. 320x240), got '" + size + "'");
  tc.synth.max_objects = static_cast<int>(a.integer("objects-per-image", 1));
  const auto [dmin, dmax] = cli::parse_distance_range(a.str("distance", "450:1100"));
  tc.synth.min_distance = float(dmin), tc.synth.max_distance = float(dmax);
  tc.synth.backgrounds = a.str("backgrounds");
  tc.bop = train_loop::bop_source(a, true);
  if (tc.bop.enabled())  // real images: the synthetic generator's settings do not apply
    for (const char* k : {"size", "objects-per-image", "distance", "backgrounds", "crops-per-image"})
      if (a.has(k)) throw cli::UsageError(std::string("--") + k + " is for synthetic data, not --dataset");
  if (tc.batch < 1 || tc.batch > 64) throw cli::UsageError("--batch in 1..64");
  if (tc.rot_deg < 0 || tc.trans_frac < 0)
    throw cli::UsageError("--rot-noise and --trans-noise must be >= 0");
  if (tc.points < 1) throw cli::UsageError("--points must be >= 1");
  return tc;
}

// A new refiner: its network (from --init where given), crop scale and objects (with their meshes); returns
// the training settings to record.
nlohmann::json new_refiner(const cli::Args& a, uint64_t seed, render::RefinerModel& model,
                           std::vector<render::Mesh>& meshes) {
  const render::RefinerTrainConfig tc = train_config(a);
  net::RefinerNetConfig nc;
  nc.crop = static_cast<int>(a.integer("crop", nc.crop));
  nc.width_base = static_cast<int>(a.integer("width", nc.width_base));
  nc.hidden = static_cast<int>(a.integer("hidden", nc.hidden));
  nc.rotation = a.str("rotation", nc.rotation);  // refiner_network refuses other values
  nc.rotation_input = a.str("rotation-input", nc.rotation_input);
  model.crop_scale = a.number("crop-scale", model.crop_scale);
  if (!(model.crop_scale > 0.5 && model.crop_scale < 5)) throw cli::UsageError("--crop-scale in (0.5, 5)");
  // --encoder: both branches frozen copies of an imported ImageNet encoder (pipeline/refiner_net.h).
  if (a.has("encoder")) {
    model.network = net::refiner_network_on_encoder(train_loop::load_encoder(a), nc, a.str("encoder-tap"),
                                                    static_cast<uint32_t>(seed));
  } else {
    if (a.has("encoder-tap")) throw cli::UsageError("--encoder-tap needs --encoder");
    model.network = net::refiner_network(nc, static_cast<uint32_t>(seed));  // checks the config
  }
  // With --dataset the objects default to the dataset's models.
  const std::string models = a.has("dataset") && !a.has("models")
                                 ? (fs::path(tc.bop.dataset) / "models").string()
                                 : a.required("models");
  model.objects = render::refiner_objects(models, &meshes);
  nlohmann::json training = tc.to_json();
  // Fine-tuning: the refiner's weights do not depend on the crop size (global pooling before the heads; the
  // spatial rotation input max-pools to 4 x 4 whatever the crop), so --init can start, e.g., a --crop 96
  // refiner from a trained --crop 64 one.
  if (a.has("init")) {
    net::Description src = render::load_refiner_model(a.str("init")).network;
    // A refiner whose rotation outputs mean something else, or come from other features (an older,
    // "absolute" or "pooled" one), gives no rotation output layer: it starts at zero here, so the new
    // refiner still returns its input pose.
    const net::RefinerNetConfig from = render::RefinerModel{src}.config();
    if (from.rotation != nc.rotation || from.rotation_input != nc.rotation_input)
      std::erase_if(src.layers, [](const net::Layer& l) { return l.name == "rot"; });
    training["init"] = train_loop::init_from(model.network, src, a.str("init"));
  }
  if (a.has("encoder")) training["encoder"] = a.str("encoder");
  training["seed"] = seed;
  training["lr"] = a.number("lr", 3e-4);
  training["step"] = 0;
  return training;
}

// The checkpoint's refiner and meshes; returns the step it continues from (`training` its settings, with a
// change of --lr recorded with its step, as dpod train does).
int64_t resume_refiner(const cli::Args& a, const std::string& ckpt_path, uint64_t& seed,
                       render::RefinerModel& model, std::vector<render::Mesh>& meshes,
                       nlohmann::json& training) {
  model = render::load_refiner_model(ckpt_path);
  training = model.network.metadata.at("training");
  const int64_t start = train_loop::resume_step(a, training, seed);
  if (a.has("lr")) {
    training["lr_changes"].push_back(
        {{"step", start}, {"from", training.value("lr", 3e-4)}, {"to", a.number("lr", 3e-4)}});
    training["lr"] = a.number("lr", 3e-4);
  }
  meshes = load_meshes(model);
  std::printf("resuming %s at step %lld\n", ckpt_path.c_str(), static_cast<long long>(start));
  return start;
}

void print_setup(const std::string& out, const render::RefinerModel& model,
                 const render::RefinerTrainConfig& tc, render::RefinerTrainer& trainer,
                 const vk::Device& dev) {
  const auto nc = model.config();
  const auto& graph = trainer.refiner().graph();
  std::printf(
      "%s: %zu objects, crop %d (x%.2f diameter), width %d, batch %d, prior %.1f deg / %.0f%%, %zu "
      "parameters (%zu trained), device %s\n",
      out.c_str(), model.objects.size(), nc.crop, model.crop_scale, nc.width_base, tc.batch, tc.rot_deg,
      100 * tc.trans_frac, graph.parameter_count(), graph.trained_parameter_count(), dev.info().name.c_str());
  if (const render::BopRefinerData* d = trainer.bop_data())
    std::printf("real images: %s (%s), %zu images, %zu instances with visib_fract >= %.2f%s\n",
                tc.bop.dataset.c_str(), tc.bop.split.c_str(), d->image_count(), d->instance_count(),
                tc.bop.min_visib, tc.bop.jitter ? ", jittered" : "");
}

const std::vector<std::string> kOptions = {"models",
                                           "out",
                                           "steps",
                                           "batch",
                                           "seed",
                                           "rot-noise",
                                           "trans-noise",
                                           "crop",
                                           "width",
                                           "hidden",
                                           "lr",
                                           "size",
                                           "backgrounds",
                                           "objects-per-image",
                                           "points",
                                           "crop-scale",
                                           "crops-per-image",
                                           "distance",
                                           "init",
                                           "checkpoint-minutes",
                                           "device",
                                           "rotation",
                                           "rotation-input",
                                           "dataset",
                                           "split",
                                           "images",
                                           "skip-images",
                                           "min-visib",
                                           "jitter",
                                           "encoder",
                                           "encoder-tap"};

// The steps from `start` to `steps`: the progress line, a checkpoint every `ckpt_minutes`, the end (the
// model and its checkpoint, `training` recording the step).
int train_steps(render::RefinerTrainer& trainer, const render::RefinerModel& model, nlohmann::json& training,
                int64_t start, int64_t steps, double ckpt_minutes, const std::string& out,
                const std::string& ckpt_path) {
  auto save = [&](int64_t step, bool final_model) {
    training["step"] = step;
    render::RefinerModel m = model;
    m.network = trainer.refiner().graph().export_description(true);
    m.network.metadata["training"] = training;
    render::save_refiner_model(m, ckpt_path);
    if (final_model) {
      m.network = trainer.refiner().graph().export_description(false);
      m.network.metadata["training"] = training;
      render::save_refiner_model(m, out);
    }
  };
  const int batch = trainer.config().batch;
  train_loop::Loop loop(start, steps, ckpt_minutes);
  double ema = 0, ema_initial = 0, data_ms = 0;
  int64_t step = start;
  for (; loop.running(step); ++step) {
    const render::RefinerBatchLoss l = trainer.step(step);
    if (!std::isfinite(l.loss))
      throw std::runtime_error("the loss became " + std::to_string(l.loss) + " at step " +
                               std::to_string(step));
    const double k = step == start ? 1.0 : 0.05;
    ema += k * (l.loss - ema);
    ema_initial += k * (l.initial_loss - ema_initial);
    data_ms += trainer.last_data_ms();
    const auto p = loop.tick(step);
    std::printf(
        "\rstep %lld/%lld  loss %.4f (initial poses %.4f; L1 ADD / diameter)  %.1f crops/s (data %.0f%%)  "
        "left %s   ",
        static_cast<long long>(step + 1), static_cast<long long>(steps), ema, ema_initial, batch / p.per_step,
        100.0 * data_ms / 1000.0 / p.elapsed, p.left.c_str());
    std::fflush(stdout);
    loop.checkpoint_if_due([&] { save(step + 1, false); });
  }
  return loop.finish(step, save, out, ckpt_path);
}

int run_train_refiner(const cli::Args& a) {
  a.allow_only(kOptions, {"resume"});
  const std::string out = a.required("out");
  const int64_t steps = a.integer("steps", 20000);
  uint64_t seed = static_cast<uint64_t>(a.integer("seed", 1));
  const double ckpt_minutes = a.number("checkpoint-minutes", 5.0);
  if (steps < 1) throw cli::UsageError("--steps must be >= 1");
  train_loop::refuse_on_resume(
      a, {"models",          "batch",    "rot-noise",   "trans-noise",       "crop",           "width",
          "hidden",          "size",     "backgrounds", "objects-per-image", "points",         "crop-scale",
          "crops-per-image", "distance", "init",        "rotation",          "rotation-input", "dataset",
          "split",           "images",   "skip-images", "min-visib",         "jitter",         "encoder",
          "encoder-tap"},
      "--lr");
  const std::string ckpt_path = train_loop::checkpoint_path(a, out);
  const bool resume = a.has("resume");
  render::RefinerModel model;
  std::vector<render::Mesh> meshes;
  nlohmann::json training;
  const int64_t start = resume ? resume_refiner(a, ckpt_path, seed, model, meshes, training) : 0;
  if (!resume) training = new_refiner(a, seed, model, meshes);
  training["steps"] = steps;
  const render::RefinerTrainConfig tc = render::RefinerTrainConfig::from_json(training);

  vk::Device dev(a.str("device"));
  render::Renderer renderer(dev);
  vk::ops::AdamParams adam;
  adam.lr = training.value("lr", 3e-4f);
  render::RefinerTrainer trainer(dev, renderer, model, meshes, tc, seed, adam);
  if (resume) trainer.refiner().graph().restore_optimizer(model.network);
  print_setup(out, model, tc, trainer, dev);
  return train_steps(trainer, model, training, start, steps, ckpt_minutes, out, ckpt_path);
}

}  // namespace

DPOD_COMMAND(
    "train-refiner",
    "--models DIR|FILES --out MODEL [--steps N] [--batch B] [--seed S] [--resume] [--rot-noise DEG] "
    "[--trans-noise FRAC] [--crop PX] [--width C] [--hidden H] [--crop-scale K] [--lr LR] [--size WxH] "
    "[--init REFINER] [--rotation delta|absolute] [--rotation-input spatial|pooled] "
    "[--encoder NET.dpod|MODEL.onnx [--encoder-tap LAYER]] "
    "[--distance MIN:MAX] "
    "[--backgrounds DIR] [--objects-per-image N] [--crops-per-image N] [--points N] [--checkpoint-minutes M] "
    "[--dataset DIR [--split test] [--images N] [--skip-images N] [--min-visib V] [--jitter on|off]] "
    "[--device D]",
    "Train the DPOD refiner on synthetic crops, or with --dataset on the GT instances of a BOP dataset's "
    "real "
    "images (--models then defaults to DIR/models; --images / --skip-images choose the images per scene as "
    "dpod eval does, so eval --skip-images N holds out what --images N trained on), with initial poses "
    "perturbed around the truth (defaults 15 degrees, 10% of the distance); loss L1 ADD(-S)",
    run_train_refiner);
