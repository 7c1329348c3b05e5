// dpod demo, the main job: the bundled model (assets/demo.dpod, trained with `dpod train` on the bundled,
// procedurally built objects in assets/objects; assets/README.md has the command) finds those objects in
// rendered, cluttered scenes whose poses are known, and the table says how close each pose is: ADD (mm),
// correct at 10% of the diameter, confidence, and the time of every stage. demo.png shows the first scenes
// (detections blue, ground truth green, then the ID mask and the u, v maps).
//
// The scenes: apps/demo_scenes.h.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "cli.h"
#include "demo_scenes.h"
#include "pipeline/corr_eval.h"
#include "pipeline/detector.h"
#include "pipeline/refiner.h"
#include "pipeline/synthetic.h"
#include "pose/metrics.h"

using namespace dpod;
namespace fs = std::filesystem;

namespace {

struct Row {
  int scene = 0, obj_id = 0;
  std::string name;
  double add = -1, threshold = 0, confidence = 0;  // add < 0: not detected
  double rot_deg = 0, xy_mm = 0, z_mm = 0;  // rotation error; translation error across and along the view
  bool correct = false;
};

// Iterations of the bundled refiner by default, with the bias probe and the rotation re-fit (% correct over
// --scenes 20 / 100 scenes of seed 7000004 / of seed 7000005): 4: 90.0 / 79.0 / 81.3; 6: 90.0 / 82.0 / 85.0;
// 8: 90.0 / 85.7 / 87.7; 10: 91.7 / 86.3 / 88.7 (10 is the most --refine takes). Without the re-fit
// (--rot-refit off) 8: 86.7 / 79.7 / 80.0 and 10: 85.0 / 79.7 / 80.7; without the probe either the refiner
// walks away from the truth after 3 or 4 (3: 86.7 / 71.0 / 75.7; 8: 66.7 / 69.0 / 66.7).
constexpr int kBundledRefineIterations = 10;

// The command's options, checked; the model and refiner paths resolved (the bundled ones by default).
struct DemoSettings {
  long scenes = 5;
  uint64_t seed = 0;
  std::string model_path, objects_dir, out_png, refiner_path;
  int refine = 0;
  render::DetectorOptions detector;
  bool probe = true, rot_refit = true, quiet = false;
  std::string oracle;  // "", or all, mask, uv
  bool min_correct_given = false;
  double min_correct = 0;
};

DemoSettings parse_settings(const cli::Args& a, render::DetectorModel& model) {
  a.allow_only({"scenes", "seed", "out", "model", "objects", "device", "ransac-iters", "threshold",
                "min-correct", "refine", "refiner", "oracle", "probe", "rot-refit"},
               {"quiet"}, {"oracle"});
  DemoSettings s;
  s.scenes = a.integer("scenes", 5);
  if (s.scenes < 1 || s.scenes > 10000) throw cli::UsageError("--scenes expects 1..10000");
  const fs::path assets = a.has("model") ? fs::path() : demo::find_assets();
  s.model_path = a.has("model") ? a.str("model") : (assets / "demo.dpod").string();
  s.objects_dir =
      a.has("objects") ? a.str("objects") : (a.has("model") ? std::string() : (assets / "objects").string());
  s.out_png = a.str("out", "demo.png");
  model = render::load_model_file(s.model_path);
  const uint64_t train_seed = model.network.metadata["training"].value("seed", 1ull);
  s.seed = a.has("seed") ? uint64_t(a.integer("seed", 0)) : train_seed + demo::kSeedOffset;
  if (s.seed == train_seed) throw cli::UsageError("--seed is the model's training seed; take another");
  render::DetectorOptions& opt = s.detector;
  opt.ransac.iterations = int(a.integer("ransac-iters", opt.ransac.iterations));
  opt.ransac.threshold_px = a.number("threshold", demo::kRansacThresholdPx);
  if (opt.ransac.iterations < 1 || !(opt.ransac.threshold_px > 0))
    throw cli::UsageError("--ransac-iters >= 1 and --threshold > 0");
  // --oracle [all|mask|uv]: ground truth for all three maps (the ceiling), or for the ID mask only / the (u,
  // v) maps only with the network's other maps, which tells which of the network's outputs limits the poses.
  if (a.has("oracle")) s.oracle = a.str("oracle").empty() ? "all" : a.str("oracle");
  if (!s.oracle.empty() && s.oracle != "all" && s.oracle != "mask" && s.oracle != "uv")
    throw cli::UsageError("--oracle takes all, mask or uv");
  // --oracle mask puts the true mask under the network's (u, v): those must exist off the network's mask.
  opt.sparse_heads = s.oracle != "mask";
  // Render-and-compare refinement of every detection (--refine N [--refiner MODEL]). With the bundled model
  // the bundled refiner (assets/demo-refiner.dpod) refines each detection ten times by default, and so
  // does a --refiner given (--refine 0 turns it off; --oracle measures decoding and PnP alone, so it refines
  // only when asked).
  s.refiner_path = a.str("refiner");
  if (s.refiner_path.empty() && !a.has("model") && fs::is_regular_file(assets / "demo-refiner.dpod"))
    s.refiner_path = (assets / "demo-refiner.dpod").string();
  s.refine =
      int(a.integer("refine", !s.refiner_path.empty() && s.oracle.empty() ? kBundledRefineIterations : 0));
  if (s.refine < 0 || s.refine > 10) throw cli::UsageError("--refine expects 0..10 iterations");
  if (s.refine > 0 && s.refiner_path.empty()) throw cli::UsageError("--refine needs --refiner MODEL");
  s.probe = cli::refiner_probe(a), s.rot_refit = cli::rotation_refit(a);
  s.quiet = a.has("quiet");
  s.min_correct_given = a.has("min-correct");
  s.min_correct = a.number("min-correct", 0);
  return s;
}

// The network's maps, or with --oracle the maps a perfect network would output (renders of the true poses)
// in their place, through the same decoding and PnP: the ceiling the network is measured against.
render::DetectionResult detect_scene(const DemoSettings& s, demo::SceneSource& source, render::Detector& det,
                                     const demo::Scene& scene) {
  if (s.oracle.empty()) return det.detect(scene.bgr, scene.K);
  render::HeadMaps maps =
      render::render_gt_maps(source.renderer(), scene.camera, source.render_objects(scene), det.stride());
  render::StageTimes net_times;  // the network still runs for the maps it supplies: its time counts
  if (s.oracle != "all") {
    const render::DetectionResult net = det.detect(scene.bgr, scene.K);
    if (s.oracle == "mask") maps.u = net.maps.u, maps.v = net.maps.v;
    if (s.oracle == "uv") maps.cls = net.maps.cls;
    net_times = net.times;
  }
  render::DetectionResult r = det.detect_from_maps(std::move(maps), scene.K, scene.bgr.size());
  r.times.upload = net_times.upload, r.times.network = net_times.network;
  return r;
}

// One table row per true instance of the scene: the error of the object's most confident detection.
std::vector<Row> score_scene(const DemoSettings& s, long index, const demo::Scene& scene,
                             const render::DetectionResult& r, const render::DetectorModel& model,
                             demo::SceneSource& source) {
  std::vector<Row> rows;
  for (const auto& inst : scene.instances) {
    const render::ModelObject& o = model.objects[size_t(inst.object)];
    Row row{int(index), o.obj_id, o.name};
    row.threshold = 0.1 * o.diameter;
    if (const render::DetectedInstance* d = r.best(o.obj_id)) {
      const auto& pts = source.object_model(inst.object).mesh.positions;
      row.add = o.symmetric ? pose::adds_error(d->pose.R, d->pose.t, inst.R, inst.t, pts)
                            : pose::add_error(d->pose.R, d->pose.t, inst.R, inst.t, pts);
      row.correct = pose::correct_at(row.add, o.diameter);
      row.confidence = d->pose.confidence;
      row.rot_deg = pose::rotation_error_deg(d->pose.R, inst.R);
      const Eigen::Vector3d dt = d->pose.t - inst.t;
      row.xy_mm = dt.head<2>().norm(), row.z_mm = dt.z();
    }
    if (!s.quiet) {
      char add[32] = "missed", errors[64] = "";
      if (row.add >= 0) {
        std::snprintf(add, sizeof add, "%.1f", row.add);
        std::snprintf(errors, sizeof errors, "  %7.1f  %6.1f  %6.1f", row.rot_deg, row.xy_mm, row.z_mm);
      }
      std::printf("%-5d  %-14s  %9s  %9.1f  %-7s  %5.2f%s\n", row.scene, row.name.c_str(), add, row.threshold,
                  row.correct ? "yes" : "no", row.confidence, errors);
    }
    rows.push_back(row);
  }
  return rows;
}

void print_header(const DemoSettings& s, const render::DetectorModel& model, const render::Detector& det,
                  const vk::Device& dev, const render::Refiner* refiner) {
  std::printf("dpod demo: model %s (%zu objects, input %dx%d), %ld scenes, seed %llu, device %s\n",
              s.model_path.c_str(), model.objects.size(), det.input_width(), det.input_height(), s.scenes,
              static_cast<unsigned long long>(s.seed), dev.info().name.c_str());
  if (refiner)
    std::printf("refiner %s, %d iteration(s) per detection, bias probe %s, rotation re-fit %s\n",
                s.refiner_path.c_str(), s.refine, refiner->uses_bias_probe() ? "on" : "off",
                refiner->uses_rotation_refit() ? "on" : "off");
  if (s.oracle == "all")
    std::printf("--oracle: ground-truth maps instead of the network (decoding and PnP only)\n");
  else if (!s.oracle.empty())
    std::printf("--oracle %s: the ground-truth %s with the network's %s\n", s.oracle.c_str(),
                s.oracle == "mask" ? "ID mask" : "(u, v) maps",
                s.oracle == "mask" ? "(u, v) maps" : "ID mask");
  if (!s.quiet)
    std::printf("%-5s  %-14s  %9s  %9s  %-7s  %5s  %7s  %6s  %6s\n", "scene", "object", "ADD mm", "0.1d mm",
                "correct", "conf", "rot deg", "xy mm", "z mm");
}

// The per-object table, the stage times and the overall figure; the share correct in %.
double print_summary(const DemoSettings& s, const std::vector<Row>& rows, const render::DetectorModel& model,
                     const render::StageTimes& sum, double render_ms, double refine_ms) {
  const long correct = std::count_if(rows.begin(), rows.end(), [](const Row& r) { return r.correct; });
  const long missed = std::count_if(rows.begin(), rows.end(), [](const Row& r) { return r.add < 0; });
  std::printf("\nper object:\n%-14s  %9s  %9s  %9s\n", "object", "instances", "correct", "%");
  for (const auto& o : model.objects) {
    long n = 0, c = 0;
    for (const auto& r : rows)
      if (r.obj_id == o.obj_id) n++, c += r.correct;
    if (n) std::printf("%-14s  %9ld  %9ld  %8.1f%%\n", o.name.c_str(), n, c, 100.0 * c / n);
  }
  const double k = 1.0 / double(s.scenes);
  const double total = (sum.total() + refine_ms) * k;
  std::printf(
      "\nms per scene: render %.1f  upload %.1f  network %.1f  decode %.1f  pnp %.1f  refine %.1f (%d it.)"
      "  (detect %.1f ms = %.1f FPS)\n",
      render_ms * k, sum.upload * k, sum.network * k, sum.decode * k, sum.pnp * k, refine_ms * k, s.refine,
      total, 1000.0 / std::max(1e-9, total));
  const double pct = rows.empty() ? 0.0 : 100.0 * double(correct) / double(rows.size());
  std::printf("correct at 10%% of the diameter: %ld of %zu objects (%.1f%%), %ld not detected\n", correct,
              rows.size(), pct, missed);
  return pct;
}

int run_demo(const cli::Args& a) {
  render::DetectorModel model;
  const DemoSettings s = parse_settings(a, model);
  vk::Device dev(a.str("device"));
  demo::SceneSource source(dev, model, s.objects_dir, s.seed);
  render::Detector det(dev, model, s.detector);
  std::unique_ptr<render::RefinerModel> refiner_model;
  std::unique_ptr<render::Refiner> refiner;
  if (s.refine > 0) {  // on the scenes' renderer
    refiner_model = std::make_unique<render::RefinerModel>(render::load_refiner_model(s.refiner_path));
    refiner = std::make_unique<render::Refiner>(dev, source.renderer(), *refiner_model,
                                                render::load_refiner_meshes(*refiner_model, s.objects_dir));
    refiner->set_bias_probe(s.probe);
    refiner->set_rotation_refit(s.rot_refit);
  }
  print_header(s, model, det, dev, refiner.get());
  std::vector<Row> rows;
  render::StageTimes sum;
  double render_ms = 0, refine_ms = 0;
  std::vector<cv::Mat> panels;
  for (long i = 0; i < s.scenes; ++i) {
    const demo::Scene scene = source.next();
    render_ms += scene.render_ms;
    render::DetectionResult r = detect_scene(s, source, det, scene);
    if (refiner)
      refine_ms += render::refine_detections(*refiner, *refiner_model, scene.bgr, scene.K, r, s.refine);
    sum.upload += r.times.upload, sum.network += r.times.network, sum.decode += r.times.decode;
    sum.pnp += r.times.pnp;
    const std::vector<Row> scored = score_scene(s, i, scene, r, model, source);
    rows.insert(rows.end(), scored.begin(), scored.end());
    if (panels.size() < 4) {  // the overlay at 3x, so that boxes and labels are legible
      std::vector<pose::GtPose> gts;
      for (const auto& inst : scene.instances)
        gts.push_back({model.objects[size_t(inst.object)].obj_id, inst.R, inst.t});
      cv::Mat big;
      cv::resize(scene.bgr, big, cv::Size(), 3, 3, cv::INTER_LINEAR);
      panels.push_back(
          render::detection_overlay(big, r, model, render::scale_intrinsics(scene.K, 3, 3), &gts));
    }
  }
  const double pct = print_summary(s, rows, model, sum, render_ms, refine_ms);
  if (s.min_correct_given && pct < s.min_correct) {
    std::fprintf(stderr, "dpod demo: %.1f%% correct is below --min-correct %.1f\n", pct, s.min_correct);
    return 1;
  }
  if (!s.out_png.empty()) {
    cv::Mat all;
    cv::vconcat(panels, all);
    if (!cv::imwrite(s.out_png, all)) throw std::runtime_error("cannot write " + s.out_png);
    std::printf("wrote %s (first %zu scenes: detections blue, ground truth green; ID mask, u, v)\n",
                s.out_png.c_str(), panels.size());
  }
  return 0;
}

}  // namespace

DPOD_COMMAND("demo",
             "[--scenes N] [--seed S] [--out demo.png] [--model MODEL --objects DIR] [--min-correct PCT] "
             "[--refine N [--refiner MODEL] [--probe on|off] [--rot-refit on|off]] [--oracle [all|mask|uv]] "
             "[--device D]",
             "Detect the bundled objects in rendered scenes with the bundled model; table of ADD and timings",
             run_demo);
