// dpod bench: the detector's runtime table, as the DPOD paper's: ms per stage (render of the scene, upload,
// network, decode, PnP) and frames per second per object, on the chosen device, over the demo's scenes (the
// bundled model and objects, apps/demo_scenes.h) or another model's. The network stage is quoted against
// the same network run on the CPU with Eigen in the same run (ratio = Eigen ms / device ms), since these
// machines are shared and absolute times drift.
#include <Eigen/Core>
#include <algorithm>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>

#include "bench_util.h"
#include "cli.h"
#include "demo_scenes.h"
#include "pipeline/detector.h"
#include "runtime/cpu_baseline.h"

using namespace dpod;

namespace {

struct Series {
  std::vector<double> v;
  void add(double x) { v.push_back(x); }
  double median() const {
    if (v.empty()) return 0;
    std::vector<double> s = v;
    std::sort(s.begin(), s.end());
    return s[s.size() / 2];
  }
  double mean() const {
    double m = 0;
    for (double x : v) m += x;
    return v.empty() ? 0 : m / double(v.size());
  }
};

std::string fmt(double x, const char* f = "%.2f") {
  char b[32];
  std::snprintf(b, sizeof b, f, x);
  return b;
}

// What the scenes measured (the first scene, the warm-up, left out).
struct Measured {
  Series render_ms, upload, network, network_dense, decode, pnp_per_object, refine_per_object,
      objects_per_image;
  int64_t object_px = 0, same_px = 0;  // object pixels, and those where both give the same (u, v)
};

// The detector on `scenes` demo scenes, and beside it the same network with dense heads (the baseline of the
// sparse U/V heads) and one refiner iteration per detection.
Measured measure(long scenes, demo::SceneSource& source, render::Detector& det, render::Detector& dense,
                 render::Refiner* refiner, const render::RefinerModel* refiner_model) {
  Measured m;
  for (long s = 0; s < scenes; ++s) {
    const demo::Scene scene = source.next();
    render::DetectionResult r = det.detect(scene.bgr, scene.K);
    const render::DetectionResult rd = dense.detect(scene.bgr, scene.K);
    size_t refined = 0;
    const double refine_ms =
        refiner ? render::refine_detections(*refiner, *refiner_model, scene.bgr, scene.K, r, 1, &refined) : 0;
    if (s == 0) continue;  // pipelines and caches warm up
    if (refined) m.refine_per_object.add(refine_ms / double(refined));
    m.network_dense.add(rd.times.network);
    for (int y = 0; y < r.maps.cls.rows; ++y)
      for (int x = 0; x < r.maps.cls.cols; ++x)
        if (r.maps.cls.at<int>(y, x) != 0) {
          ++m.object_px;
          m.same_px += r.maps.u.at<int>(y, x) == rd.maps.u.at<int>(y, x) &&
                       r.maps.v.at<int>(y, x) == rd.maps.v.at<int>(y, x);
        }
    m.render_ms.add(scene.render_ms);
    m.upload.add(r.times.upload), m.network.add(r.times.network), m.decode.add(r.times.decode);
    const size_t n = std::max<size_t>(1, r.instances.size());
    m.pnp_per_object.add(r.times.pnp / double(n));
    m.objects_per_image.add(double(r.instances.size()));
  }
  return m;
}

double one_object_ms(const Measured& m) {
  return m.upload.median() + m.network.median() + m.decode.median() + m.pnp_per_object.median();
}

void print_table(const Measured& m, const render::Detector& det, double eigen_ms) {
  const double per_object = one_object_ms(m);
  bench::Table t{{"stage", "median ms", "mean ms", "note"}, {}};
  t.rows.push_back({"render (scene)", fmt(m.render_ms.median()), fmt(m.render_ms.mean()), "demo input only"});
  t.rows.push_back({"upload", fmt(m.upload.median()), fmt(m.upload.mean()), "resize, RGB planar, copy"});
  const std::string heads = det.predictor_sparse() ? "U/V heads on object pixels; " : "";
  t.rows.push_back(
      {"network", fmt(m.network.median()), fmt(m.network.mean()),
       heads + "Eigen CPU " + fmt(eigen_ms, "%.1f") + " ms: ratio " + fmt(eigen_ms / m.network.median())});
  t.rows.push_back({"network, dense heads", fmt(m.network_dense.median()), fmt(m.network_dense.mean()),
                    "U/V heads on every pixel: ratio " + fmt(m.network_dense.median() / m.network.median())});
  t.rows.push_back({"decode", fmt(m.decode.median()), fmt(m.decode.mean()), "regions, table look-ups"});
  t.rows.push_back(
      {"PnP per object", fmt(m.pnp_per_object.median()), fmt(m.pnp_per_object.mean()), "RANSAC-PnP + LM"});
  if (m.refine_per_object.v.empty())
    t.rows.push_back({"refine per object", "-", "-", "no refiner with this model"});
  else
    t.rows.push_back(
        {"refine per object", fmt(m.refine_per_object.median()), fmt(m.refine_per_object.mean()),
         "one iteration (render, crop, network, bias probe, rotation re-fit); not in the total"});
  t.rows.push_back({"one object: total", fmt(per_object), "", fmt(1000.0 / per_object, "%.1f") + " FPS"});
  t.print();
  std::printf("\nobjects detected per image: %.2f (mean)\n", m.objects_per_image.mean());
  std::printf("(u, v) of the sparse and the dense heads equal on %.3f%% of %lld object pixels\n",
              m.object_px ? 100.0 * double(m.same_px) / double(m.object_px) : 100.0, (long long)m.object_px);
}

void write_json(const std::string& path, const Measured& m, const std::string& device,
                const std::string& model, long scenes, double eigen_ms) {
  nlohmann::json j = {{"device", device},
                      {"model", model},
                      {"scenes", scenes - 1},
                      {"ms_median",
                       {{"render", m.render_ms.median()},
                        {"upload", m.upload.median()},
                        {"network", m.network.median()},
                        {"network_dense_heads", m.network_dense.median()},
                        {"decode", m.decode.median()},
                        {"pnp_per_object", m.pnp_per_object.median()},
                        {"refine_per_object_iteration", m.refine_per_object.median()}}},
                      {"eigen_network_ms", eigen_ms},
                      {"fps_one_object", 1000.0 / one_object_ms(m)}};
  std::ofstream f(path);
  if (!(f << j.dump(2) << "\n")) throw std::runtime_error("cannot write " + path);
}

int run_bench(const cli::Args& a) {
  a.allow_only({"scenes", "seed", "model", "objects", "device", "json", "cpu-repeats"});
  const long scenes = a.integer("scenes", 20);
  if (scenes < 2 || scenes > 10000) throw cli::UsageError("--scenes expects 2..10000");
  const std::filesystem::path assets = a.has("model") ? std::filesystem::path() : demo::find_assets();
  const std::string model_path = a.has("model") ? a.str("model") : (assets / "demo.dpod").string();
  const std::string objects_dir =
      a.has("objects") ? a.str("objects") : (a.has("model") ? std::string() : (assets / "objects").string());
  const render::DetectorModel model = render::load_model_file(model_path);
  const uint64_t seed = a.has("seed")
                            ? uint64_t(a.integer("seed", 0))
                            : model.network.metadata["training"].value("seed", 1ull) + demo::kSeedOffset;

  vk::Device dev(a.str("device"));
  demo::SceneSource source(dev, model, objects_dir, seed);
  render::DetectorOptions opt;
  opt.ransac.threshold_px = demo::kRansacThresholdPx;
  render::Detector det(dev, model, opt);
  render::DetectorOptions dense_opt = opt;
  dense_opt.sparse_heads = false;
  render::Detector dense(dev, model, dense_opt);
  // The bundled refiner (assets/demo-refiner.dpod, with the bundled model), one iteration per detection.
  std::unique_ptr<render::RefinerModel> refiner_model;
  std::unique_ptr<render::Refiner> refiner;
  if (!a.has("model") && std::filesystem::is_regular_file(assets / "demo-refiner.dpod")) {
    refiner_model = std::make_unique<render::RefinerModel>(
        render::load_refiner_model((assets / "demo-refiner.dpod").string()));
    refiner = std::make_unique<render::Refiner>(dev, source.renderer(), *refiner_model,
                                                render::load_refiner_meshes(*refiner_model, objects_dir));
  }
  std::printf(
      "device: %s; model %s (input %dx%d), %ld scenes (first one is warm-up), RANSAC %d iterations\n\n",
      dev.info().name.c_str(), model_path.c_str(), det.input_width(), det.input_height(), scenes,
      opt.ransac.iterations);
  const Measured m = measure(scenes, source, det, dense, refiner.get(), refiner_model.get());
  // The CPU baseline of the network stage: the same description with Eigen, same input size.
  net::CpuNetwork cpu(model.network);
  net::CpuTensor x{{1, 3, det.input_height(), det.input_width()}, {}};
  x.data.assign(size_t(x.numel()), 0.5f);
  const double eigen_ms = bench::median_ms([&] { cpu.forward(x); }, int(a.integer("cpu-repeats", 5)));
  print_table(m, det, eigen_ms);
  if (a.has("json")) write_json(a.str("json"), m, dev.info().name, model_path, scenes, eigen_ms);
  return 0;
}

}  // namespace

DPOD_COMMAND("bench", "[--scenes N] [--seed S] [--model MODEL --objects DIR] [--device D] [--json FILE]",
             "The detector's runtime table: ms per stage and FPS per object (demo scenes by default)",
             run_bench);
