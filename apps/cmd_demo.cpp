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
#include "pose/metrics.h"
#include "pipeline/corr_eval.h"
#include "pipeline/detector.h"
#include "pipeline/refiner.h"
#include "pipeline/synthetic.h"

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

int run_demo(const cli::Args& a) {
  a.allow_only({"scenes", "seed", "out", "model", "objects", "device", "ransac-iters", "threshold",
                "min-correct", "refine", "refiner", "oracle", "probe", "rot-refit"},
               {"quiet"}, {"oracle"});
  const long scenes = a.integer("scenes", 5);
  if (scenes < 1 || scenes > 10000) throw cli::UsageError("--scenes expects 1..10000");
  const fs::path assets = a.has("model") ? fs::path() : demo::find_assets();
  const std::string model_path = a.has("model") ? a.str("model") : (assets / "demo.dpod").string();
  const std::string objects_dir =
      a.has("objects") ? a.str("objects") : (a.has("model") ? std::string() : (assets / "objects").string());
  const std::string out_png = a.str("out", "demo.png");

  const render::DetectorModel model = render::load_model_file(model_path);
  const uint64_t train_seed = model.network.metadata["training"].value("seed", 1ull);
  const uint64_t seed = a.has("seed") ? uint64_t(a.integer("seed", 0)) : train_seed + demo::kSeedOffset;
  if (seed == train_seed) throw cli::UsageError("--seed is the model's training seed; take another");

  vk::Device dev(a.str("device"));
  demo::SceneSource source(dev, model, objects_dir, seed);
  render::DetectorOptions opt;
  opt.ransac.iterations = int(a.integer("ransac-iters", opt.ransac.iterations));
  opt.ransac.threshold_px = a.number("threshold", demo::kRansacThresholdPx);
  if (opt.ransac.iterations < 1 || !(opt.ransac.threshold_px > 0))
    throw cli::UsageError("--ransac-iters >= 1 and --threshold > 0");
  // --oracle mask puts the true mask under the network's (u, v): those must exist off the network's mask.
  opt.sparse_heads = a.str("oracle") != "mask";
  render::Detector det(dev, model, opt);
  // Render-and-compare refinement of every detection (--refine N [--refiner MODEL]). With the bundled model
  // the bundled refiner (assets/demo-refiner.dpod) refines each detection ten times by default, and so
  // does a --refiner given (--refine 0 turns it off; --oracle measures decoding and PnP alone, so it refines
  // only when asked).
  std::string refiner_path = a.str("refiner");
  const bool bundled_refiner =
      refiner_path.empty() && !a.has("model") && fs::is_regular_file(assets / "demo-refiner.dpod");
  if (bundled_refiner) refiner_path = (assets / "demo-refiner.dpod").string();
  const int refine =
      int(a.integer("refine", !refiner_path.empty() && !a.has("oracle") ? kBundledRefineIterations : 0));
  if (refine < 0 || refine > 10) throw cli::UsageError("--refine expects 0..10 iterations");
  if (refine > 0 && refiner_path.empty()) throw cli::UsageError("--refine needs --refiner MODEL");
  std::unique_ptr<render::RefinerModel> refiner_model;
  std::unique_ptr<render::Refiner> refiner;
  if (refine > 0) {
    refiner_model = std::make_unique<render::RefinerModel>(render::load_refiner_model(refiner_path));
    refiner = std::make_unique<render::Refiner>(dev, source.renderer(), *refiner_model,
                                                render::load_refiner_meshes(*refiner_model, objects_dir));
    refiner->set_bias_probe(cli::refiner_probe(a));
    refiner->set_rotation_refit(cli::rotation_refit(a));
  }
  std::printf("dpod demo: model %s (%zu objects, input %dx%d), %ld scenes, seed %llu, device %s\n",
              model_path.c_str(), model.objects.size(), det.input_width(), det.input_height(), scenes,
              static_cast<unsigned long long>(seed), dev.info().name.c_str());
  if (refiner)
    std::printf("refiner %s, %d iteration(s) per detection, bias probe %s, rotation re-fit %s\n",
                refiner_path.c_str(), refine, refiner->uses_bias_probe() ? "on" : "off",
                refiner->uses_rotation_refit() ? "on" : "off");

  // --oracle [all|mask|uv]: ground truth for all three maps (the ceiling), or for the ID mask only / the (u,
  // v) maps only with the network's other maps, which tells which of the network's outputs limits the poses.
  const bool quiet = a.has("quiet"), oracle = a.has("oracle");
  const std::string oracle_kind = a.str("oracle").empty() ? "all" : a.str("oracle");
  if (oracle && oracle_kind != "all" && oracle_kind != "mask" && oracle_kind != "uv")
    throw cli::UsageError("--oracle takes all, mask or uv");
  if (oracle && oracle_kind == "all")
    std::printf("--oracle: ground-truth maps instead of the network (decoding and PnP only)\n");
  else if (oracle)
    std::printf("--oracle %s: the ground-truth %s with the network's %s\n", oracle_kind.c_str(),
                oracle_kind == "mask" ? "ID mask" : "(u, v) maps",
                oracle_kind == "mask" ? "(u, v) maps" : "ID mask");
  if (!quiet)
    std::printf("%-5s  %-14s  %9s  %9s  %-7s  %5s  %7s  %6s  %6s\n", "scene", "object", "ADD mm", "0.1d mm",
                "correct", "conf", "rot deg", "xy mm", "z mm");
  std::vector<Row> rows;
  render::StageTimes sum;
  double render_ms = 0, refine_ms = 0;
  std::vector<cv::Mat> panels;
  for (long s = 0; s < scenes; ++s) {
    const demo::Scene scene = source.next();
    const cv::Mat& bgr = scene.bgr;
    const Eigen::Matrix3d& K = scene.K;
    render_ms += scene.render_ms;
    // --oracle: the maps a perfect network would output (renders of the true poses), through the same
    // decoding and PnP: the ceiling the network is measured against.
    render::DetectionResult r;
    if (!oracle) {
      r = det.detect(bgr, K);
    } else {
      render::HeadMaps maps =
          render::render_gt_maps(source.renderer(), scene.camera, source.render_objects(scene), det.stride());
      render::StageTimes net_times;  // the network still runs for the maps it supplies: its time counts
      if (oracle_kind != "all") {
        const render::DetectionResult net = det.detect(bgr, K);
        if (oracle_kind == "mask") maps.u = net.maps.u, maps.v = net.maps.v;
        if (oracle_kind == "uv") maps.cls = net.maps.cls;
        net_times = net.times;
      }
      r = det.detect_from_maps(std::move(maps), K, bgr.size());
      r.times.upload = net_times.upload, r.times.network = net_times.network;
    }
    if (refiner) refine_ms += render::refine_detections(*refiner, *refiner_model, bgr, K, r, refine);
    sum.upload += r.times.upload, sum.network += r.times.network, sum.decode += r.times.decode;
    sum.pnp += r.times.pnp;
    std::vector<pose::GtPose> gts;
    for (const auto& inst : scene.instances) {
      const render::ModelObject& o = model.objects[size_t(inst.object)];
      gts.push_back({o.obj_id, inst.R, inst.t});
      Row row{int(s), o.obj_id, o.name};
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
      if (!quiet) {
        char add[32] = "missed", errors[64] = "";
        if (row.add >= 0) {
          std::snprintf(add, sizeof add, "%.1f", row.add);
          std::snprintf(errors, sizeof errors, "  %7.1f  %6.1f  %6.1f", row.rot_deg, row.xy_mm, row.z_mm);
        }
        std::printf("%-5d  %-14s  %9s  %9.1f  %-7s  %5.2f%s\n", row.scene, row.name.c_str(), add,
                    row.threshold, row.correct ? "yes" : "no", row.confidence, errors);
      }
      rows.push_back(row);
    }
    if (panels.size() < 4) {  // the overlay at 3x, so that boxes and labels are legible
      cv::Mat big;
      cv::resize(bgr, big, cv::Size(), 3, 3, cv::INTER_LINEAR);
      panels.push_back(render::detection_overlay(big, r, model, render::scale_intrinsics(K, 3, 3), &gts));
    }
  }

  const long correct = std::count_if(rows.begin(), rows.end(), [](const Row& r) { return r.correct; });
  const long missed = std::count_if(rows.begin(), rows.end(), [](const Row& r) { return r.add < 0; });
  std::printf("\nper object:\n%-14s  %9s  %9s  %9s\n", "object", "instances", "correct", "%");
  for (const auto& o : model.objects) {
    long n = 0, c = 0;
    for (const auto& r : rows)
      if (r.obj_id == o.obj_id) n++, c += r.correct;
    if (n) std::printf("%-14s  %9ld  %9ld  %8.1f%%\n", o.name.c_str(), n, c, 100.0 * c / n);
  }
  const double k = 1.0 / double(scenes);
  const double total = (sum.total() + refine_ms) * k;
  std::printf(
      "\nms per scene: render %.1f  upload %.1f  network %.1f  decode %.1f  pnp %.1f  refine %.1f (%d it.)"
      "  (detect %.1f ms = %.1f FPS)\n",
      render_ms * k, sum.upload * k, sum.network * k, sum.decode * k, sum.pnp * k, refine_ms * k, refine,
      total, 1000.0 / std::max(1e-9, total));
  std::printf("correct at 10%% of the diameter: %ld of %zu objects (%.1f%%), %ld not detected\n", correct,
              rows.size(), rows.empty() ? 0.0 : 100.0 * double(correct) / double(rows.size()), missed);
  const double pct = rows.empty() ? 0.0 : 100.0 * double(correct) / double(rows.size());
  if (a.has("min-correct") && pct < a.number("min-correct", 0)) {
    std::fprintf(stderr, "dpod demo: %.1f%% correct is below --min-correct %.1f\n", pct,
                 a.number("min-correct", 0));
    return 1;
  }
  if (!out_png.empty()) {
    cv::Mat all;
    cv::vconcat(panels, all);
    if (!cv::imwrite(out_png, all)) throw std::runtime_error("cannot write " + out_png);
    std::printf("wrote %s (first %zu scenes: detections blue, ground truth green; ID mask, u, v)\n",
                out_png.c_str(), panels.size());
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
