// dpod bench train: the speed of one training step of each network dpod trains (the small and paper presets,
// and DPOD on an imported encoder), on synthetic batches of the bundled demo objects. Per network: images/s,
// ms per step split into data (rendering and compositing the batch), forward, losses, backward and
// optimizer, and the most expensive dispatches, each as GFLOP/s (convolutions) or GB/s (the memory-bound
// rest: the bytes of the buffers it binds over its time) beside the CPU's memcpy measured in the same run.
//
// The step time is measured without profiling; the split comes from a second trainer of the same network
// with per-dispatch timing (Sequence::enable_timestamps: on lavapipe each dispatch is then submitted alone,
// which adds ~0.05 ms per dispatch, so the split sums to more than the plain step).
#include <algorithm>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

#include "bench_util.h"
#include "cli.h"
#include "demo_scenes.h"
#include "pipeline/detector_training.h"
#include "pipeline/architectures.h"
#include "pipeline/encoder_net.h"
#include "runtime/onnx_import.h"
#include "pipeline/trainer.h"

using namespace dpod;

namespace {

constexpr const char* kSharedEncoder = "../shared/pretrained/mobilenet_v2_1.0_224_imagenet.onnx";

// memcpy bandwidth of this CPU now (read + write bytes per second), over 256 MB: beyond every cache.
double memcpy_gbps() {
  const size_t n = size_t(256) << 20;
  std::vector<char> a(n, 1), b(n, 0);
  const double ms = bench::median_ms([&] { std::memcpy(b.data(), a.data(), n); }, 5);
  return 2.0 * n / ms / 1e6;
}

bool compute_shader(const std::string& shader) {
  return (shader.rfind("conv2d", 0) == 0 && shader != "conv2d_pack.comp") ||
         shader.rfind("depthwise", 0) == 0 || shader.rfind("gemm", 0) == 0;
}

struct Dispatch {  // one profiled dispatch, or the sum of those of one (layer, direction, shader)
  std::string layer, shader;
  double ms = 0, bytes = 0, flops = 0;
  bool compute = false;
};

struct Result {
  std::string name;
  size_t parameters = 0;
  double step_ms = 0, data_ms = 0;
  std::map<std::string, double> split;  // forward, losses, backward, optimizer, other (profiled)
  std::vector<Dispatch> top;            // by time, largest first
  double memory_ms = 0, memory_bytes = 0, compute_ms = 0, compute_flops = 0;
};

// "layer: shader" or "layer backward: shader" (Sequence labels) into its parts.
std::pair<std::string, std::string> split_label(const std::string& label) {
  const size_t colon = label.rfind(": ");
  if (colon == std::string::npos) return {"", label};
  return {label.substr(0, colon), label.substr(colon + 2)};
}

std::string phase_of(const std::string& layer, const std::string& shader) {
  if (shader == "transfer") return "other";
  if (layer == "adam") return "optimizer";
  if (layer.rfind("loss ", 0) == 0 || layer == "labels") return "losses";
  if (layer.size() > 9 && layer.compare(layer.size() - 9, 9, " backward") == 0) return "backward";
  return "forward";
}

struct Batches {  // synthetic batches of the bundled objects at the benchmark's size
  render::Renderer renderer;
  std::unique_ptr<render::SyntheticGenerator> gen;
  Batches(vk::Device& dev, int W, int H, const render::DetectorModel& demo, const std::string& objects)
      : renderer(dev) {
    render::SynthConfig sc = render::training_synth_config(demo);
    sc.width = W, sc.height = H;
    gen = std::make_unique<render::SyntheticGenerator>(
        dev, renderer, render::synth_objects_of(renderer, demo, objects), sc, 1);
  }
  double fill(vk::Device& dev, int B, vk::Tensor& image, vk::Tensor& mask, vk::Tensor& u, vk::Tensor& v) {
    const auto t0 = std::chrono::steady_clock::now();
    render::copy_synth_batch(dev, gen->next_batch(B), image, mask, u, v);
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  }
};

Result bench_network(vk::Device& dev, const std::string& name, const net::Description& d, Batches& data,
                     int B, int H, int W, int steps, int uv_pixels) {
  Result r;
  r.name = name;
  train::LossWeights lw;
  lw.uv_pixels = uv_pixels;
  const auto frozen = net::frozen_layers(d);
  vk::Tensor image(dev, {B, 3, H, W}), mask(dev, {B, 1, H, W}), u(dev, {B, 1, H, W}), v(dev, {B, 1, H, W});
  {
    train::GraphTrainer t(dev, d, lw, {}, frozen);
    t.bind(image, mask, u, v);
    r.parameters = t.parameter_count();
    data.fill(dev, B, image, mask, u, v);
    t.step();  // warm-up: first touch of every buffer, pipeline creation
    std::vector<double> data_ms, step_ms;
    for (int s = 0; s < steps; ++s) {
      data_ms.push_back(data.fill(dev, B, image, mask, u, v));
      step_ms.push_back(bench::median_ms([&] { t.step(); }, 1, 0));
    }
    std::sort(data_ms.begin(), data_ms.end());
    std::sort(step_ms.begin(), step_ms.end());
    r.data_ms = data_ms[data_ms.size() / 2], r.step_ms = step_ms[step_ms.size() / 2];
  }
  train::GraphTrainer t(dev, d, lw, {}, frozen);
  t.set_profiling(true);
  t.bind(image, mask, u, v);
  t.step();
  t.step();
  const auto flops = t.conv_flops();
  std::map<std::string, Dispatch> by;  // (layer, shader) -> summed
  for (const auto& tm : t.profile_details()) {
    auto [layer, shader] = split_label(tm.label);
    r.split[phase_of(layer, shader)] += tm.ms;
    if (shader == "transfer") continue;
    Dispatch& x = by[layer + "\n" + shader];
    x.layer = layer, x.shader = shader, x.ms += tm.ms, x.bytes += double(tm.bytes);
    x.compute = compute_shader(shader);
    const std::string base =
        layer.size() > 9 && phase_of(layer, shader) == "backward" ? layer.substr(0, layer.size() - 9) : layer;
    if (x.compute && flops.count(base)) x.flops += flops.at(base);
  }
  for (auto& [k, x] : by) {
    (x.compute ? r.compute_ms : r.memory_ms) += x.ms;
    if (x.compute)
      r.compute_flops += x.flops;
    else
      r.memory_bytes += x.bytes;
    r.top.push_back(x);
  }
  std::sort(r.top.begin(), r.top.end(), [](const Dispatch& a, const Dispatch& b) { return a.ms > b.ms; });
  return r;
}

std::string rate(const Dispatch& x, double memcpy) {
  if (x.compute) return x.flops > 0 ? bench::fmt(x.flops / x.ms / 1e6, 1) + " GFLOP/s" : "-";
  return bench::fmt(x.bytes / x.ms / 1e6, 2) + " GB/s (" +
         bench::fmt(100.0 * x.bytes / x.ms / 1e6 / memcpy, 0) + "% of memcpy)";
}

void print(const std::vector<Result>& rs, int B, double memcpy, int top) {
  bench::Table t{{"network", "parameters", "images/s", "ms/step", "data ms", "forward", "losses", "backward",
                  "optimizer", "other", "conv GFLOP/s", "memory-bound GB/s"}};
  for (const auto& r : rs) {
    auto at = [&](const char* k) { return r.split.count(k) ? bench::fmt(r.split.at(k), 1) : "0"; };
    t.rows.push_back({r.name, std::to_string(r.parameters), bench::fmt(B * 1e3 / (r.step_ms + r.data_ms), 2),
                      bench::fmt(r.step_ms, 1), bench::fmt(r.data_ms, 1), at("forward"), at("losses"),
                      at("backward"), at("optimizer"), at("other"),
                      bench::fmt(r.compute_flops / std::max(r.compute_ms, 1e-9) / 1e6, 1),
                      bench::fmt(r.memory_bytes / std::max(r.memory_ms, 1e-9) / 1e6, 2)});
  }
  t.print();
  std::printf("(phases: profiled ms per step, each dispatch timed alone; memcpy here: %.1f GB/s)\n", memcpy);
  for (const auto& r : rs) {
    std::printf(
        "\n%s: the %d most expensive dispatches (of %.0f ms profiled: %.0f ms in convolutions, %.0f ms "
        "memory-bound)\n",
        r.name.c_str(), top, r.compute_ms + r.memory_ms, r.compute_ms, r.memory_ms);
    bench::Table l{{"layer", "shader", "ms", "rate"}};
    for (size_t i = 0; i < r.top.size() && int(i) < top; ++i)
      l.rows.push_back({r.top[i].layer, r.top[i].shader, bench::fmt(r.top[i].ms, 2), rate(r.top[i], memcpy)});
    l.print();
  }
}

net::Description encoder_network(const std::string& path, int classes, int H, int W, int width_base) {
  net::Description enc =
      std::filesystem::path(path).extension() == ".onnx" ? net::import_onnx(path) : net::load(path);
  net::EncoderNetConfig ec;
  ec.net = net::DpodNetConfig::from_preset("small", classes - 1);
  ec.net.width = W, ec.net.height = H, ec.net.head_width = 64, ec.net.width_base = width_base;
  return net::dpod_network_on_encoder(enc, ec, 1);
}

// The command's options, checked.
struct BenchTrainSettings {
  std::string which;  // --preset: small, paper, encoder or all
  int steps = 3, batch = 4, top = 10;
  int W = 320, H = 240;
  int64_t uv_pixels = 0;
  std::vector<int> widths;  // --width 16,32: one row per decoder width (0: the preset's own)
};

// --width W[,W...]: one row per decoder width (dpod train --width; 0 is the preset's own).
std::vector<int> width_list(const cli::Args& a) {
  std::vector<int> widths;
  std::stringstream list(a.str("width", "0"));
  for (std::string w; std::getline(list, w, ',');) {
    char* end = nullptr;
    const long v = std::strtol(w.c_str(), &end, 10);
    if (w.empty() || *end || v < 0 || v > 1024) throw cli::UsageError("--width expects a list of 0..1024");
    widths.push_back(int(v));
  }
  return widths;
}

BenchTrainSettings parse_settings(const cli::Args& a) {
  a.allow_only(
      {"preset", "encoder", "steps", "batch", "size", "uv-pixels", "width", "device", "top", "json"});
  BenchTrainSettings s;
  s.which = a.str("preset", "all");
  if (s.which != "all" && s.which != "small" && s.which != "paper" && s.which != "encoder")
    throw cli::UsageError("--preset is small, paper, encoder or all");
  s.steps = int(a.integer("steps", 3)), s.batch = int(a.integer("batch", 4)),
  s.top = int(a.integer("top", 10));
  if (s.steps < 1 || s.steps > 1000 || s.batch < 1 || s.batch > 256 || s.top < 1)
    throw cli::UsageError("--steps 1..1000, --batch 1..256, --top >= 1");
  if (a.has("size") && (std::sscanf(a.str("size").c_str(), "%dx%d", &s.W, &s.H) != 2 || s.W < 32 ||
                        s.H < 32 || s.W % 16 || s.H % 16))
    throw cli::UsageError("--size expects WxH, multiples of 16, at least 32x32");
  // The U/V heads' pixels per batch: dpod train's default (half the head pixels) unless given.
  s.uv_pixels = a.integer("uv-pixels", int64_t(s.batch) * (s.H / 2) * (s.W / 2) / 2);
  if (s.uv_pixels < 0 || s.uv_pixels > 100000000)
    throw cli::UsageError("--uv-pixels expects 0..1e8 (0: every head pixel)");
  s.widths = width_list(a);
  return s;
}

// The encoder row's network file: --encoder, else the shared MobileNetV2 when it is there; "" for no
// encoder row (said so when the preset asks for all rows).
std::string encoder_file(const cli::Args& a, const BenchTrainSettings& s) {
  std::string encoder = a.str("encoder", kSharedEncoder);
  if ((s.which == "all" || s.which == "encoder") && !std::filesystem::is_regular_file(encoder)) {
    if (a.has("encoder") || s.which == "encoder")
      throw cli::UsageError("--encoder " + encoder + ": no such file");
    std::printf("(no encoder row: %s is absent; pass --encoder NET.dpod|MODEL.onnx)\n", encoder.c_str());
    encoder.clear();
  }
  return encoder;
}

// A row per network the settings ask for: the presets', then the encoder's, each at every width.
std::vector<Result> bench_networks(vk::Device& dev, const BenchTrainSettings& s, const std::string& encoder,
                                   int classes, Batches& data) {
  std::vector<Result> rs;
  auto row_name = [&](std::string name, int width) {
    return s.widths.size() > 1 || width ? name + " width " + std::to_string(width) : name;
  };
  for (const std::string preset : {"small", "paper"}) {
    if (s.which != "all" && s.which != preset) continue;
    for (const int width : s.widths) {
      auto cfg = net::DpodNetConfig::from_preset(preset, classes - 1);
      cfg.width = s.W, cfg.height = s.H, cfg.head_width = 64, cfg.width_base = width;
      rs.push_back(bench_network(dev, row_name(preset, width), net::dpod_network(cfg, 1), data, s.batch, s.H,
                                 s.W, s.steps, int(s.uv_pixels)));
    }
  }
  if ((s.which == "all" || s.which == "encoder") && !encoder.empty())
    for (const int width : s.widths)
      rs.push_back(bench_network(
          dev, row_name("encoder (" + std::filesystem::path(encoder).filename().string() + ")", width),
          encoder_network(encoder, classes, s.H, s.W, width), data, s.batch, s.H, s.W, s.steps,
          int(s.uv_pixels)));
  return rs;
}

void write_json(const std::string& path, const std::vector<Result>& rs, int B, const vk::Device& dev,
                double memcpy) {
  nlohmann::json j = nlohmann::json::array();
  for (const auto& r : rs)
    j.push_back({{"network", r.name},
                 {"images_per_s", B * 1e3 / (r.step_ms + r.data_ms)},
                 {"step_ms", r.step_ms},
                 {"data_ms", r.data_ms},
                 {"split_ms", r.split},
                 {"compute_ms", r.compute_ms},
                 {"memory_ms", r.memory_ms}});
  std::ofstream f(path);
  f << nlohmann::json{{"device", dev.info().name}, {"memcpy_gbps", memcpy}, {"rows", j}}.dump(2) << "\n";
}

int run_bench_train(const cli::Args& a) {
  const BenchTrainSettings s = parse_settings(a);
  const std::filesystem::path assets = demo::find_assets();
  const render::DetectorModel demo_model = render::load_model_file((assets / "demo.dpod").string());
  const int classes = int(demo_model.objects.size()) + 1;
  const std::string encoder = encoder_file(a, s);
  vk::Device dev(a.str("device"));
  const double memcpy = memcpy_gbps();
  std::printf(
      "device: %s; batch %d at %dx%d, U/V heads on %lld pixels, %d objects (the bundled demo's); median "
      "of %d steps after a warm-up\n\n",
      dev.info().name.c_str(), s.batch, s.W, s.H, static_cast<long long>(s.uv_pixels), classes - 1, s.steps);
  Batches data(dev, s.W, s.H, demo_model, (assets / "objects").string());
  const std::vector<Result> rs = bench_networks(dev, s, encoder, classes, data);
  print(rs, s.batch, memcpy, s.top);
  if (a.has("json")) write_json(a.required("json"), rs, s.batch, dev, memcpy);
  return 0;
}

}  // namespace

DPOD_COMMAND(
    "bench train",
    "[--preset small|paper|encoder|all] [--encoder NET.dpod|MODEL.onnx] [--batch 4] [--size 320x240] "
    "[--uv-pixels M] [--width W[,W...]] [--steps 3] [--top 10] [--device D] [--json FILE]",
    "Training-step speed of each network: images/s, ms per phase, the costliest dispatches as GFLOP/s "
    "or GB/s against memcpy",
    run_bench_train);
