// What the commands share around BOP datasets (--split, held-out notes) and what dpod train and dpod
// train-refiner share around their training steps: the checkpoint beside the model
// (MODEL.ckpt) and where --resume continues, Ctrl-C (SIGINT) and SIGTERM ending the loop after the current
// step, the time left for the progress line, a checkpoint every few minutes, and the end (the last save and
// its message).
#pragma once
#include <atomic>
#include <chrono>
#include <climits>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <initializer_list>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "cli.h"
#include "pipeline/refiner_bop_data.h"
#include "pipeline/synthetic.h"
#include "pipeline/encoder_net.h"
#include "runtime/network_file.h"
#include "runtime/onnx_import.h"

namespace dpod::train_loop {

inline std::atomic<bool> g_stop{false};
inline void on_stop_signal(int) {
  g_stop = true;
}

// "h:mm:ss", rounded to the second.
inline std::string hms(double seconds) {
  int s = static_cast<int>(seconds + 0.5);
  char b[32];
  std::snprintf(b, sizeof b, "%d:%02d:%02d", s / 3600, s / 60 % 60, s % 60);
  return b;
}

// --split NAME: the dataset's folder of scenes (BOP's test, train_pbr, ...; default test).
inline std::string split_option(const cli::Args& a) {
  const std::string split = a.str("split", render::kDefaultSplit);
  try {
    render::check_split(split);
  } catch (const std::invalid_argument& e) {
    throw cli::UsageError(std::string("--split: ") + e.what());
  }
  return split;
}

// --dataset DIR [--split NAME] [--images N] [--skip-images N] [--jitter on|off], and --min-visib V when
// `min_visib`: the real images of a BOP dataset to train on (disabled without --dataset, which the other
// options need).
inline render::BopTrainingSource bop_source(const cli::Args& a, bool min_visib) {
  std::vector<std::string> split = {"split", "images", "skip-images", "jitter"};
  if (min_visib) split.push_back("min-visib");
  render::BopTrainingSource s;
  if (!a.has("dataset")) {
    for (const auto& k : split)
      if (a.has(k)) throw cli::UsageError("--" + k + " needs --dataset");
    return s;
  }
  if (a.str("dataset").empty()) throw cli::UsageError("--dataset expects a BOP dataset folder");
  // Absolute, so that evaluation from another folder still knows which images training saw.
  s.dataset = std::filesystem::absolute(a.str("dataset")).lexically_normal().string();
  s.split = split_option(a);
  s.max_images = static_cast<int>(a.integer("images", 0));
  s.skip_images = static_cast<int>(a.integer("skip-images", 0));
  if (s.max_images < 0 || s.skip_images < 0) throw cli::UsageError("--images and --skip-images must be >= 0");
  if (min_visib) s.min_visib = a.number("min-visib", s.min_visib);
  if (!(s.min_visib >= 0 && s.min_visib <= 1)) throw cli::UsageError("--min-visib in [0, 1]");
  s.jitter = cli::on_off(a, "jitter");
  return s;
}

// How the images [skip, skip + max) per scene (max 0: to the end) of `dataset`'s `split`, selected at
// visibility `min_visib`, relate to those a model trained on there (`trained`; training splits at
// EvalSelection's default visibility): "" when it did not train on this dataset, `held_out` (naming the
// split it trained on) when it trained on another split, else ", NOT held out: ..." when they overlap (or
// may: a looser selection counts other images), or `held_out`. A recorded training dataset that is not
// found here counts as this one when the folder names agree.
inline std::string held_out_note(const render::BopTrainingSource& trained, const std::string& dataset,
                                 const std::string& split, const std::string& who, int skip, int max,
                                 const std::string& held_out = "",
                                 double min_visib = render::EvalSelection{}.min_visib) {
  namespace fs = std::filesystem;
  if (!trained.enabled()) return "";
  const bool same = fs::exists(trained.dataset) && fs::exists(dataset)
                        ? fs::equivalent(trained.dataset, dataset)
                        : fs::path(trained.dataset).lexically_normal().filename() ==
                              fs::path(dataset).lexically_normal().filename();
  if (!same) return "";
  if (trained.split != split)
    return held_out.empty() ? "" : held_out + " (it trained on the " + trained.split + " split)";
  const long ts = trained.skip_images, te = trained.max_images ? ts + trained.max_images : LONG_MAX;
  const long es = skip, ee = max ? es + max : LONG_MAX;
  if (es < te && ts < ee) return ", NOT held out: the " + who + " trained on (some of) these images";
  if (min_visib < render::EvalSelection{}.min_visib)
    return ", perhaps NOT held out: --min-visib below training's " +
           std::to_string(render::EvalSelection{}.min_visib).substr(0, 4) +
           " counts other images in --images / --skip-images";
  return held_out;
}

// The images per scene [skip, skip + max) of `dataset`'s `split` to evaluate a model on by default: those
// after the ones it trained on, when it trained on the first ones there; all of them otherwise.
inline void default_held_out_range(const render::BopTrainingSource& trained, const std::string& dataset,
                                   const std::string& split, int& skip, int& max) {
  skip = 0, max = 0;
  if (!held_out_note(trained, dataset, split, "", 0, 0).empty() && trained.max_images > 0)
    skip = trained.skip_images + trained.max_images;
}

// The images a model is evaluated on in a BOP dataset's `split`, per scene [skip, skip + max): --images and
// --skip-images when given, else default_held_out_range. Returns held_out_note's note for the report.
inline std::string held_out_split(const cli::Args& a, const render::BopTrainingSource& trained,
                                  const std::string& dataset, const std::string& split,
                                  const std::string& who, int& skip, int& max,
                                  double min_visib = render::EvalSelection{}.min_visib) {
  if (a.has("images") || a.has("skip-images")) {
    max = static_cast<int>(a.integer("images", 0));
    skip = static_cast<int>(a.integer("skip-images", 0));
    if (max < 0 || skip < 0) throw cli::UsageError("--images and --skip-images must be >= 0");
  } else {
    default_held_out_range(trained, dataset, split, skip, max);
  }
  return held_out_note(trained, dataset, split, who, skip, max, ", held out from the images it trained on",
                       min_visib);
}

// The checkpoint of model `out`: out + ".ckpt", which must exist with --resume.
inline std::string checkpoint_path(const cli::Args& a, const std::string& out) {
  std::string path = out + ".ckpt";
  if (a.has("resume") && !std::filesystem::exists(path))
    throw std::runtime_error("--resume: no checkpoint " + path);
  return path;
}

// With --resume, settings that the checkpoint fixes would be ignored: refuse them, naming what may change.
inline void refuse_on_resume(const cli::Args& a, std::initializer_list<const char*> fixed,
                             const std::string& changeable) {
  if (!a.has("resume")) return;
  for (const char* f : fixed)
    if (a.has(f))
      throw cli::UsageError(std::string("--") + f +
                            " is fixed by the checkpoint on --resume (may change: " + changeable + ")");
}

// On --resume, from the checkpoint's "training" metadata: the step to continue at; `seed` becomes the
// checkpoint's (a --seed given must be the same).
// --init FROM (fine-tuning): copies into `dst` the weights of every layer `src` has with the same name and
// shape (net::copy_matching_weights), prints what was copied and returns the record for the training
// metadata. Throws a UsageError when no layer fits.
inline nlohmann::json init_from(net::Description& dst, const net::Description& src, const std::string& from) {
  const std::vector<std::string> kept = net::copy_matching_weights(dst, src);
  int64_t with_weights = 0;
  for (const net::Layer& l : dst.layers) with_weights += !l.weights.empty();
  if (int64_t(kept.size()) == with_weights)
    throw cli::UsageError("--init: no layer of " + from + " fits this network (another preset or --width?)");
  std::printf("initialised from %s: %lld of %lld layers (own weights: ", from.c_str(),
              static_cast<long long>(with_weights - int64_t(kept.size())),
              static_cast<long long>(with_weights));
  for (size_t i = 0; i < kept.size(); ++i) std::printf("%s%s", i ? ", " : "", kept[i].c_str());
  std::printf(")\n");
  return {{"model", from}, {"layers_copied", with_weights - int64_t(kept.size())}, {"kept", kept}};
}

inline int64_t resume_step(const cli::Args& a, const nlohmann::json& training, uint64_t& seed) {
  const int64_t start = training.value("step", 0);
  if (a.has("seed") && training.value("seed", 0ull) != seed)
    throw std::runtime_error("--seed differs from the checkpoint's (" + training["seed"].dump() + ")");
  seed = training.value("seed", 1ull);
  return start;
}

// The loop over steps start..steps-1:
//   train_loop::Loop loop(start, steps, checkpoint_minutes);
//   int64_t step = start;
//   for (; loop.running(step); ++step) {
//     ... one step ...
//     const auto p = loop.tick(step);  // progress line from p.elapsed, p.per_step, p.left
//     loop.checkpoint_if_due([&] { save(step + 1, false); });
//   }
//   return loop.finish(step, save, out, checkpoint);
class Loop {
 public:
  using clock = std::chrono::steady_clock;
  struct Progress {
    double elapsed = 0;   // seconds since the loop started
    double per_step = 0;  // seconds per step in this run
    std::string left;     // the time the remaining steps take at that rate, h:mm:ss
  };

