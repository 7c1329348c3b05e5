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

// The command's options, checked before anything is loaded (in the order the usage errors are raised).
struct EvalSettings {
  std::string dataset;
  std::optional<int> scene;  // --scene: that one; else every scene of the split
  render::EvalSelection sel;
  pose::OracleOptions options;   // noise, outliers, RANSAC
  bool threshold_given = false;  // --threshold: else the defaults below
  // The correspondence source: --model MODEL (the detector) or --oracle (GT renders).
  std::string model_path;  // empty: --oracle
  std::string zoom_path;   // --zoom MODEL: the zoom stage (pipeline/zoom.h) after the detector
  bool zoom_on_gt_boxes = false;  // --zoom-boxes gt: crops around the GT boxes (the zoom network alone)
  std::string points;      // --oracle: decoded or exact
  render::CorrespondenceOptions correspondence;
  // --refine N --refiner MODEL: the found poses refined, 0..N iterations compared.
  int refine = 0;
  std::string refiner_path;
  bool probe = true, refit = true;
  bool ransac_sweep = false;
  std::string json_path, csv_path;
};

const std::vector<std::string> kOptions = {
    "dataset", "model",  "scene",      "noise",  "outliers", "ransac-iters", "threshold",   "min-visib",
    "targets", "points", "projection", "centre", "layer",    "images",       "skip-images", "seed",
    "json",    "csv",    "device",     "refine", "refiner",  "probe",        "rot-refit",   "split",
    "zoom", "zoom-boxes"};
const std::vector<std::string> kFlags = {"oracle", "ransac-sweep"};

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

