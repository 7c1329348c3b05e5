// dpod eval-corr: how good a trained network's masks and correspondences are, per object (the DPOD paper's
// correspondence table): mask IoU, detection rate and the 3D correspondence error in mm, at the heads'
// resolution (definitions in pipeline/corr_eval.h). On held-out synthetic images (the training generator's
// settings with a seed training never used) or on a BOP dataset (GT from renders of the GT poses).
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "cli.h"
#include "pipeline/corr_eval.h"
#include "pipeline/detector.h"
#include "renderer/bop_scene.h"
#include "train_loop.h"

using namespace dpod;
namespace fs = std::filesystem;

namespace {

// Default held-out seed: the training seed plus a large prime (training draws step k from a hash of
// (seed, k), so neither the seed itself nor its neighbours are special; the offset only keeps the default
// reproducible and visibly different).
constexpr uint64_t kHeldOutOffset = 1000003;

void write_text(const std::string& path, const std::string& text) {
  std::ofstream f(path);
  if (!(f << text) || !f.flush()) throw std::runtime_error("cannot write " + path);
}

// The command's options, checked.
struct EvalCorrSettings {
  std::string model_path, json_path, dataset;
  bool synthetic = false, bop = false;
  long n_synth = 0;
};

EvalCorrSettings parse_settings(const cli::Args& a) {
  a.allow_only({"model", "synthetic", "seed", "dataset", "split", "scene", "images", "skip-images",
                "min-visib", "json", "device", "batch", "distractors"},
               {}, {"synthetic"});
  EvalCorrSettings s;
  s.model_path = a.required("model");
  s.synthetic = a.has("synthetic"), s.bop = a.has("dataset");
  if (s.synthetic == s.bop) throw cli::UsageError("give either --synthetic N or --dataset DIR");
  if (s.synthetic &&
      (a.has("scene") || a.has("images") || a.has("skip-images") || a.has("min-visib") || a.has("split")))
    throw cli::UsageError("--split, --scene, --images, --skip-images and --min-visib go with --dataset");
  if (s.bop && (a.has("seed") || a.has("distractors")))
    throw cli::UsageError("--seed and --distractors go with --synthetic");
  s.json_path = a.str("json");
  if (a.has("json") && s.json_path.empty()) throw cli::UsageError("--json expects a file name");
  // --synthetic alone: 100 images.
  s.n_synth = !s.synthetic ? 0 : a.str("synthetic").empty() ? 100 : a.integer("synthetic", 100);
  if (s.synthetic && s.n_synth < 1) throw cli::UsageError("--synthetic expects a number of images >= 1");
  s.dataset = a.str("dataset");
  if (s.bop && !fs::is_directory(s.dataset))
    throw std::runtime_error("dataset folder not found: " + s.dataset);
  return s;
}

// The dataset's images to evaluate, with what the selection was (scenes, the held-out split).
struct BopSelection {
  render::EvalSelection sel;
  std::vector<int> scenes;
  std::vector<render::EvalImage> images;
  std::string held_out;
};

BopSelection select_images(const cli::Args& a, const std::string& dataset, const nlohmann::json& training) {
  BopSelection b;
  b.sel.min_visib = a.number("min-visib", b.sel.min_visib);
  b.sel.split = train_loop::split_option(a);
  // A detector trained on this dataset's first N images (dpod train --dataset --images N) is evaluated on the
  // others by default.
  b.held_out = train_loop::held_out_split(
      a, render::BopTrainingSource::from_json(training.value("bop", nlohmann::json())), dataset, b.sel.split,
      "detector", b.sel.skip_images, b.sel.max_images, b.sel.min_visib);
  b.scenes = a.has("scene") ? std::vector<int>{int(a.integer("scene", 0))}
                            : render::dataset_scenes(dataset, b.sel.split);
  for (int s : b.scenes) {
    auto list = render::load_eval_images(dataset, s, b.sel);
    b.images.insert(b.images.end(), std::make_move_iterator(list.begin()),
                    std::make_move_iterator(list.end()));
  }
  if (b.images.empty())
    throw std::runtime_error(dataset + ": no image with a GT instance passing the selection");
  if (!fs::is_directory(fs::path(dataset) / "models"))
    throw std::runtime_error(dataset + ": no models/ folder (needed to render the GT)");
  return b;
}

std::string bop_source_line(const std::string& dataset, const BopSelection& b) {
  char t[128];
  std::snprintf(t, sizeof t, ", %zu scene(s), %zu images, instances with visib_fract >= %.2f",
                b.scenes.size(), b.images.size(), b.sel.min_visib);
  std::string source = "dataset " + dataset + " (" + b.sel.split + ")" + t;
  if (b.sel.skip_images > 0)
    source += ", after the first " + std::to_string(b.sel.skip_images) + " per scene";
  return source + b.held_out;
}

// On held-out synthetic images (the training generator's, --distractors N per image); `source` says which.
render::CorrReport eval_synthetic(vk::Device& dev, render::Renderer& renderer,
                                  const render::DetectorModel& model, const cli::Args& a,
                                  const EvalCorrSettings& s, uint64_t seed, uint64_t train_seed,
                                  const render::CorrProgress& progress, std::string& source) {
  const auto objects = render::synth_objects_of(renderer, model);
  render::SynthConfig sc = render::training_synth_config(model);  // the training images' generator
  sc.max_distractors = int(a.integer("distractors", sc.max_distractors));
  if (sc.max_distractors < 0 || sc.max_distractors > 64) throw cli::UsageError("--distractors expects 0..64");
  render::CorrReport report = render::eval_corr_synthetic(dev, renderer, model, objects, sc, int(s.n_synth),
                                                          seed, progress, int(a.integer("batch", 4)));
  source = "synthetic, " + std::to_string(s.n_synth) + " images, seed " + std::to_string(seed) +
           " (training seed " + std::to_string(train_seed) + ")" +
           (sc.max_distractors > 0 ? ", up to " + std::to_string(sc.max_distractors) + " distractors" : "");
  return report;
}

void write_json(const EvalCorrSettings& s, const render::CorrReport& report, const std::string& source, int W,
                int H, uint64_t seed, uint64_t train_seed, const BopSelection& b) {
  nlohmann::json j = render::corr_report_json(report);
  j["model"] = s.model_path;
  j["source"] = source;
  j["input_size"] = {W, H};
  if (s.synthetic) j["seed"] = seed, j["training_seed"] = train_seed;
  if (s.bop)
    j["dataset"] = s.dataset, j["split"] = b.sel.split, j["scenes"] = b.scenes,
    j["min_visib"] = b.sel.min_visib;
  write_text(s.json_path, j.dump(2) + "\n");
  std::printf("wrote %s\n", s.json_path.c_str());
}

int run_eval_corr(const cli::Args& a) {
  const EvalCorrSettings s = parse_settings(a);
  render::DetectorModel model = render::load_model_file(s.model_path);
  // Photographs go in at the detector's input size, synthetic images at the training size.
  const auto [W, H] = s.bop ? render::detector_input_size(model) : render::training_input_size(model);
  const nlohmann::json& training = model.network.metadata["training"];
  const uint64_t train_seed = training.value("seed", uint64_t(1));
  const BopSelection b = s.bop ? select_images(a, s.dataset, training) : BopSelection{};
  uint64_t seed = train_seed + kHeldOutOffset;
  if (s.synthetic && a.has("seed")) {
    seed = uint64_t(a.integer("seed", 0));
    if (seed == train_seed)
      throw cli::UsageError("--seed " + std::to_string(seed) + " is the model's training seed; take another");
  }

  vk::Device dev(a.str("device"));
  render::Renderer renderer(dev);
  const auto t0 = std::chrono::steady_clock::now();
  auto progress = [&](size_t done, size_t total, const std::string& what) {
    const double sec = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::fprintf(stderr, "\reval-corr: %s, %zu/%zu images, %.1f s   ", what.c_str(), done, total, sec);
    std::fflush(stderr);
  };
  render::CorrReport report;
  std::string source;
  if (s.synthetic) {
    report = eval_synthetic(dev, renderer, model, a, s, seed, train_seed, progress, source);
  } else {
    render::ModelCache models(renderer, s.dataset + "/models");
    report = render::eval_corr_bop(dev, renderer, model, models, b.images, progress);
    source = bop_source_line(s.dataset, b);
  }
  std::fprintf(stderr, "\n");
  std::printf("model %s: %zu objects, input %dx%d, device %s\n", s.model_path.c_str(), model.objects.size(),
              W, H, dev.info().name.c_str());
  std::printf("source: %s\n", source.c_str());
  std::fputs(render::format_corr_table(report).c_str(), stdout);
  if (!s.json_path.empty()) write_json(s, report, source, W, H, seed, train_seed, b);
  return 0;
}

}  // namespace

DPOD_COMMAND("eval-corr",
             "--model MODEL (--synthetic [N] [--seed S] [--distractors N] | --dataset DIR [--split test] "
             "[--scene N] [--images K] "
             "[--skip-images K] "
             "[--min-visib 0.1]) [--batch B] [--json FILE] [--device D]",
             "Mask IoU, detection rate and correspondence error (mm) per object of a trained model, on "
             "held-out synthetic images (default seed: training seed + 1000003) or a BOP dataset",
             run_eval_corr);