  // Installs the SIGINT and SIGTERM handlers; the clock and the checkpoint timer start now.
  Loop(int64_t start, int64_t steps, double checkpoint_minutes)
      : start_(start), steps_(steps), checkpoint_s_(checkpoint_minutes * 60) {
    std::signal(SIGINT, on_stop_signal);
    std::signal(SIGTERM, on_stop_signal);
    t0_ = last_checkpoint_ = now_ = clock::now();
  }

  // Whether step `step` runs: one before `steps`, and no signal came.
  bool running(int64_t step) const { return step < steps_ && !g_stop; }

  // After step `step`, at time `now`.
  Progress tick(int64_t step, clock::time_point now = clock::now()) {
    now_ = now;
    Progress p;
    p.elapsed = std::chrono::duration<double>(now - t0_).count();
    p.per_step = p.elapsed / static_cast<double>(step + 1 - start_);
    p.left = hms(p.per_step * static_cast<double>(steps_ - step - 1));
    return p;
  }

  // Calls save() when the last checkpoint (or the start) is more than the interval before the last tick();
  // the interval then counts from the end of the save.
  template <typename F>
  void checkpoint_if_due(F&& save) {
    if (std::chrono::duration<double>(now_ - last_checkpoint_).count() > checkpoint_s_) {
      save();
      last_checkpoint_ = clock::now();
    }
  }