// --model or --oracle, --points and the correspondence model's options.
void parse_source_options(const cli::Args& a, EvalSettings& s) {
  if (a.has("model") == a.has("oracle"))
    throw cli::UsageError(
        "give either --model MODEL (the trained detector) or --oracle (ground-truth correspondences)");
  if (a.has("model") && a.str("model").empty()) throw cli::UsageError("--model expects a model file");
  s.model_path = a.str("model");
  s.zoom_path = a.str("zoom");
  if (a.has("zoom") && (s.zoom_path.empty() || !a.has("model")))
    throw cli::UsageError("--zoom expects a zoom model (dpod train --fill), after --model MODEL");
  const std::string boxes = a.str("zoom-boxes", "detector");
  if (boxes != "detector" && boxes != "gt") throw cli::UsageError("--zoom-boxes expects detector or gt");
  if (a.has("zoom-boxes") && !a.has("zoom")) throw cli::UsageError("--zoom-boxes needs --zoom MODEL");
  s.zoom_on_gt_boxes = boxes == "gt";
  s.points = a.str("points", "decoded");
  if (s.points != "decoded" && s.points != "exact")
    throw cli::UsageError("--points expects decoded or exact, got '" + s.points + "'");
  s.correspondence = correspondence_options(a);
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

// --split, --targets, --min-visib, --images, --skip-images.
render::EvalSelection selection(const cli::Args& a) {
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
  return sel;
}

EvalSettings parse_settings(const cli::Args& a) {
  a.allow_only(kOptions, kFlags);
  EvalSettings s;
  s.refine = int(a.integer("refine", 0));
  if (s.refine < 0 || s.refine > 10) throw cli::UsageError("--refine expects 0..10 iterations");
  s.refiner_path = a.str("refiner");
  if (s.refine > 0 && s.refiner_path.empty()) throw cli::UsageError("--refine needs --refiner MODEL");
  s.probe = cli::refiner_probe(a);  // a bad value fails now, not after the evaluation
  s.refit = cli::rotation_refit(a);
  s.dataset = a.required("dataset");
  s.options = eval_options(a);
  s.threshold_given = a.has("threshold");
  s.sel = selection(a);
  s.json_path = a.str("json"), s.csv_path = a.str("csv");
  if (a.has("json") && s.json_path.empty()) throw cli::UsageError("--json expects a file name");
  if (a.has("csv") && s.csv_path.empty()) throw cli::UsageError("--csv expects a file name");
  parse_source_options(a, s);
  if (a.has("scene")) s.scene = int(a.integer("scene", 0));
  s.ransac_sweep = a.has("ransac-sweep");
  return s;
}

struct Source {
  std::string description;   // for the output
  std::string table_header;  // names the correspondences above the ADD table
  std::unique_ptr<render::Renderer> renderer;
  std::unique_ptr<render::ModelCache> models;  // --oracle: the correspondence models
  render::CorrespondenceSource correspondences;
  // --model only: the detector, its figures and stage times.
  std::unique_ptr<render::DetectorModel> model, zoom_model;
  std::unique_ptr<render::DetectorEvalSource> detector;
};

// The detector as a source (pipeline/detector_eval.h); the RANSAC threshold in head pixels unless given.
Source detector_source(const EvalSettings& s, vk::Device& dev) {
  Source src;
  src.model = std::make_unique<render::DetectorModel>(render::load_model_file(s.model_path));
  render::DetectorOptions opt;
  opt.ransac = s.options.ransac;
  if (!s.threshold_given) opt.threshold_head_px = 1;  // as eval's own PnP below
  src.detector = std::make_unique<render::DetectorEvalSource>(dev, *src.model, s.dataset + "/models", opt);
  const render::Detector& det = src.detector->detector();
  src.description = "detector " + s.model_path + " (input " + std::to_string(det.input_width()) + "x" +
                    std::to_string(det.input_height()) + ")";
  if (!s.zoom_path.empty()) {
    src.zoom_model = std::make_unique<render::DetectorModel>(render::load_model_file(s.zoom_path));
    try {
      src.detector->set_zoom(std::make_unique<render::ZoomStage>(dev, *src.zoom_model, opt));
    } catch (const std::runtime_error& e) {
      throw std::runtime_error(s.zoom_path + ": " + e.what());
    }
    src.detector->set_zoom_on_gt_boxes(s.zoom_on_gt_boxes);
    const render::Detector& z = src.detector->zoom()->detector();
    char ctx[32];
    std::snprintf(ctx, sizeof ctx, "%.2f", src.detector->zoom()->context());
    src.description += " + zoom " + s.zoom_path + " (crops " + std::to_string(z.input_width()) + "x" +
                       std::to_string(z.input_height()) + ", box side x " + ctx + ")" +
                       (s.zoom_on_gt_boxes ? " on the GT boxes (bbox_visib), not the detector's" : "");
  }
  src.table_header = "detector correspondences (most confident region per object and image)";
  src.correspondences = src.detector->source();
  return src;
}

Source make_source(const EvalSettings& s, vk::Device& dev) {
  if (!s.model_path.empty()) return detector_source(s, dev);
  Source src;
  src.description = "oracle (GT renders, " + s.points + " points)";
  src.table_header = "oracle correspondences";
  src.renderer = std::make_unique<render::Renderer>(dev);
  src.models = std::make_unique<render::ModelCache>(*src.renderer, s.dataset + "/models", s.correspondence);
  src.correspondences = render::oracle_source(
      *src.renderer, *src.models,
      s.points == "exact" ? render::OraclePoints::Exact : render::OraclePoints::Decoded);
  return src;
}

// The detector before the images: one trained on this dataset's first N images (dpod train --dataset
// --images N) is evaluated on the others unless --images / --skip-images say otherwise, as in eval-corr.
// Returns the held-out note for the source line.
std::string detector_held_out(const cli::Args& a, const Source& source, EvalSettings& s) {
  return train_loop::held_out_split(
      a,
      render::BopTrainingSource::from_json(
          source.model->network.metadata.value("training", nlohmann::json::object())
              .value("bop", nlohmann::json())),
      s.dataset, s.sel.split, "detector", s.sel.skip_images, s.sel.max_images, s.sel.min_visib);
}

// Every image's evaluated instances with their correspondences, with a progress line on stderr.
render::EvalInstances collect_instances(const std::vector<render::EvalImage>& images, const Source& source) {
  const auto t0 = std::chrono::steady_clock::now();
  return render::collect_eval_instances(images, source.correspondences, [&](size_t done, size_t n) {
    const render::EvalImage& im = images[done - 1];
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::fprintf(stderr, "\reval: scene %d image %d, %zu/%zu images, %zu instances, %.1f s", im.scene_id,
                 im.im_id, done, images.size(), n, s);
    std::fflush(stderr);
  });
}

const char* targets_name(const render::EvalSelection& sel) {
  return sel.targets == render::EvalTargets::Bop19 ? "bop19" : "all";
}

// The dataset, source and RANSAC lines, and with --oracle the correspondence model of each object.
void print_header(const EvalSettings& s, size_t scenes, size_t images, const Source& source,
                  const std::string& held_out, const std::set<int>& obj_ids) {
  std::printf("dataset %s (%s), %zu scene(s), %zu images%s, targets %s, visib_fract >= %.2f\n",
              s.dataset.c_str(), s.sel.split.c_str(), scenes, images,
              s.sel.skip_images > 0
                  ? (" after the first " + std::to_string(s.sel.skip_images) + " per scene").c_str()
                  : "",
              targets_name(s.sel), s.sel.min_visib);
  std::printf("source: %s%s\n", source.description.c_str(), held_out.c_str());
  std::printf("RANSAC: threshold %.2f px%s, %d iterations; noise %.2f px, outliers %.2f\n",
              s.options.ransac.threshold_px,
              s.threshold_given ? ""
              : source.detector ? " (default: one head pixel)"
                                : " (default: max(1 px, --noise))",
              s.options.ransac.iterations, s.options.noise_px, s.options.outlier_fraction);
  if (source.models)
    for (int id : obj_ids)
      if (const render::CorrespondenceModel* cm = source.models->correspondence(id))
        std::printf("obj %2d: %s\n", id, cm->describe().c_str());
}

// --model: detection AP and the correspondences' 3D error; returns them as JSON.
nlohmann::json print_detector_table(const render::DetectorEvalSource& detector) {
  const render::DetectorEvalFigures& f = detector.figures();
  const pose::DetectionApReport ap = pose::detection_ap(f.gt_boxes, f.detections);
  nlohmann::json j = pose::detection_ap_json(ap);
  j["gt_box"] = "bbox_visib";
  std::fputs(render::format_detector_table(ap, f.corr, j).c_str(), stdout);
  return j;
}

// What the pose evaluation gives (the report), with the correspondences it scored and their images.
struct Evaluation {
  const std::vector<render::EvalImage>& images;
  const render::EvalInstances& collected;
  const std::map<int, pose::ObjectModel>& models;
  const pose::OracleReport& report;
};

// --refine N: the found poses refined by the refiner, 0..N iterations compared; returns the reports after
// each iteration.
std::vector<pose::OracleReport> refine_and_compare(const EvalSettings& s, vk::Device& dev,
                                                   const Evaluation& e) {
  const render::RefinerModel rm = render::load_refiner_model(s.refiner_path);
  const auto meshes = render::load_refiner_meshes(rm, "", s.dataset);
  render::Renderer renderer(dev);
  render::Refiner refiner(dev, renderer, rm, meshes);
  refiner.set_bias_probe(s.probe);
  refiner.set_rotation_refit(s.refit);
  render::RefineTimes rt;
  const std::vector<pose::OracleReport> refined = render::refine_eval_poses(
      refiner, rm, e.images, e.collected.image_of, e.collected.instances, e.report, e.models, s.refine, &rt);
  size_t n = 0;
  for (const auto& r : e.report.instances) n += r.found && rm.index_of(r.obj_id) >= 0;
  const std::string held_out = train_loop::held_out_note(
      render::RefinerTrainConfig::from_json(rm.network.metadata.value("training", nlohmann::json::object()))
          .bop,
      s.dataset, s.sel.split, "refiner", s.sel.skip_images, s.sel.max_images,
      ", held out from the images it trained on", s.sel.min_visib);
  const size_t per = std::max<size_t>(n * s.refine, 1);
  std::printf(
      "refiner %s%s: %zu found poses, %d iteration%s; per pose and iteration: render %.1f ms, crop "
      "%.1f ms, network %.1f ms, bias probe %.1f ms, rotation re-fit %.2f ms\n",
      s.refiner_path.c_str(), held_out.c_str(), n, s.refine, s.refine > 1 ? "s" : "", rt.render / per,
      rt.crop / per, rt.network / per, rt.probe / per, rt.refit / per);
  std::fputs(render::format_refine_comparison(e.report, refined).c_str(), stdout);
  return refined;
}

// The detector's mean stage times per image, in ms.
nlohmann::json detector_ms_per_image(const render::DetectorEvalSource& detector, size_t images) {
  const render::StageTimes& t = detector.figures().times;
  const double n = double(images);
  return {{"upload", t.upload / n}, {"network", t.network / n}, {"decode", t.decode / n}, {"pnp", t.pnp / n}};
}

void print_detector_times(const render::DetectorEvalSource& detector, size_t images) {
  const render::StageTimes& t = detector.figures().times;
  const double n = double(images);
  std::printf(
      "detector, mean per image: upload %.1f ms, network %.1f ms, decode %.1f ms, PnP %.1f ms "
      "(all regions), total %.1f ms\n",
      t.upload / n, t.network / n, t.decode / n, t.pnp / n, t.total() / n);
}

// --ransac-sweep: ADD(-S) and PnP time on the same correspondences for 5 .. 500 RANSAC iterations.
nlohmann::json ransac_sweep(const pose::OracleOptions& options, const Evaluation& e) {
  nlohmann::json sweep = nlohmann::json::array();
  std::printf("RANSAC sweep (same correspondences):\n%10s %9s %9s %12s\n", "iterations", "ADD(-S)", "found",
              "PnP ms/run");
  for (int iters : {5, 25, 50, 100, 150, 250, 500}) {
    pose::OracleOptions o = options;
    o.ransac.iterations = iters;
    const pose::OracleReport r = pose::run_oracle_eval(e.collected.instances, e.models, o);
    std::printf("%10d %8.1f%% %9d %12.2f\n", iters, r.all.correct_percent, r.all.found, r.all.mean_ms);
    sweep.push_back({{"iterations", iters},
                     {"correct_percent", r.all.correct_percent},
                     {"found", r.all.found},
                     {"mean_ms", r.all.mean_ms}});
  }
  return sweep;
}

void write_text(const std::string& path, const std::string& text) {
  std::ofstream f(path);
  if (!(f << text) || !f.flush()) throw std::runtime_error("cannot write " + path);
}

// What --json writes beside the report: the other figures printed.
struct Figures {
  std::vector<pose::OracleReport> refined;  // --refine: after each iteration
  nlohmann::json detector;                  // --model: detection AP and correspondence error
  nlohmann::json sweep;                     // --ransac-sweep
};

void write_json(const EvalSettings& s, const std::vector<int>& scenes, const Source& source,
                const Evaluation& e, const Figures& f) {
  nlohmann::json j = pose::oracle_report_json(e.report, true);
  j["dataset"] = s.dataset;
  j["split"] = s.sel.split;
  j["scenes"] = scenes;
  j["images"] = e.images.size();
  j["targets"] = targets_name(s.sel);
  j["min_visib"] = s.sel.min_visib;
  j["source"] = source.description;
  if (s.ransac_sweep) j["ransac_sweep"] = f.sweep;
  for (const pose::OracleReport& r : f.refined) j["refined"].push_back(pose::oracle_report_json(r, false));
  if (source.detector) {
    j["detector"] = f.detector;
    j["detector_ms_per_image"] = detector_ms_per_image(*source.detector, e.images.size());
  }
  write_text(s.json_path, j.dump(2) + "\n");
  std::printf("wrote %s\n", s.json_path.c_str());
}

// The tables and files of an evaluation, in the order printed.
void report(const EvalSettings& s, vk::Device& dev, const std::vector<int>& scenes, const Source& source,
            const Evaluation& e) {
  std::fputs(pose::format_oracle_table(e.report, source.table_header).c_str(), stdout);
  Figures f;
  if (source.detector) f.detector = print_detector_table(*source.detector);
  if (s.refine > 0) f.refined = refine_and_compare(s, dev, e);
  if (source.detector) print_detector_times(*source.detector, e.images.size());
  if (s.ransac_sweep) f.sweep = ransac_sweep(s.options, e);
  if (!s.json_path.empty()) write_json(s, scenes, source, e, f);
  if (!s.csv_path.empty()) {
    pose::write_bop_results(s.csv_path,
                            pose::oracle_bop_results(f.refined.empty() ? e.report : f.refined.back()));
    std::printf("wrote %s (BOP results)\n", s.csv_path.c_str());
  }
}

int run_eval(const cli::Args& a) {
  EvalSettings s = parse_settings(a);
  const std::vector<int> scenes =
      s.scene ? std::vector<int>{*s.scene} : render::dataset_scenes(s.dataset, s.sel.split);
  vk::Device dev(a.str("device"));
  std::optional<Source> source;
  std::string held_out;
  if (!s.model_path.empty()) {
    source.emplace(make_source(s, dev));
    held_out = detector_held_out(a, *source, s);
  }
  const std::vector<render::EvalImage> images = render::load_eval_set(s.dataset, scenes, s.sel);
  if (images.empty()) throw std::runtime_error(s.dataset + ": no GT instance passes the selection");
  const std::set<int> obj_ids = render::evaluated_objects(images);
  const auto eval_models = render::load_eval_models(s.dataset, obj_ids);
  if (!source) source.emplace(make_source(s, dev));
  // The detector's correspondences are only as fine as its heads' grid: one head pixel by default.
  if (source->detector && !s.threshold_given)
    s.options.ransac.threshold_px =
        std::max(s.options.noise_px,
                 source->detector->detector().head_pixel_px({images.front().width, images.front().height}));
  const render::EvalInstances collected = collect_instances(images, *source);
  std::fprintf(stderr, "\neval: RANSAC-PnP on %zu instances ...\n", collected.instances.size());
  const pose::OracleReport result = pose::run_oracle_eval(collected.instances, eval_models, s.options);
  print_header(s, scenes.size(), images.size(), *source, held_out, obj_ids);
  report(s, dev, scenes, *source, Evaluation{images, collected, eval_models, result});
  return 0;
}

}  // namespace

DPOD_COMMAND(
    "eval",
    "--dataset DIR [--split test] --oracle|--model MODEL [--zoom ZOOM_MODEL [--zoom-boxes detector|gt]] [--ransac-sweep] [--scene N] "
    "[--noise PX] [--outliers FRAC] "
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
    "--refine N refines the found poses with a trained refiner and compares 0..N iterations; --zoom "
    "re-detects each detection in a crop around it with a zoom model (dpod train --fill), --zoom-boxes gt "
    "around each GT box instead (the zoom network alone)",
    run_eval);
