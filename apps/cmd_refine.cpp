// The refiner's commands: dpod refine (poses from any source: a BOP results CSV in, the refined CSV out),
// dpod eval-refiner (ADD(-S)-0.1d before refinement and after each iteration on held-out synthetic images,
// initial poses drawn from the training prior) and dpod bench refine (ms per object per iteration, with and
// without the rendering at the estimate).
#include <chrono>
#include <climits>
#include <cstdio>
#include <filesystem>
#include <map>
#include <opencv2/imgcodecs.hpp>

#include "bench_util.h"
#include "cli.h"
#include "pipeline/refiner_train.h"
#include "pose/bop_io.h"
#include "train_loop.h"

using namespace dpod;
namespace fs = std::filesystem;

namespace {

std::string image_path(const std::string& dataset, const std::string& split, int scene, int im) {
  const std::string path = render::image_path(render::scene_path(dataset, split, scene), im);
  if (!fs::exists(path)) throw std::runtime_error("no image " + path);
  return path;
}

// What dpod refine counts over the images.
struct RefineCounts {
  size_t refined = 0, skipped = 0, unrefinable = 0, applied = 0;  // applied: pose-iterations run
  render::RefineTimes times;
};

// The results `idx` of one image (BGR, intrinsics K) refined in place; BOP's time is per image, so each
// result of the image gets the refinement's time added.
void refine_image(render::Refiner& refiner, const render::RefinerModel& model, const cv::Mat& bgr,
                  const Eigen::Matrix3d& K, const std::vector<size_t>& idx, int iterations,
                  std::vector<pose::BopResult>& results, RefineCounts& c) {
  std::vector<render::RefineItem> items;
  std::vector<size_t> which;
  for (size_t i : idx) {
    const int o = model.index_of(results[i].obj_id);
    if (o < 0) {
      ++c.skipped;
      continue;
    }
    items.push_back({o, 0, K, results[i].R, results[i].t});
    which.push_back(i);
  }
  if (items.empty()) return;
  render::RefineTimes t;
  refiner.refine(bgr, items, iterations, &t);
  c.times.render += t.render, c.times.crop += t.crop, c.times.network += t.network, c.times.probe += t.probe;
  for (size_t k = 0; k < items.size(); ++k) {
    pose::BopResult& r = results[which[k]];
    r.R = items[k].R;
    r.t = items[k].t;
    c.applied += size_t(items[k].iterations_done);
    if (items[k].iterations_done == 0) ++c.unrefinable;
  }
  for (size_t i : idx)
    if (results[i].time_s >= 0) results[i].time_s += t.total() / 1000;
  c.refined += items.size();
}

int run_refine(const cli::Args& a) {
  a.allow_only({"refiner", "dataset", "split", "in", "out", "iterations", "models", "device", "probe"});
  const std::string split = train_loop::split_option(a);
  const std::string dataset = a.required("dataset"), in = a.required("in"), out = a.required("out");
  const int iterations = static_cast<int>(a.integer("iterations", 1));
  if (iterations < 1 || iterations > 10) throw cli::UsageError("--iterations in 1..10");
  const render::RefinerModel model = render::load_refiner_model(a.required("refiner"));
  std::vector<pose::BopResult> results = pose::read_bop_results(in);
  const auto meshes = render::load_refiner_meshes(model, a.str("models"), dataset);
  vk::Device dev(a.str("device"));
  render::Renderer renderer(dev);
  render::Refiner refiner(dev, renderer, model, meshes);
  refiner.set_bias_probe(cli::refiner_probe(a));
  std::map<std::pair<int, int>, std::vector<size_t>> by_image;
  for (size_t i = 0; i < results.size(); ++i) by_image[{results[i].scene_id, results[i].im_id}].push_back(i);
  std::map<int, std::map<int, pose::SceneCamera>> cameras;
  RefineCounts c;
  const auto t0 = std::chrono::steady_clock::now();
  size_t done = 0;
  for (const auto& [key, idx] : by_image) {
    const auto [scene, im] = key;
    if (!cameras.count(scene))
      cameras[scene] =
          pose::read_scene_camera((render::scene_path(dataset, split, scene) / "scene_camera.json").string());
    const auto cam = cameras[scene].find(im);
    if (cam == cameras[scene].end())
      throw std::runtime_error("scene " + std::to_string(scene) + " has no camera for image " +
                               std::to_string(im));
    const bool known =
        std::any_of(idx.begin(), idx.end(), [&](size_t i) { return model.index_of(results[i].obj_id) >= 0; });
    cv::Mat bgr;
    if (known) {
      const std::string path = image_path(dataset, split, scene, im);
      bgr = cv::imread(path, cv::IMREAD_COLOR);
      if (bgr.empty()) throw std::runtime_error("cannot read image " + path + " (corrupt or not an image)");
    }
    refine_image(refiner, model, bgr, cam->second.K, idx, iterations, results, c);
    ++done;
    std::fprintf(stderr, "\rrefine: %zu/%zu images, %zu poses, %.1f s", done, by_image.size(), c.refined,
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  std::fprintf(stderr, "\n");
  pose::write_bop_results(out, results);
  const size_t per = std::max<size_t>(c.applied, 1);
  std::printf(
      "refined %zu poses (%d iteration%s; %zu of objects the refiner does not know left as they were) "
      "in %zu images: render %.1f ms, crop %.1f ms, network %.1f ms, bias probe %.1f ms per pose and "
      "iteration\n",
      c.refined - c.unrefinable, iterations, iterations > 1 ? "s" : "", c.skipped, by_image.size(),
      c.times.render / per, c.times.crop / per, c.times.network / per, c.times.probe / per);
  if (c.unrefinable)
    std::printf(
        "%zu poses left as they were: not finite, or the object's centre not in front of the camera\n",
        c.unrefinable);
  std::printf("wrote %s\n", out.c_str());
  return 0;
}

// --dataset DIR: real crops, instances of a BOP dataset's images. By default the images after those a
// refiner trained on this dataset with --images N saw (as dpod eval --skip-images N); all of them otherwise.
// Sets tc.bop (none without --dataset) and returns the held-out note.
std::string real_crops(const cli::Args& a, render::RefinerTrainConfig& tc) {
  if (!a.has("dataset")) {
    for (const char* k : {"split", "crops", "images", "skip-images", "min-visib"})
      if (a.has(k)) throw cli::UsageError(std::string("--") + k + " needs --dataset");
    tc.bop = {};
    return "";
  }
  if (a.has("synthetic")) throw cli::UsageError("--synthetic N or --dataset DIR --crops N, not both");
  const render::BopTrainingSource trained = tc.bop;
  tc.bop = {};
  tc.bop.dataset = a.str("dataset");
  if (tc.bop.dataset.empty()) throw cli::UsageError("--dataset expects a BOP dataset folder");
  tc.bop.split = train_loop::split_option(a);
  tc.bop.min_visib = a.number("min-visib", trained.enabled() ? trained.min_visib : tc.bop.min_visib);
  return train_loop::held_out_split(a, trained, tc.bop.dataset, tc.bop.split, "refiner", tc.bop.skip_images,
                                    tc.bop.max_images);
}

// The line saying what the refiner is evaluated on.
void print_eval_source(const std::string& path, int64_t step, int count, const render::RefinerTrainConfig& tc,
                       const std::string& held_out, uint64_t seed) {
  if (tc.bop.enabled())
    std::printf(
        "refiner %s (step %lld), %d crops of %s (%s; instances with visib_fract >= %.2f, skipping %d images "
        "per "
        "scene%s; seed %llu), initial poses: up to %.1f deg and %.0f%% of the distance\n",
        path.c_str(), static_cast<long long>(step), count, tc.bop.dataset.c_str(), tc.bop.split.c_str(),
        tc.bop.min_visib, tc.bop.skip_images, held_out.c_str(), static_cast<unsigned long long>(seed),
        tc.rot_deg, 100 * tc.trans_frac);
  else
    std::printf(
        "refiner %s (step %lld), %d held-out synthetic crops (seed %llu, %dx%d), initial poses: up to %.1f "
        "deg and %.0f%% of the distance\n",
        path.c_str(), static_cast<long long>(step), count, static_cast<unsigned long long>(seed),
        tc.synth.width, tc.synth.height, tc.rot_deg, 100 * tc.trans_frac);
}

// The mean over the objects before and after refinement, and the time per crop and iteration.
void print_mean(const render::RefinerEvalReport& r, int count, int iterations) {
  double mean0 = 0, meanN = 0;
  for (const auto& o : r.objects) {
    mean0 += 100.0 * o.correct.front() / std::max(o.instances, 1);
    meanN += 100.0 * o.correct.back() / std::max(o.instances, 1);
  }
  const double n = static_cast<double>(std::max<size_t>(r.objects.size(), 1));
  std::printf(
      "mean over objects: %.1f%% initial -> %.1f%% after %d iteration%s; %.1f ms per crop and iteration "
      "(render %.1f, crop %.1f, network %.1f, bias probe %.1f)\n",
      mean0 / n, meanN / n, iterations, iterations > 1 ? "s" : "", r.times.total() / (count * iterations),
      r.times.render / (count * iterations), r.times.crop / (count * iterations),
      r.times.network / (count * iterations), r.times.probe / (count * iterations));
}

int run_eval_refiner(const cli::Args& a) {
  a.allow_only({"refiner", "synthetic", "seed", "iterations", "rot-noise", "trans-noise", "models", "batch",
                "device", "probe", "dataset", "split", "crops", "images", "skip-images", "min-visib"});
  const std::string path = a.required("refiner");
  const render::RefinerModel model = render::load_refiner_model(path);
  const nlohmann::json training = model.network.metadata.value("training", nlohmann::json::object());
  render::RefinerTrainConfig tc = render::RefinerTrainConfig::from_json(training);
  const uint64_t train_seed = training.value("seed", 1ull);
  const uint64_t seed = static_cast<uint64_t>(a.integer("seed", static_cast<long>(train_seed + 1000003)));
  if (seed == train_seed) throw cli::UsageError("--seed is the training seed; give a held-out one");
  const std::string held_out = real_crops(a, tc);
  const int count = static_cast<int>(a.integer(tc.bop.enabled() ? "crops" : "synthetic", 200));
  const int iterations = static_cast<int>(a.integer("iterations", 2));
  tc.rot_deg = a.number("rot-noise", tc.rot_deg);
  tc.trans_frac = a.number("trans-noise", tc.trans_frac);
  tc.batch = static_cast<int>(a.integer("batch", tc.batch));
  if (count < 1 || iterations < 1 || iterations > 10 || tc.batch < 1)
    throw cli::UsageError("--synthetic (--crops) >= 1, --iterations in 1..10, --batch >= 1");
  const auto meshes = render::load_refiner_meshes(model, a.str("models"), tc.bop.dataset);
  vk::Device dev(a.str("device"));
  render::Renderer renderer(dev);
  render::Refiner refiner(dev, renderer, model, meshes);
  refiner.set_bias_probe(cli::refiner_probe(a));
  const auto r = render::evaluate_refiner(refiner, meshes, model, tc, count, seed, iterations);
  print_eval_source(path, training.value("step", 0), count, tc, held_out, seed);
  std::fputs(render::format_refiner_eval(r, model).c_str(), stdout);
  print_mean(r, count, iterations);
  return 0;
}

// --refiner MODEL, or an untrained refiner of the default size for --models (the speed does not depend on
// the weights).
void bench_refiner(const cli::Args& a, render::RefinerModel& model, std::vector<render::Mesh>& meshes) {
  if (a.has("refiner")) {
    model = render::load_refiner_model(a.str("refiner"));
    meshes = render::load_refiner_meshes(model, a.str("models"));
  } else {
    model.network = net::refiner_network(net::RefinerNetConfig{});
    model.objects = render::refiner_objects(a.required("models"), &meshes);
  }
}

// `n` objects spread over the image, cycling through the refiner's objects.
std::vector<render::RefineItem> bench_items(int n, size_t objects, const render::Camera& cam) {
  std::vector<render::RefineItem> items;
  for (int i = 0; i < n; ++i) {
    render::RefineItem it;
    it.object = i % static_cast<int>(objects);
    it.K = cam.K();
    it.t = Eigen::Vector3d(-150 + 20.0 * (i % 16), -80 + 10.0 * (i % 8), 700);
    items.push_back(it);
  }
  return items;
}

// The table's row for `items`: ms per object with and without the rendering, the split of the last run
// with it, and a whole refine() iteration with the bias probe.
std::vector<std::string> bench_row(render::Refiner& refiner, const vk::Tensor& image,
                                   const std::vector<render::RefineItem>& items, int repeats) {
  const double n = double(items.size());
  render::RefineTimes parts;
  const double with = bench::median_ms(
      [&] {
        render::RefineTimes tm;
        refiner.prepare(image, items, &tm, true);
        refiner.run(false, &tm);
        parts = tm;
      },
      repeats);
  const double without = bench::median_ms(
      [&] {
        refiner.prepare(image, items, nullptr, false);
        refiner.run(false);
      },
      repeats);
  // A whole refine() iteration with the bias probe (the default): the probes' renders and compositing on
  // the host, then the network on twice the crops.
  refiner.set_bias_probe(true);
  const double probed = bench::median_ms(
      [&] {
        auto copy = items;
        refiner.refine(image, copy, 1);
      },
      repeats);
  return {std::to_string(items.size()), bench::fmt(with / n),       bench::fmt(without / n),
          bench::fmt(parts.render / n), bench::fmt(parts.crop / n), bench::fmt(parts.network / n),
          bench::fmt(probed / n)};
}

int run_bench_refine(const cli::Args& a) {
  a.allow_only({"refiner", "models", "repeats", "device"});
  render::RefinerModel model;
  std::vector<render::Mesh> meshes;
  bench_refiner(a, model, meshes);
  const int repeats = static_cast<int>(a.integer("repeats", 5));
  vk::Device dev(a.str("device"));
  render::Renderer renderer(dev);
  render::Refiner refiner(dev, renderer, model, meshes);
  render::Camera cam;
  vk::Tensor image(dev, {1, 3, cam.height, cam.width});
  image.upload(std::vector<float>(static_cast<size_t>(3) * cam.height * cam.width, 0.5f));
  const auto nc = model.config();
  std::printf("refiner: crop %d, width %d, %zu parameters, %zu objects; device %s; median of %d\n", nc.crop,
              nc.width_base, refiner.graph().parameter_count(), meshes.size(), dev.info().name.c_str(),
              repeats);
  bench::Table t{{"objects", "with render ms/obj", "without render ms/obj", "render", "crop", "network",
                  "iteration with probe ms/obj"},
                 {}};
  for (int n : {1, 4, 16})
    t.rows.push_back(bench_row(refiner, image, bench_items(n, meshes.size(), cam), repeats));
  t.print();
  std::printf(
      "(per object and iteration; 'render', 'crop', 'network' split the last timed run with render)\n");
  return 0;
}

}  // namespace

DPOD_COMMAND(
    "refine",
    "--refiner MODEL --dataset DIR [--split test] --in results.csv --out refined.csv "
    "[--iterations N] [--probe on|off] [--models DIR] [--device D]",
    "Refine the poses of a BOP results CSV with a trained refiner (images and cameras from the "
    "dataset's --split folder, default test/); poses of objects the refiner does not know pass unchanged",
    run_refine);
DPOD_COMMAND(
    "eval-refiner",
    "--refiner MODEL [--synthetic N | --dataset DIR [--split test] [--crops N] [--images N] "
    "[--skip-images N] "
    "[--min-visib V]] [--seed S] [--iterations N] [--probe on|off] [--rot-noise DEG] "
    "[--trans-noise FRAC] "
    "[--models DIR] [--batch B] [--device D]",
    "ADD(-S)-0.1d before refinement and after each iteration, per object and mean, on held-out "
    "synthetic crops (default seed: training seed + 1000003; the training seed is refused), or on GT "
    "instances of a BOP dataset's real images (by default the images after those a refiner trained "
    "there with --images N saw), with initial poses from the training prior",
    run_eval_refiner);
DPOD_COMMAND("bench refine", "--refiner MODEL | --models DIR|FILES [--repeats N] [--device D]",
             "Refiner speed: ms per object per iteration for 1, 4 and 16 objects, with and without the "
             "rendering at the estimate",
             run_bench_refine);
