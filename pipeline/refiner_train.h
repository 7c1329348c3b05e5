// Training and evaluating the refiner on synthetic data: images from the detector's generator
// (pipeline/synthetic.h: random viewpoints, lights, backgrounds, jitter and noise), the first object of
// each image the target, its initial pose drawn from the prior around the true pose
// (pose::perturb_pose); or on the GT instances of a BOP dataset's real images (pipeline/refiner_bop_data.h);
// the inputs prepared exactly as in use (pipeline/refiner.h). The loss (L1 ADD over up to `points` model
// points drawn anew every step, ADD-S for symmetric objects) and its gradient w.r.t. the network's seven
// outputs per sample are computed on the host in double precision; the device back-propagates them and takes
// the Adam step. Step k's data depends only on (seed, k), so a resumed run sees exactly what the
// uninterrupted one would.
#pragma once
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "pose/kdtree.h"
#include "pose/oracle_eval.h"
#include "pipeline/bop_eval.h"
#include "pipeline/refiner.h"
#include "pipeline/refiner_bop_data.h"
#include "pipeline/synthetic.h"

namespace dpod::render {

struct RefinerTrainConfig {
  int batch = 8;            // crops per step
  // Initial poses drawn per synthetic image (rendering the images dominates a step). Batch norm trains on
  // the batch's statistics and refines with running ones, which then miss the variance between images:
  // batch / crops_per_image must be at least kMinImagesPerBatch (measured: 8 crops of one image per batch
  // of 8 trained to a lower loss, yet refining took eval-refiner's ADD-0.1d from 62.5% to 29.0%).
  int crops_per_image = 1;
  static constexpr int kMinImagesPerBatch = 8;
  double rot_deg = 15, trans_frac = 0.1;  // the prior
  int points = 10000;                     // model points per loss evaluation
  SynthConfig synth;                      // image size, objects per image, backgrounds, jitter
  BopTrainingSource bop;                  // when enabled: real images of a BOP dataset instead of synth
  nlohmann::json to_json() const;
  static RefinerTrainConfig from_json(const nlohmann::json& j);
  // Throws std::invalid_argument naming the problem: batch < 1, crops_per_image outside 1..batch, or fewer
  // than kMinImagesPerBatch images per batch with crops_per_image > 1.
  void validate() const;
};

// The seed of step k's data (a splitmix64 of seed and k, as dpod train's).
uint64_t refiner_step_seed(uint64_t seed, int64_t step);

struct RefinerBatchLoss {
  double loss = 0;          // mean L1 ADD / diameter of the network's refined poses (before the update)
  double initial_loss = 0;  // the same for the initial poses
};

class RefinerTrainer {
 public:
  RefinerTrainer(vk::Device& device, Renderer& renderer, const RefinerModel& model,
                 const std::vector<Mesh>& meshes, RefinerTrainConfig config, uint64_t seed,
                 vk::ops::AdamParams adam = {});
  ~RefinerTrainer();

  // One optimizer step on step k's data.
  RefinerBatchLoss step(int64_t k);
  // The loss on step k's data, no update (training-mode forward: batch statistics).
  RefinerBatchLoss evaluate(int64_t k);

  Refiner& refiner() { return *refiner_; }
  const RefinerTrainConfig& config() const { return config_; }
  const BopRefinerData* bop_data() const { return bop_.get(); }  // nullptr on synthetic data
  double last_data_ms() const { return data_ms_; }

 private:
  RefinerBatchLoss run(int64_t k, bool update);
  vk::Device& device_;
  Renderer& renderer_;
  RefinerTrainConfig config_;
  uint64_t seed_;
  std::unique_ptr<Refiner> refiner_;
  std::unique_ptr<BopRefinerData> bop_;  // the real images, when config_.bop is enabled
  std::vector<SynthObject> synth_;
  std::vector<std::vector<Eigen::Vector3f>> points_;   // all vertices per object (model frame)
  std::vector<std::unique_ptr<pose::KdTree3>> trees_;  // symmetric objects only
  std::vector<double> diameters_;
  double data_ms_ = 0;
};

// ADD(-S)-0.1d of the refiner on held-out synthetic images (or, with config.bop enabled, on instances of
// the dataset's images as they are, unjittered): per object and overall, the share of instances whose
// pose is correct before refinement and after each iteration.
struct RefinerEvalRow {
  int obj_id = 0;  // 0: all objects
  int instances = 0;
  std::vector<int> correct;           // index = iterations done (0 = the initial pose)
  std::vector<double> median_add_mm;  // the same, median ADD(-S)
  std::vector<double> median_rot_deg;  // the same, median rotation error (not symmetry-aware)
};
struct RefinerEvalReport {
  std::vector<RefinerEvalRow> objects;
  RefinerEvalRow all;
  RefineTimes times;  // summed over all iterations
};
RefinerEvalReport evaluate_refiner(Refiner& refiner, const std::vector<Mesh>& meshes,
                                   const RefinerModel& model, const RefinerTrainConfig& config, int count,
                                   uint64_t seed, int iterations);
std::string format_refiner_eval(const RefinerEvalReport& r, const RefinerModel& model);

// The refiner in `dpod eval` (and `dpod detect`): the poses an evaluation found are refined in their images,
// one iteration at a time, and re-scored after each (pose::score_poses), so one run compares no refinement
// with 1, 2, ... iterations on the same instances.

// instance_image[i]: the index into `images` of instances[i]. Returns the reports after 1..iterations
// iterations; poses of objects the refiner does not know stay as they are.
std::vector<pose::OracleReport> refine_eval_poses(Refiner& refiner, const RefinerModel& model,
                                                  const std::vector<EvalImage>& images,
                                                  const std::vector<size_t>& instance_image,
                                                  const std::vector<pose::OracleInstance>& instances,
                                                  const pose::OracleReport& base,
                                                  const std::map<int, pose::ObjectModel>& models,
                                                  int iterations, RefineTimes* times = nullptr);

// ADD(-S)-0.1d per object and overall (and the mean over objects) without refinement and after each
// iteration, one column each.
std::string format_refine_comparison(const pose::OracleReport& base,
                                     const std::vector<pose::OracleReport>& refined);

}  // namespace dpod::render
