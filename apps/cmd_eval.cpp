// dpod eval: pose accuracy on a BOP dataset. A correspondence source gives each evaluated GT instance its
// 2D-3D correspondences, the pose block (RANSAC-PnP) turns them into poses, and the poses are scored per
// object: ADD(-S) below 10% of the diameter (ADD-S for the objects models_info marks symmetric), median
// rotation / translation errors, PnP time. --oracle takes the correspondences from renders of the GT poses
// (pipeline/bop_eval.h), optionally degraded by pixel noise and outliers: the ceiling for a perfect network.
// --model takes them from the trained detector (pipeline/detector.h): per image the network's mask and
// (u, v) maps are decoded into regions, each gets a RANSAC-PnP pose, and each GT instance is given the
// correspondences of the most confident region of its object in that image (none: not found); the pose
// block then scores them as it does the oracle's (its RANSAC-PnP on those correspondences gives the
// reported pose and confidence). --ransac-sweep repeats the scoring for 5 .. 500 RANSAC iterations.
// --model also gives the paper's detection and correspondence figures: detection AP (pose/detection_ap.h)
// of every detection (score = inlier ratio, the region's box) against the GT instances' bbox_visib from
// scene_gt_info.json, and the 3D error of the correspondences each GT instance was given against the exact
// surface points of a render of the GT poses at the network's input size (pipeline/corr_eval.h, the
// render eval-corr makes), looked up at the correspondences' own head pixels. A detector trained on this
// dataset's first N images (dpod train --dataset --images N) is evaluated on the images after them unless
// --images / --skip-images choose, as eval-corr and eval-refiner do.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <limits>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <optional>
#include <set>

#include "cli.h"
#include "pose/bop_io.h"
#include "pose/detection_ap.h"
#include "pose/metrics.h"
#include "pose/oracle_eval.h"
#include "pipeline/bop_eval.h"
#include "pipeline/detector.h"
#include "pipeline/detector_eval.h"
#include "pipeline/refiner_train.h"
#include "train_loop.h"

using namespace dpod;

namespace {

struct Source {
  std::string description;  // for the output
  std::string table_header;  // names the correspondences above the ADD table
  std::unique_ptr<render::Renderer> renderer;
  std::unique_ptr<render::ModelCache> models;  // --oracle: the correspondence models
  render::CorrespondenceSource correspondences;
  // --model only: the detector, its figures and stage times.
  std::unique_ptr<render::DetectorModel> model;
  std::unique_ptr<render::DetectorEvalSource> detector;
};

render::CorrespondenceOptions correspondence_options(const cli::Args& a) {
  render::CorrespondenceOptions o;
  try {
    o.projection = render::parse_projection(a.str("projection", "auto"));
    o.centre = render::parse_centre_choice(a.str("centre", "auto"));
  } catch (const std::runtime_error& e) {
    throw cli::UsageError(e.what());
  }
  if (o.projection == render::Projection::UVW)
    throw cli::UsageError("--projection uvw has no (u, v) table; use spherical, cylindrical or auto");
  const std::string layer = a.str("layer", "area");
  if (layer != "outermost" && layer != "area")
    throw cli::UsageError("--layer expects outermost or area, got '" + layer + "'");
  o.layer = layer == "area" ? render::LayerChoice::LargestArea : render::LayerChoice::Outermost;
  return o;
}

// Throws the usage errors of the source options, before anything is loaded.
void check_source_options(const cli::Args& a) {
  if (a.has("model") == a.has("oracle"))
    throw cli::UsageError(
        "give either --model MODEL (the trained detector) or --oracle (ground-truth correspondences)");
  if (a.has("model") && a.str("model").empty()) throw cli::UsageError("--model expects a model file");
  const std::string points = a.str("points", "decoded");
  if (points != "decoded" && points != "exact")
    throw cli::UsageError("--points expects decoded or exact, got '" + points + "'");
  correspondence_options(a);
}

// The detector as a source (pipeline/detector_eval.h); the RANSAC threshold in head pixels unless given.
Source detector_source(const cli::Args& a, vk::Device& dev, const std::string& dataset,
                       const pose::RansacPnpOptions& ransac) {
  Source s;
  const std::string path = a.str("model");
  s.model = std::make_unique<render::DetectorModel>(render::load_model_file(path));
  render::DetectorOptions opt;
  opt.ransac = ransac;
  if (!a.has("threshold")) opt.threshold_head_px = 1;  // as eval's own PnP below
  s.detector = std::make_unique<render::DetectorEvalSource>(dev, *s.model, dataset + "/models", opt);
  const render::Detector& det = s.detector->detector();
  s.description = "detector " + path + " (input " + std::to_string(det.input_width()) + "x" +
                  std::to_string(det.input_height()) + ")";
  s.table_header = "detector correspondences (most confident region per object and image)";
  s.correspondences = s.detector->source();
  return s;
}

Source make_source(const cli::Args& a, vk::Device& dev, const std::string& dataset,
                   const pose::RansacPnpOptions& ransac) {
  check_source_options(a);
  if (a.has("model")) return detector_source(a, dev, dataset, ransac);
  const std::string points = a.str("points", "decoded");
  Source s;
  s.description = "oracle (GT renders, " + points + " points)";
  s.table_header = "oracle correspondences";
  s.renderer = std::make_unique<render::Renderer>(dev);
  s.models =
      std::make_unique<render::ModelCache>(*s.renderer, dataset + "/models", correspondence_options(a));
  s.correspondences =
      render::oracle_source(*s.renderer, *s.models,
                            points == "exact" ? render::OraclePoints::Exact : render::OraclePoints::Decoded);
  return s;
}

// The RANSAC inlier threshold defaults to max(1 px, --noise): at the pose block's 1 px a noise of sigma
// > 1 px leaves too few inliers per hypothesis (measured on LM-O with exact points, --noise 2 --outliers
// 0.3: 88.4% at 1 px, 98.3% at 2 px). The pose block's own default stays 1 px.
pose::OracleOptions eval_options(const cli::Args& a) {
  pose::OracleOptions o;
  o.noise_px = a.number("noise", 0);
  o.outlier_fraction = a.number("outliers", 0);
  o.seed = uint64_t(a.integer("seed", 1));
  o.ransac.iterations = int(a.integer("ransac-iters", o.ransac.iterations));
  o.ransac.threshold_px = a.number("threshold", std::max(o.ransac.threshold_px, o.noise_px));
  if (o.noise_px < 0) throw cli::UsageError("--noise must be >= 0");
  if (o.outlier_fraction < 0 || o.outlier_fraction > 1) throw cli::UsageError("--outliers must be in [0, 1]");
  if (o.ransac.iterations < 1) throw cli::UsageError("--ransac-iters must be >= 1");
  if (!(o.ransac.threshold_px > 0)) throw cli::UsageError("--threshold must be > 0");
  return o;
}

void write_text(const std::string& path, const std::string& text) {
  std::ofstream f(path);
  if (!(f << text) || !f.flush()) throw std::runtime_error("cannot write " + path);
}

}  // namespace