  // After the loop, stopped at `step`: ends the progress line, saves (save(step, true) writes the model too,
  // when every step ran; save(step, false) only the checkpoint) and says so. Returns the exit status: 0, or
  // 130 when a signal stopped the loop.
  template <typename Save>
  int finish(int64_t step, Save&& save, const std::string& out, const std::string& checkpoint) const {
    std::printf("\n");
    save(step, step >= steps_);
    if (g_stop) {
      std::printf("interrupted at step %lld: checkpoint %s (continue with --resume)\n",
                  static_cast<long long>(step), checkpoint.c_str());
      return 130;
    }
    std::printf("done: %s (checkpoint %s)\n", out.c_str(), checkpoint.c_str());
    return 0;
  }

 private:
  int64_t start_, steps_;
  double checkpoint_s_;
  clock::time_point t0_, last_checkpoint_, now_;
};


// --encoder NET.dpod|MODEL.onnx: a .dpod file is one `dpod import-onnx` wrote; an .onnx file is imported and
// must state its input convention in its metadata. Read before the slow preparation, so a bad file fails fast.
inline net::Description load_encoder(const cli::Args& a) {
  const std::string path = a.str("encoder");
  const bool onnx = std::filesystem::path(path).extension() == ".onnx";
  net::Description enc = onnx ? net::import_onnx(path) : net::load(path);
  // An encoder fed the wrong normalisation still trains, silently worse: the convention must be stated.
  if (onnx && !enc.metadata.at("input").value("recorded", false))
    throw cli::UsageError(path + " does not record its input convention: import it first with dpod import-onnx " + path +
                          " --out NET.dpod [--mean M --std S] (the defaults are torchvision's ImageNet ones) and "
                          "pass --encoder NET.dpod");
  return enc;
}

// [--taps S2,S4,S8,S16] [--freeze-through LAYER|auto|none]: the detector on the encoder (pipeline/encoder_net.h).
inline net::Description network_on_encoder(const cli::Args& a, const net::Description& enc,
                                           const net::DpodNetConfig& cfg, uint32_t seed) {
  const std::string path = a.str("encoder");
  net::EncoderNetConfig ec;
  ec.net = cfg;
  if (a.has("taps")) {
    std::string list = a.str("taps");
    size_t k = 0, start = 0;
    for (; k < 4; ++k) {
      const size_t comma = list.find(',', start);
      ec.taps[k] = list.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
      if (comma == std::string::npos) break;
      start = comma + 1;
    }
    if (k != 3) throw cli::UsageError("--taps expects four layer names (strides 2, 4, 8, 16), comma-separated; an empty one is found by stride");
  }
  const std::string freeze = a.str("freeze-through", "auto");
  ec.freeze_through = freeze == "none" ? "" : freeze;
  net::Description d = net::dpod_network_on_encoder(enc, ec, seed);
  std::printf("encoder %s: taps %s, %s, %s, %s; %zu layers frozen (through %s)\n", path.c_str(),
              d.metadata["taps"][0].get<std::string>().c_str(), d.metadata["taps"][1].get<std::string>().c_str(),
              d.metadata["taps"][2].get<std::string>().c_str(), d.metadata["taps"][3].get<std::string>().c_str(),
              net::frozen_layers(d).size(), freeze == "none" ? "none" : d.metadata["freeze_through"].get<std::string>().c_str());
  return d;
}

}  // namespace dpod::train_loop
