#include "pipeline/refiner_train.h"

#include "pipeline/detector_training.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <optional>
#include <tuple>

#include "pipeline/settings_version.h"
#include "pose/metrics.h"

namespace dpod::render {

nlohmann::json RefinerTrainConfig::to_json() const {
  return {{"settings_version", kSettingsVersion},
          {"batch", batch},
          {"rot_noise_deg", rot_deg},
          {"trans_noise_frac", trans_frac},
          {"points", points},
          {"crops_per_image", crops_per_image},
          {"size", {synth.width, synth.height}},
          {"objects_per_image", synth.max_objects},
          {"distance", {synth.min_distance, synth.max_distance}},
          {"backgrounds", synth.backgrounds},
          {"dataset", bop.to_json()}};
}

RefinerTrainConfig RefinerTrainConfig::from_json(const nlohmann::json& j) {
  RefinerTrainConfig c;
  check_settings_version(j, "the refiner's training settings");
  c.batch = j.value("batch", c.batch);
  c.crops_per_image = j.value("crops_per_image", 1);
  c.rot_deg = j.value("rot_noise_deg", c.rot_deg);
  c.trans_frac = j.value("trans_noise_frac", c.trans_frac);
  c.points = j.value("points", c.points);
  if (j.contains("size")) c.synth.width = j["size"][0].get<int>(), c.synth.height = j["size"][1].get<int>();
  c.synth.max_objects = j.value("objects_per_image", 1);
  if (j.contains("distance"))  // older models: the generator's default range
    c.synth.min_distance = j["distance"][0].get<float>(),
    c.synth.max_distance = j["distance"][1].get<float>();
  c.synth.min_objects = 1;
  c.synth.backgrounds = j.value("backgrounds", std::string());
  if (j.contains("dataset")) c.bop = BopTrainingSource::from_json(j["dataset"]);
  return c;
}

void RefinerTrainConfig::validate() const {
  if (batch < 1) throw std::invalid_argument("refiner training: the batch must be >= 1");
  if (crops_per_image < 1 || crops_per_image > batch)
    throw std::invalid_argument("refiner training: crops per image must be in 1..batch");
  if (crops_per_image > 1 && batch / crops_per_image < kMinImagesPerBatch)
    throw std::invalid_argument(
        "refiner training: " + std::to_string(crops_per_image) + " crops per image in a batch of " +
        std::to_string(batch) + " leave " + std::to_string(batch / crops_per_image) + " images per batch; " +
        "batch norm then learns from statistics that refinement does not have (its running statistics miss "
        "the variance between images): take a batch of at least " +
        std::to_string(kMinImagesPerBatch * crops_per_image) + " or 1 crop per image");
}

uint64_t refiner_step_seed(uint64_t seed, int64_t step) {
  return training_step_seed(seed, step);  // the detector's hash: one place for both trainers
}

namespace {

std::vector<SynthObject> synth_objects(const Refiner& refiner, const std::vector<Mesh>& meshes) {
  std::vector<SynthObject> out;
  for (size_t i = 0; i < meshes.size(); ++i) {
    SynthObject o;
    o.mesh = refiner.mesh(static_cast<int>(i));
    o.class_id = static_cast<uint16_t>(i + 1);
    o.centre = 0.5f * (meshes[i].bbox_min + meshes[i].bbox_max);
    o.radius = 0.5f * (meshes[i].bbox_max - meshes[i].bbox_min).norm();
    out.push_back(o);
  }
  return out;
}

// The targets of a batch: the first object of each image, `per_image` initial poses drawn from the prior
// (image i gives items per_image * i ...), `count` in all.
std::vector<RefineItem> targets(const SynthBatch& b, const std::vector<RefinerObject>& objects,
                                double rot_deg, double trans_frac, std::mt19937_64& rng,
                                std::vector<SynthInstance>& truth, int per_image, int count) {
  std::vector<RefineItem> items;
  truth.clear();
  for (int k = 0; k < count; ++k) {
    const size_t i = static_cast<size_t>(k / per_image);
    const SynthInstance& s = b.info.at(i).instances.at(0);
    RefineItem it;
    it.object = s.object;
    it.image = static_cast<int>(i);
    it.K = b.camera.K();
    pose::perturb_pose(s.R, s.t, objects[static_cast<size_t>(s.object)].centre, rot_deg, trans_frac, rng,
                       it.R, it.t);
    items.push_back(it);
    truth.push_back(s);
  }
  return items;
}

}  // namespace

RefinerTrainer::RefinerTrainer(vk::Device& device, Renderer& renderer, const RefinerModel& model,
                               const std::vector<Mesh>& meshes, RefinerTrainConfig config, uint64_t seed,
                               vk::ops::AdamParams adam)
    : device_(device), renderer_(renderer), config_(std::move(config)), seed_(seed) {
  config_.validate();
  refiner_ = std::make_unique<Refiner>(device, renderer, model, meshes, adam);
  if (config_.bop.enabled()) bop_ = std::make_unique<BopRefinerData>(device, config_.bop, model.objects);
  synth_ = synth_objects(*refiner_, meshes);
  config_.synth.max_objects =
      std::min<int>(std::max(config_.synth.max_objects, 1), static_cast<int>(meshes.size()));
  config_.synth.min_objects = std::min(config_.synth.min_objects, config_.synth.max_objects);
  for (size_t i = 0; i < meshes.size(); ++i) {
    points_.push_back(meshes[i].positions);
    trees_.push_back(model.objects[i].symmetric ? std::make_unique<pose::KdTree3>(meshes[i].positions)
                                                : nullptr);
    diameters_.push_back(model.objects[i].diameter);
  }
}

RefinerTrainer::~RefinerTrainer() = default;

RefinerBatchLoss RefinerTrainer::step(int64_t k) {
  return run(k, true);
}
RefinerBatchLoss RefinerTrainer::evaluate(int64_t k) {
  return run(k, false);
}

RefinerBatchLoss RefinerTrainer::run(int64_t k, bool update) {
  const auto t0 = std::chrono::steady_clock::now();
  const uint64_t s = refiner_step_seed(seed_, k);
  std::mt19937_64 rng(s ^ 0x5DEECE66Dull);
  RefinerSample sample;
  std::optional<SynthBatch> b;
  const vk::Tensor* images = nullptr;
  if (bop_) {
    sample = bop_->sample(config_.batch, config_.rot_deg, config_.trans_frac, rng);
    images = &bop_->images();
  } else {
    SyntheticGenerator gen(device_, renderer_, synth_, config_.synth, s);
    const int P = std::max(config_.crops_per_image, 1);
    b = gen.next_batch((config_.batch + P - 1) / P);
    std::vector<SynthInstance> truth;
    sample.items =
        targets(*b, refiner_->objects(), config_.rot_deg, config_.trans_frac, rng, truth, P, config_.batch);
    for (const SynthInstance& t : truth) sample.R.push_back(t.R), sample.t.push_back(t.t);
    images = &b->image;
  }
  const auto& items = sample.items;
  const auto frames = refiner_->prepare(*images, items);
  data_ms_ = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  const auto out = refiner_->run(true);

  // Loss and gradient per sample; the batch loss is the mean, so each gradient is divided by N.
  const size_t N = items.size();
  std::vector<float> g_rot(4 * N), g_z(N), g_xy(2 * N);
  RefinerBatchLoss r;
  std::map<int, std::vector<Eigen::Vector3f>> sampled;  // one draw of points per object and step
  for (size_t n = 0; n < N; ++n) {
    const int o = items[n].object;
    auto it = sampled.find(o);
    if (it == sampled.end())
      it = sampled
               .emplace(o, pose::sample_points(points_[static_cast<size_t>(o)],
                                               static_cast<size_t>(config_.points), rng))
               .first;
    const pose::KdTree3* tree = trees_[static_cast<size_t>(o)].get();
    const auto* tree_points = tree ? &points_[static_cast<size_t>(o)] : nullptr;
    pose::RefineOutputs g{};
    r.loss += pose::refine_loss(frames[n], out[n], sample.R[n], sample.t[n], it->second,
                                diameters_[static_cast<size_t>(o)], &g, tree, tree_points);
    r.initial_loss +=
        pose::refine_loss(frames[n], pose::RefineOutputs{}, sample.R[n], sample.t[n], it->second,
                          diameters_[static_cast<size_t>(o)], nullptr, tree, tree_points);
    for (int c = 0; c < 4; ++c) g_rot[4 * n + c] = static_cast<float>(g[c] / N);
    g_z[n] = static_cast<float>(g[4] / N);
    g_xy[2 * n] = static_cast<float>(g[5] / N);
    g_xy[2 * n + 1] = static_cast<float>(g[6] / N);
  }
  r.loss /= N;
  r.initial_loss /= N;
  if (update) {
    auto& graph = refiner_->graph();
    graph.output_grad(0).upload(g_rot);
    graph.output_grad(1).upload(g_z);
    graph.output_grad(2).upload(g_xy);
    graph.backward_update();
  }
  return r;
}

RefinerEvalReport evaluate_refiner(Refiner& refiner, const std::vector<Mesh>& meshes,
                                   const RefinerModel& model, const RefinerTrainConfig& config, int count,
                                   uint64_t seed, int iterations) {
  RefinerTrainConfig c = config;
  c.synth.max_objects = std::min<int>(std::max(c.synth.max_objects, 1), static_cast<int>(meshes.size()));
  c.synth.min_objects = std::min(c.synth.min_objects, c.synth.max_objects);
  const auto synth = synth_objects(refiner, meshes);
  std::vector<std::unique_ptr<pose::KdTree3>> trees;
  for (size_t i = 0; i < meshes.size(); ++i)
    trees.push_back(model.objects[i].symmetric ? std::make_unique<pose::KdTree3>(meshes[i].positions)
                                               : nullptr);
  auto error = [&](const RefineItem& it, const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
    const auto& pts = meshes[static_cast<size_t>(it.object)].positions;
    const auto* tree = trees[static_cast<size_t>(it.object)].get();
    return tree ? pose::adds_error(it.R, it.t, R, t, pts, *tree) : pose::add_error(it.R, it.t, R, t, pts);
  };
  // errors[object][iteration] over the instances: ADD(-S) mm, and the rotation error in degrees
  std::map<int, std::vector<std::vector<double>>> errors, rot_errors;
  // The held-out crops: synthetic images from `seed`, or instances of the dataset's images (unjittered).
  std::optional<SyntheticGenerator> gen;
  std::unique_ptr<BopRefinerData> real;
  if (c.bop.enabled()) {
    BopTrainingSource src = c.bop;
    src.jitter = false;
    real = std::make_unique<BopRefinerData>(refiner.device(), src, model.objects);
  } else {
    gen.emplace(refiner.device(), refiner.renderer(), synth, c.synth, seed);
  }
  std::mt19937_64 rng(seed ^ 0x5DEECE66Dull);
  RefinerEvalReport report;
  for (int done = 0; done < count;) {
    const int B = std::min(c.batch, count - done);
    std::optional<SynthBatch> b;
    RefinerSample s;
    if (real) {
      s = real->sample(B, c.rot_deg, c.trans_frac, rng);
    } else {
      b = gen->next_batch(B);
      std::vector<SynthInstance> truth;
      s.items = targets(*b, refiner.objects(), c.rot_deg, c.trans_frac, rng, truth, 1, B);
      for (const SynthInstance& t : truth) s.R.push_back(t.R), s.t.push_back(t.t);
    }
    const vk::Tensor& images = real ? real->images() : b->image;
    auto& items = s.items;
    std::vector<std::vector<double>> e(items.size()), er(items.size());
    auto measure = [&] {
      for (size_t n = 0; n < items.size(); ++n) {
        e[n].push_back(error(items[n], s.R[n], s.t[n]));
        er[n].push_back(pose::rotation_error_deg(items[n].R, s.R[n]));
      }
    };
    measure();
    for (int k = 0; k < iterations; ++k) {
      refiner.refine(images, items, 1, &report.times);
      measure();
    }
    for (size_t n = 0; n < items.size(); ++n) {
      auto& per = errors[items[n].object];
      auto& per_rot = rot_errors[items[n].object];
      per.resize(static_cast<size_t>(iterations) + 1);
      per_rot.resize(per.size());
      for (size_t k = 0; k < per.size(); ++k) per[k].push_back(e[n][k]), per_rot[k].push_back(er[n][k]);
    }
    done += B;
  }
  auto row = [&](int obj_id, const std::vector<std::vector<double>>& per,
                 const std::vector<std::vector<double>>& per_rot, const std::vector<double>& diam) {
    RefinerEvalRow r;
    r.obj_id = obj_id;
    r.instances = per.empty() ? 0 : static_cast<int>(per[0].size());
    for (size_t k = 0; k < per.size(); ++k) {
      const auto& errs = per[k];
      int ok = 0;
      for (size_t i = 0; i < errs.size(); ++i) ok += pose::correct_at(errs[i], diam[i]);
      r.correct.push_back(ok);
      r.median_add_mm.push_back(errs.empty() ? 0 : pose::error_stats(errs).median);
      r.median_rot_deg.push_back(per_rot[k].empty() ? 0 : pose::error_stats(per_rot[k]).median);
    }
    return r;
  };
  std::vector<std::vector<double>> all(static_cast<size_t>(iterations) + 1), all_rot(all.size());
  std::vector<double> all_diam;
  for (const auto& [o, per] : errors) {
    const auto& per_rot = rot_errors[o];
    const double d = model.objects[static_cast<size_t>(o)].diameter;
    report.objects.push_back(row(model.objects[static_cast<size_t>(o)].obj_id, per, per_rot,
                                 std::vector<double>(per[0].size(), d)));
    for (size_t k = 0; k < per.size(); ++k) {
      all[k].insert(all[k].end(), per[k].begin(), per[k].end());
      all_rot[k].insert(all_rot[k].end(), per_rot[k].begin(), per_rot[k].end());
    }
    all_diam.insert(all_diam.end(), per[0].size(), d);
  }
  report.all = row(0, all, all_rot, all_diam);
  return report;
}

std::string format_refiner_eval(const RefinerEvalReport& r, const RefinerModel& model) {
  std::string out;
  char line[256];
  const size_t iters = r.all.correct.size();
  std::snprintf(line, sizeof line, "%8s %4s %9s", "object", "sym", "instances");
  out += line;
  for (size_t k = 0; k < iters; ++k) {
    std::snprintf(line, sizeof line, " %14s",
                  k == 0 ? "initial ADD<.1d" : ("iter " + std::to_string(k) + " ADD<.1d").c_str());
    out += line;
  }
  std::string its = "(initial";
  for (size_t k = 1; k < iters; ++k) its += ", " + std::to_string(k);
  its += ")";
  out += "   median ADD mm " + its + "   median rotation error deg " + its + "\n";
  auto print = [&](const RefinerEvalRow& row, const std::string& name, const char* sym) {
    std::snprintf(line, sizeof line, "%8s %4s %9d", name.c_str(), sym, row.instances);
    out += line;
    for (size_t k = 0; k < row.correct.size(); ++k) {
      std::snprintf(line, sizeof line, " %13.1f%%",
                    row.instances ? 100.0 * row.correct[k] / row.instances : 0.0);
      out += line;
    }
    out += "  ";
    for (double m : row.median_add_mm) {
      std::snprintf(line, sizeof line, " %7.2f", m);
      out += line;
    }
    out += "  ";
    for (double m : row.median_rot_deg) {
      std::snprintf(line, sizeof line, " %6.2f", m);
      out += line;
    }
    out += "\n";
  };
  for (const auto& row : r.objects) {
    const RefinerObject* o = model.by_obj_id(row.obj_id);
    print(row, std::to_string(row.obj_id), o && o->symmetric ? "yes" : "no");
  }
  print(r.all, "all", "");
  return out;
}

std::vector<pose::OracleReport> refine_eval_poses(Refiner& refiner, const RefinerModel& model,
                                                  const std::vector<EvalImage>& images,
                                                  const std::vector<size_t>& instance_image,
                                                  const std::vector<pose::OracleInstance>& instances,
                                                  const pose::OracleReport& base,
                                                  const std::map<int, pose::ObjectModel>& models,
                                                  int iterations, RefineTimes* times) {
  if (instance_image.size() != instances.size() || base.instances.size() != instances.size())
    throw std::invalid_argument("refine_eval_poses: one image index and one result per instance");
  std::map<size_t, std::vector<size_t>> by_image;  // found instances the refiner knows, per image
  for (size_t i = 0; i < instances.size(); ++i)
    if (base.instances[i].found && model.index_of(instances[i].obj_id) >= 0)
      by_image[instance_image[i]].push_back(i);
  std::vector<pose::InstanceResult> results = base.instances;
  std::vector<pose::OracleReport> out;
  // Image by image, all iterations at once: each image is read and uploaded once.
  std::vector<std::vector<std::pair<Eigen::Matrix3d, Eigen::Vector3d>>> poses(
      static_cast<size_t>(iterations),
      std::vector<std::pair<Eigen::Matrix3d, Eigen::Vector3d>>(results.size()));
  for (int k = 0; k < iterations; ++k)
    for (size_t i = 0; i < results.size(); ++i)
      poses[static_cast<size_t>(k)][i] = {results[i].R, results[i].t};
  size_t done = 0;
  for (const auto& [im, idx] : by_image) {
    const cv::Mat bgr = cv::imread(images[im].rgb_path, cv::IMREAD_COLOR);
    if (bgr.empty()) throw std::runtime_error("cannot read image " + images[im].rgb_path);
    std::vector<RefineItem> items;
    for (size_t i : idx) {
      items.push_back({model.index_of(instances[i].obj_id), 0, instances[i].K, results[i].R, results[i].t});
      // The correspondences the pose came from, at the scale RANSAC took as inliers.
      items.back().correspondences = &instances[i].correspondences;
      items.back().correspondence_px = base.options.ransac.threshold_px;
    }
    for (int k = 0; k < iterations; ++k) {
      refiner.refine(bgr, items, 1, times);
      for (size_t j = 0; j < idx.size(); ++j)
        poses[static_cast<size_t>(k)][idx[j]] = {items[j].R, items[j].t};
    }
    std::fprintf(stderr, "\rrefine: %zu/%zu images", ++done, by_image.size());
  }
  if (done) std::fprintf(stderr, "\n");
  for (int k = 0; k < iterations; ++k) {
    std::vector<pose::InstanceResult> r = results;
    for (size_t i = 0; i < r.size(); ++i) std::tie(r[i].R, r[i].t) = poses[static_cast<size_t>(k)][i];
    out.push_back(pose::score_poses(std::move(r), instances, models, base.options));
  }
  return out;
}

std::string format_refine_comparison(const pose::OracleReport& base,
                                     const std::vector<pose::OracleReport>& refined) {
  std::string out;
  char line[128];
  std::snprintf(line, sizeof line, "%8s %9s %12s", "object", "instances", "no refine");
  out += line;
  for (size_t k = 0; k < refined.size(); ++k) {
    std::snprintf(line, sizeof line, " %12s", ("refine " + std::to_string(k + 1)).c_str());
    out += line;
  }
  out += "   (ADD(-S)-0.1d %; median ADD mm in brackets; mean: over the objects)\n";
  auto row = [&](const std::string& name, int instances, auto get) {
    std::snprintf(line, sizeof line, "%8s %9d", name.c_str(), instances);
    out += line;
    for (size_t k = 0; k <= refined.size(); ++k) {
      const auto [pct, med] = get(k == 0 ? base : refined[k - 1]);
      std::snprintf(line, sizeof line, " %5.1f (%5.1f)", pct, med);
      out += line;
    }
    out += "\n";
  };
  for (size_t o = 0; o < base.objects.size(); ++o)
    row(std::to_string(base.objects[o].obj_id), base.objects[o].instances, [&](const pose::OracleReport& r) {
      return std::pair<double, double>(r.objects[o].correct_percent, r.objects[o].median_add_mm);
    });
  // The mean over the objects of their percentages and of their median ADDs (objects with a median).
  row("mean", base.all.instances, [&](const pose::OracleReport& r) {
    double s = 0, m = 0;
    int with_median = 0;
    for (const auto& ob : r.objects) {
      s += ob.correct_percent;
      if (std::isfinite(ob.median_add_mm)) m += ob.median_add_mm, ++with_median;
    }
    return std::pair<double, double>(r.objects.empty() ? 0 : s / r.objects.size(),
                                     with_median ? m / with_median : std::nan(""));
  });
  row("all", base.all.instances, [&](const pose::OracleReport& r) {
    return std::pair<double, double>(r.all.correct_percent, r.all.median_add_mm);
  });
  return out;
}

}  // namespace dpod::render
