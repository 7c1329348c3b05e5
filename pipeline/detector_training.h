// Training the DPOD correspondence network as a library: the typed settings a DPOD model records
// (metadata "training", with every default in one place), and a DetectorTraining session that runs one
// step at a time: the batch of step k (synthetic renders from a generator seeded with (seed, k), and with
// a BOP source the real images of step k), one GraphTrainer step, and the model with its weights (and Adam
// state) whenever the caller wants to save. The command line (apps/cmd_train.cpp) parses flags into the
// settings, drives the steps, prints progress and saves checkpoints; tests and benchmarks drive the same
// session.
#pragma once
#include <cstdint>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "pipeline/detector_bop_data.h"
#include "pipeline/detector_model.h"
#include "pipeline/synthetic.h"
#include "pipeline/trainer.h"

namespace dpod::render {

// What metadata "training" holds, typed. Keys a model has and this struct does not know (the change logs
// "lr_changes", ..., "init", older keys) are kept in `json` and written back unchanged.
struct DetectorTrainingSettings {
  uint64_t seed = 1;
  int batch = 4;
  int width = 320, height = 240;  // the network's input at training
  std::string preset = "small";   // or "paper", or the encoder's network ("encoder")
  std::string encoder;            // the imported encoder's file, when the network is built on one
  std::string projection = "auto";
  std::string backgrounds, occluders;  // folders; empty = procedural backgrounds, no occluders
  // Camera to object centre (mm); models from before the setting have none and get the generator's range.
  double min_distance = 450, max_distance = 1100;
  double lr = 3e-4;
  double uv_sigma = 0;       // smoothed U/V targets, classes (train::LossWeights::uv_sigma)
  double head_lr_scale = 1;  // learning-rate factor of the three output layers
  // U/V head pixels per batch (train::LossWeights::uv_pixels); -1 = half the batch's head pixels, which
  // resolve() turns into that number.
  int64_t uv_pixels = -1;
  int objects_per_image = 4, distractors = 0, max_occluders = 3;
  double scale_jitter = 0, hue = 0, blur = 0, motion_blur = 0;  // SynthConfig's augmentations
  // Training images as size-sized windows of views view_scale times larger (objects that much larger);
  // the detector then runs the network at size x view_scale (detector_input_size).
  double view_scale = 1;
  // Object crops for the zoom stage (SynthConfig::min_fill/max_fill; pipeline/zoom.h): 0 = whole images.
  double min_fill = 0, max_fill = 0;
  // 1: symmetric objects at their canonical pose (SynthConfig::canonical_symmetries); 0: as sampled (every
  // model trained before the setting: its --resume keeps 0 unless given).
  int canonical_symmetries = 1;
  BopTrainingSource bop;     // real images; disabled = synthetic only
  double real_fraction = 0.5;  // of each batch, with bop
  int64_t step = 0, steps = 0;  // steps done; the run's step limit
  nlohmann::json json = nlohmann::json::object();  // everything read, for the keys above as written

  static DetectorTrainingSettings from_json(const nlohmann::json& training);
  nlohmann::json to_json() const;
  // Throws std::invalid_argument naming the setting when one is out of its range; sets uv_pixels = -1 to
  // its number.
  void resolve();
  // The synthetic generator's configuration for these settings and `object_count` objects.
  SynthConfig synth_config(int object_count) const;
  // Real images per batch (0 without bop).
  int real_per_batch() const;
};

// The step's generator seed: a hash of (seed, step), so that --resume draws the very batches a run without
// the stop would have.
uint64_t training_step_seed(uint64_t seed, int64_t step);

// One training run of `model` (its network, objects, and metadata "training" read through
// DetectorTrainingSettings): `cms` are the objects' correspondence models, in the model's order.
class DetectorTraining {
 public:
  // restore_optimizer: the network description carries Adam's state (a checkpoint being resumed);
  // profile: device time per dispatch of each step (GraphTrainer::profile).
  DetectorTraining(vk::Device& device, Renderer& renderer, const DetectorModel& model,
                   const std::vector<CorrespondenceModel>& cms, bool restore_optimizer, bool profile = false);
  ~DetectorTraining();

  struct StepResult {
    train::LossTerms loss;
    double data_s = 0, step_s = 0;  // wall time of making the batch and of the trainer's step
  };
  // Step `step` (its data depends on the step only). Throws when the loss is not finite.
  StepResult run_step(int64_t step);
  // The model as trained so far, settings["step"] = steps_done; with the optimizer's state for a
  // checkpoint.
  DetectorModel snapshot(int64_t steps_done, bool with_optimizer) const;

  const DetectorTrainingSettings& settings() const { return settings_; }
  const BopDetectorData* real_data() const { return real_.get(); }
  int real_per_batch() const { return n_real_; }
  train::GraphTrainer& trainer() { return *trainer_; }

 private:
  vk::Device& device_;
  Renderer& renderer_;
  DetectorModel model_;
  DetectorTrainingSettings settings_;
  SynthConfig synth_config_;
  std::vector<SynthObject> synth_, distractors_;
  std::unique_ptr<BopDetectorData> real_;
  int n_real_ = 0;
  std::unique_ptr<vk::Tensor> image_, mask_, u_, v_;
  std::unique_ptr<train::GraphTrainer> trainer_;
};

// A synthetic batch into the first slices of bound batch tensors (image, mask, u, v).
void copy_synth_batch(vk::Device& dev, const SynthBatch& b, vk::Tensor& image, vk::Tensor& mask, vk::Tensor& u,
                      vk::Tensor& v);

}  // namespace dpod::render