DPOD_COMMAND(
    "eval",
    "--dataset DIR [--split test] --oracle|--model MODEL [--ransac-sweep] [--scene N] [--noise PX] "
    "[--outliers FRAC] "
    "[--ransac-iters N] [--threshold PX] "
    "[--min-visib 0.1] [--targets bop19|all] [--points decoded|exact] "
    "[--projection auto|spherical|cylindrical] [--centre auto|bbox|mean|centroid] [--layer area|outermost] "
    "[--images N] [--skip-images N] [--seed S] [--json FILE] [--csv FILE] [--refine N --refiner MODEL "
    "[--probe on|off] "
    "[--rot-refit on|off]] "
    "[--device D]",
    "Pose accuracy per object (ADD(-S)-0.1d, median errors) on a BOP dataset, from ground-truth "
    "correspondences (--oracle) or the trained detector (--model; one trained on this dataset's first N "
    "images is evaluated on the others unless --images / --skip-images are given; "
    "--ransac-sweep: ADD and PnP time for 5 .. 500 iterations). --threshold (RANSAC inlier reprojection "
    "error) defaults to max(1 px, --noise), with --model to one pixel of the network's heads; "
    "--projection/--centre/--layer choose the correspondence model (default auto: per object the variant "
    "whose table leaves the least surface area on other layers; layered cells keep the largest layer); "
    "--refine N refines the found poses with a trained refiner and compares 0..N iterations",
    [](const cli::Args& a) {
      a.allow_only({"dataset", "model", "scene", "noise", "outliers", "ransac-iters", "threshold", "min-visib",
                    "targets", "points", "projection", "centre", "layer", "images", "skip-images", "seed",
                    "json", "csv", "device", "refine", "refiner", "probe", "rot-refit", "split"},
                   {"oracle", "ransac-sweep"});
      const int refine = int(a.integer("refine", 0));
      if (refine < 0 || refine > 10) throw cli::UsageError("--refine expects 0..10 iterations");
      if (refine > 0 && a.str("refiner").empty()) throw cli::UsageError("--refine needs --refiner MODEL");
      const bool probe = cli::refiner_probe(a);  // a bad value fails now, not after the evaluation
      const bool refit = cli::rotation_refit(a);
      const std::string dataset = a.required("dataset");
      pose::OracleOptions options = eval_options(a);
      render::EvalSelection sel;
      sel.split = train_loop::split_option(a);
      try {
        sel.targets = render::parse_eval_targets(a.str("targets", "all"));
      } catch (const std::invalid_argument& e) {
        throw cli::UsageError(std::string("--") + e.what());
      }
      if (sel.targets == render::EvalTargets::Bop19 && sel.split != render::kDefaultSplit)
        throw cli::UsageError("--targets bop19 lists test images: it needs --split test");
      sel.min_visib = a.number("min-visib", sel.min_visib);
      sel.max_images = int(a.integer("images", 0));
      sel.skip_images = int(a.integer("skip-images", 0));
      if (sel.max_images < 0 || sel.skip_images < 0)
        throw cli::UsageError("--images and --skip-images must be >= 0");
      const std::string json_path = a.str("json"), csv_path = a.str("csv");
      if (a.has("json") && json_path.empty()) throw cli::UsageError("--json expects a file name");
      if (a.has("csv") && csv_path.empty()) throw cli::UsageError("--csv expects a file name");
      check_source_options(a);

      std::vector<int> scenes;
      if (a.has("scene"))
        scenes.push_back(int(a.integer("scene", 0)));
      else
        scenes = render::dataset_scenes(dataset, sel.split);
      vk::Device dev(a.str("device"));
      // The detector before the images: one trained on this dataset's first N images (dpod train --dataset
      // --images N) is evaluated on the others unless --images / --skip-images say otherwise, as in
      // eval-corr.
      std::optional<Source> source;
      std::string held_out;
      if (a.has("model")) {
        source.emplace(make_source(a, dev, dataset, options.ransac));
        held_out = train_loop::held_out_split(
            a,
            render::BopTrainingSource::from_json(
                source->model->network.metadata.value("training", nlohmann::json::object())
                    .value("bop", nlohmann::json())),
            dataset, sel.split, "detector", sel.skip_images, sel.max_images, sel.min_visib);
      }
      const std::vector<render::EvalImage> images = render::load_eval_set(dataset, scenes, sel);
      if (images.empty()) throw std::runtime_error(dataset + ": no GT instance passes the selection");
      const std::set<int> obj_ids = render::evaluated_objects(images);
      const auto eval_models = render::load_eval_models(dataset, obj_ids);

      if (!source) source.emplace(make_source(a, dev, dataset, options.ransac));
      // The detector's correspondences are only as fine as its heads' grid: one head pixel by default.
      if (source->detector && !a.has("threshold"))
        options.ransac.threshold_px =
            std::max(options.noise_px,
                     source->detector->detector().head_pixel_px({images.front().width, images.front().height}));
      const auto t0 = std::chrono::steady_clock::now();
      const render::EvalInstances collected =
          render::collect_eval_instances(images, source->correspondences, [&](size_t done, size_t n) {
            const render::EvalImage& im = images[done - 1];
            const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
            std::fprintf(stderr, "\reval: scene %d image %d, %zu/%zu images, %zu instances, %.1f s",
                         im.scene_id, im.im_id, done, images.size(), n, s);
            std::fflush(stderr);
          });
      const std::vector<pose::OracleInstance>& instances = collected.instances;
      const std::vector<size_t>& instance_image = collected.image_of;
      std::fprintf(stderr, "\neval: RANSAC-PnP on %zu instances ...\n", instances.size());
      const pose::OracleReport report = pose::run_oracle_eval(instances, eval_models, options);

      std::printf("dataset %s (%s), %zu scene(s), %zu images%s, targets %s, visib_fract >= %.2f\n",
                  dataset.c_str(), sel.split.c_str(), scenes.size(), images.size(),
                  sel.skip_images > 0
                      ? (" after the first " + std::to_string(sel.skip_images) + " per scene").c_str()
                      : "",
                  sel.targets == render::EvalTargets::Bop19 ? "bop19" : "all", sel.min_visib);
      std::printf("source: %s%s\n", source->description.c_str(), held_out.c_str());
      std::printf("RANSAC: threshold %.2f px%s, %d iterations; noise %.2f px, outliers %.2f\n",
                  options.ransac.threshold_px,
                  a.has("threshold") ? ""
                  : source->detector ? " (default: one head pixel)"
                                     : " (default: max(1 px, --noise))",
                  options.ransac.iterations, options.noise_px, options.outlier_fraction);
      if (source->models)
        for (int id : obj_ids)
          if (const render::CorrespondenceModel* cm = source->models->correspondence(id))
            std::printf("obj %2d: %s\n", id, cm->describe().c_str());
      std::fputs(pose::format_oracle_table(report, source->table_header).c_str(), stdout);
      nlohmann::json detector_json;
      if (source->detector) {
        const render::DetectorEvalFigures& f = source->detector->figures();
        const pose::DetectionApReport ap = pose::detection_ap(f.gt_boxes, f.detections);
        detector_json = pose::detection_ap_json(ap);
        detector_json["gt_box"] = "bbox_visib";
        std::fputs(render::format_detector_table(ap, f.corr, detector_json).c_str(), stdout);
      }
      std::vector<pose::OracleReport> refined;
      if (refine > 0) {
        const render::RefinerModel rm = render::load_refiner_model(a.str("refiner"));
        const auto meshes = render::load_refiner_meshes(rm, "", dataset);
        render::Renderer renderer(dev);
        render::Refiner refiner(dev, renderer, rm, meshes);
        refiner.set_bias_probe(probe);
        refiner.set_rotation_refit(refit);
        render::RefineTimes rt;
        refined = render::refine_eval_poses(refiner, rm, images, instance_image, instances, report, eval_models,
                                            refine, &rt);
        size_t n = 0;
        for (const auto& r : report.instances) n += r.found && rm.index_of(r.obj_id) >= 0;
        const std::string refiner_held_out =
            train_loop::held_out_note(render::RefinerTrainConfig::from_json(
                                          rm.network.metadata.value("training", nlohmann::json::object()))
                                          .bop,
                                      dataset, sel.split, "refiner", sel.skip_images, sel.max_images,
                                      ", held out from the images it trained on", sel.min_visib);
        std::printf(
            "refiner %s%s: %zu found poses, %d iteration%s; per pose and iteration: render %.1f ms, crop "
            "%.1f ms, network %.1f ms, bias probe %.1f ms, rotation re-fit %.2f ms\n",
            a.str("refiner").c_str(), refiner_held_out.c_str(), n, refine, refine > 1 ? "s" : "",
            rt.render / std::max<size_t>(n * refine, 1), rt.crop / std::max<size_t>(n * refine, 1),
            rt.network / std::max<size_t>(n * refine, 1), rt.probe / std::max<size_t>(n * refine, 1),
            rt.refit / std::max<size_t>(n * refine, 1));
        std::fputs(render::format_refine_comparison(report, refined).c_str(), stdout);
      }
      nlohmann::json sweep = nlohmann::json::array();
      if (source->detector) {
        const render::StageTimes& t = source->detector->figures().times;
        const double n = double(images.size());
        std::printf(
            "detector, mean per image: upload %.1f ms, network %.1f ms, decode %.1f ms, PnP %.1f ms "
            "(all regions), total %.1f ms\n",
            t.upload / n, t.network / n, t.decode / n, t.pnp / n, t.total() / n);
      }
      if (a.has("ransac-sweep")) {
        std::printf("RANSAC sweep (same correspondences):\n%10s %9s %9s %12s\n", "iterations", "ADD(-S)",
                    "found", "PnP ms/run");
        for (int iters : {5, 25, 50, 100, 150, 250, 500}) {
          pose::OracleOptions o = options;
          o.ransac.iterations = iters;
          const pose::OracleReport r = pose::run_oracle_eval(instances, eval_models, o);
          std::printf("%10d %8.1f%% %9d %12.2f\n", iters, r.all.correct_percent, r.all.found, r.all.mean_ms);
          sweep.push_back({{"iterations", iters},
                           {"correct_percent", r.all.correct_percent},
                           {"found", r.all.found},
                           {"mean_ms", r.all.mean_ms}});
        }
      }
      if (!json_path.empty()) {
        nlohmann::json j = pose::oracle_report_json(report, true);
        j["dataset"] = dataset;
        j["split"] = sel.split;
        j["scenes"] = scenes;
        j["images"] = images.size();
        j["targets"] = sel.targets == render::EvalTargets::Bop19 ? "bop19" : "all";
        j["min_visib"] = sel.min_visib;
        j["source"] = source->description;
        if (a.has("ransac-sweep")) j["ransac_sweep"] = sweep;
        for (size_t k = 0; k < refined.size(); ++k)
          j["refined"].push_back(pose::oracle_report_json(refined[k], false));
        if (source->detector) {
          j["detector"] = detector_json;
          const render::StageTimes& t = source->detector->figures().times;
          const double n = double(images.size());
          j["detector_ms_per_image"] = {{"upload", t.upload / n},
                                        {"network", t.network / n},
                                        {"decode", t.decode / n},
                                        {"pnp", t.pnp / n}};
        }
        write_text(json_path, j.dump(2) + "\n");
        std::printf("wrote %s\n", json_path.c_str());
      }
      if (!csv_path.empty()) {
        pose::write_bop_results(csv_path, pose::oracle_bop_results(refined.empty() ? report : refined.back()));
        std::printf("wrote %s (BOP results)\n", csv_path.c_str());
      }
      return 0;
    });
