// dpod bench ops: the layers and a whole ResNet-18 on the chosen Vulkan device, each next to Eigen on the CPU
// doing the same arithmetic in the same run (ratio = Eigen ms / dpod ms; > 1 means dpod is faster).
#include <Eigen/Core>
#include <cmath>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>

#include "bench_util.h"
#include "cli.h"
#include "pipeline/architectures.h"
#include "runtime/cpu_baseline.h"
#include "runtime/network.h"
#include "runtime/ops/conv2d.h"
#include "runtime/ops/elementwise.h"
#include "runtime/ops/gemm.h"

using namespace dpod;

namespace {

std::vector<float> randoms(size_t n, uint32_t seed) {
  std::vector<float> v(n);
  uint32_t s = seed;
  for (auto& x : v) {
    s = s * 1664525u + 1013904223u;
    x = static_cast<float>((s >> 8) & 0xffff) / 32768.0f - 1.0f;
  }
  return v;
}

double max_rel_diff(const std::vector<float>& a, const std::vector<float>& b) {
  double scale = 1e-6, worst = 0;
  for (float x : b) scale = std::max(scale, static_cast<double>(std::abs(x)));
  for (size_t i = 0; i < a.size() && i < b.size(); ++i) worst = std::max(worst, std::abs(double(a[i]) - b[i]));
  return a.size() == b.size() ? worst / scale : INFINITY;
}

struct Row {
  std::string name;
  double flops, dpod_ms, cpu_ms, diff;
};

Row bench_conv(vk::Device& dev, const std::string& name, int C, int K, int k, int H, int W, int repeats) {
  const int pad = k / 2;
  auto x = randoms(static_cast<size_t>(C) * H * W, 1), w = randoms(static_cast<size_t>(K) * C * k * k, 2);
  std::vector<float> b(K, 0.1f);
  vk::ops::Conv2d conv(dev, vk::ops::Conv2dParams{C, K, k, k, 1, 1, pad, pad, pad, pad}, w, b);
  vk::Tensor xt(dev, {1, C, H, W});
  xt.upload(x);
  vk::Tensor yt(dev, conv.output_shape(xt.shape()));
  vk::Sequence seq(dev);
  conv.record(seq, xt, yt);
  double gpu = bench::median_ms([&] { seq.submit(); }, repeats);
  net::CpuTensor cx{{1, C, H, W}, x}, cy;
  std::vector<float> col;
  double cpu = bench::median_ms([&] { net::cpu_conv2d(cx, w, b, K, k, 1, pad, cy, col); }, repeats);
  return {name, conv.flops(xt.shape()), gpu, cpu, max_rel_diff(yt.download(), cy.data)};
}

// A depthwise 3x3 convolution (MobileNetV2's stride-2 expansion width) through its own shader and through the
// generic convolution (DPOD_DEPTHWISE=generic), each against Eigen's direct loop; stride 1 or 2 (as
// MobileNetV2's expanded_conv_1 at a 320x240 input).
Row bench_depthwise(vk::Device& dev, bool own_shader, int C, int H, int W, int stride, int repeats) {
  if (!own_shader) setenv("DPOD_DEPTHWISE", "generic", 1);
  vk::ops::Conv2dParams p{C, C, 3, 3, stride, stride, 1, 1, 1, 1};
  p.groups = C;
  auto x = randoms(size_t(C) * H * W, 1), w = randoms(size_t(C) * 9, 2);
  std::vector<float> b(C, 0.1f);
  vk::ops::Conv2d conv(dev, p, w, b);
  if (!own_shader) unsetenv("DPOD_DEPTHWISE");
  vk::Tensor xt(dev, {1, C, H, W});
  xt.upload(x);
  vk::Tensor yt(dev, conv.output_shape(xt.shape()));
  vk::Sequence seq(dev);
  conv.record(seq, xt, yt);
  const double gpu = bench::median_ms([&] { seq.submit(); }, repeats);
  net::Description d;
  d.layers.push_back({"x", "input", {}, {{"shape", {1, C, H, W}}}, {}});
  d.layers.push_back({"dw", "conv2d", {"x"}, {{"in", C}, {"out", C}, {"kernel", 3}, {"stride", stride}, {"pad", {1, 1, 1, 1}}, {"groups", C}}, {}});
  d.layers.back().weights = {{"weight", w}, {"bias", b}};
  d.outputs = {"dw"};
  net::CpuNetwork cpu_net(d);
  net::CpuTensor cx{{1, C, H, W}, x};
  std::vector<net::CpuTensor> cy;
  const double cpu = bench::median_ms([&] { cy = cpu_net.forward(cx); }, repeats);
  const std::string name = std::string("depthwise 3x3 ") + std::to_string(C) + "ch @" + std::to_string(W) + "x" +
                           std::to_string(H) + (stride > 1 ? " stride " + std::to_string(stride) : "") +
                           (own_shader ? " (depthwise_conv)" : " (generic conv2d)");
  return {name, conv.flops(xt.shape()), gpu, cpu, max_rel_diff(yt.download(), cy.back().data)};
}

Row bench_gemm(vk::Device& dev, int n, int repeats) {
  auto a = randoms(static_cast<size_t>(n) * n, 3), b = randoms(static_cast<size_t>(n) * n, 4);
  vk::ops::Gemm g(dev, {});
  vk::Tensor at(dev, {n, n}), bt(dev, {n, n}), yt(dev, {n, n});
  at.upload(a);
  bt.upload(b);
  vk::Sequence seq(dev);
  g.record(seq, at, bt, nullptr, yt);
  double gpu = bench::median_ms([&] { seq.submit(); }, repeats);
  std::vector<float> c(static_cast<size_t>(n) * n);
  double cpu = bench::median_ms([&] { net::cpu_gemm(a.data(), b.data(), c.data(), n, n, n); }, repeats);
  std::string name = "GEMM " + std::to_string(n) + "x" + std::to_string(n) + "x" + std::to_string(n);
  return {name, vk::ops::Gemm::flops(n, n, n), gpu, cpu, max_rel_diff(yt.download(), c)};
}

void print_profile(vk::Device& dev) {
  net::Network n(dev, net::resnet18(1000, 224, 224, 7));
  vk::Tensor xt(dev, {1, 3, 224, 224});
  xt.upload(randoms(3 * 224 * 224, 5));
  n.forward(xt);  // warm-up: first-touch of every buffer
  auto prof = n.profile(xt);
  bench::Table t{{"layer", "type", "output", "ms", "GFLOP/s"}};
  double total = 0;
  for (const auto& l : prof) {
    total += l.ms;
    t.rows.push_back({l.name, l.type, l.output_shape, bench::fmt(l.ms, 3),
                      l.flops > 0 ? bench::fmt(l.flops / l.ms / 1e6, 1) : "-"});
  }
  t.rows.push_back({"total", "", "", bench::fmt(total, 2), ""});
  std::printf("\nResNet-18 per layer (device timestamps):\n");
  t.print();
}

Row bench_network(vk::Device& dev, const net::Description& d, const std::string& name, int H, int W,
                  int repeats) {
  net::Network n(dev, d);
  auto x = randoms(3 * static_cast<size_t>(H) * W, 5);
  vk::Tensor xt(dev, {1, 3, H, W});
  xt.upload(x);
  double gpu = bench::median_ms([&] { n.forward(xt); }, repeats);
  auto outs = n.forward(xt);
  std::vector<float> out = outs.back()->download();
  net::CpuNetwork cpu_net(d);
  net::CpuTensor cx{{1, 3, H, W}, x};
  std::vector<net::CpuTensor> cy;
  double cpu = bench::median_ms([&] { cy = cpu_net.forward(cx); }, repeats);
  return {name, n.flops(xt.shape()), gpu, cpu, max_rel_diff(out, cy.back().data)};
}

Row bench_resnet(vk::Device& dev, int repeats) {
  net::Description d = net::resnet18(1000, 224, 224, 7);
  net::Network n(dev, d);
  auto x = randoms(3 * 224 * 224, 5);
  vk::Tensor xt(dev, {1, 3, 224, 224});
  xt.upload(x);
  std::vector<float> out;
  double gpu = bench::median_ms([&] { n.forward(xt); }, repeats);
  out = n.forward(xt)[0]->download();
  net::CpuNetwork cpu_net(d);
  net::CpuTensor cx{{1, 3, 224, 224}, x};
  std::vector<net::CpuTensor> cy;
  double cpu = bench::median_ms([&] { cy = cpu_net.forward(cx); }, repeats);
  return {"ResNet-18 forward 1x3x224x224", n.flops(xt.shape()), gpu, cpu, max_rel_diff(out, cy[0].data)};
}

// The memory-bound row: a ReLU over 20 M floats (80 MB in, 80 MB out: beyond every cache) on the device
// against the CPU's memcpy of the same 80 MB (160 MB moved either way), in GB/s.
void print_memory_bound(vk::Device& dev, int repeats) {
  const int64_t n = 20'000'000;
  const std::vector<float> x = randoms(size_t(n), 9);
  vk::Tensor xt(dev, {n}), yt(dev, {n});
  xt.upload(x);
  vk::ops::Relu relu(dev);
  vk::Sequence seq(dev);
  relu.record(seq, xt, yt);
  const double gpu = bench::median_ms([&] { seq.submit(); }, repeats);
  const std::vector<float> y = yt.download();
  size_t wrong = 0;
  for (int64_t i = 0; i < n; ++i) wrong += y[size_t(i)] != std::max(x[size_t(i)], 0.0f);
  std::vector<float> dst(static_cast<size_t>(n));
  const double cpu = bench::median_ms([&] { std::memcpy(dst.data(), x.data(), size_t(n) * 4); }, repeats);
  const double mb = 2.0 * n * 4 / 1e6;
  bench::Table t{{"memory-bound case", "MB moved", "dpod ms", "dpod GB/s", "memcpy ms", "memcpy GB/s",
                  "dpod / memcpy speed", "wrong values"}};
  t.rows.push_back({"ReLU over 20 M floats (relu.comp)", bench::fmt(mb, 0), bench::fmt(gpu), bench::fmt(mb / gpu),
                    bench::fmt(cpu), bench::fmt(mb / cpu), bench::fmt(cpu / gpu, 3), std::to_string(wrong)});
  std::printf("\n");
  t.print();
}

// --model NET.dpod: any network file (an imported encoder, say) at its own input size and at --size.
std::vector<Row> model_rows(vk::Device& dev, const cli::Args& a, int repeats) {
  const net::Description d = net::load(a.str("model"));
  const auto& shape = d.layers.at(0).params.at("shape");
  std::vector<std::pair<int, int>> sizes{{shape.at(3).get<int>(), shape.at(2).get<int>()}};
  int w = 0, h = 0;
  if (a.has("size") && std::sscanf(a.str("size").c_str(), "%dx%d", &w, &h) != 2)
    throw cli::UsageError("--size expects WxH");
  if (w > 0 && h > 0) sizes.emplace_back(w, h);
  std::vector<Row> rows;
  for (auto [sw, sh] : sizes) {
    net::Description at = d;
    at.layers[0].params["shape"] = {-1, 3, sh, sw};
    rows.push_back(bench_network(
        dev, at, d.name + " forward 1x3x" + std::to_string(sh) + "x" + std::to_string(sw), sh, sw, repeats));
  }
  return rows;
}

// The cases --only chooses (all without it).
std::vector<Row> bench_rows(vk::Device& dev, const cli::Args& a, const std::string& only, int repeats) {
  std::vector<Row> rows;
  if (only.empty() || only == "conv3")
    rows.push_back(bench_conv(dev, "conv 3x3 64->64 @160x120", 64, 64, 3, 120, 160, repeats));
  if (only.empty() || only == "conv1")
    rows.push_back(bench_conv(dev, "conv 1x1 64->256 @320x240", 64, 256, 1, 240, 320, repeats));
  if (only.empty() || only == "depthwise")
    for (int stride : {1, 2})
      for (bool own : {true, false}) rows.push_back(bench_depthwise(dev, own, 96, 120, 160, stride, repeats));
  if (only.empty() || only == "gemm") rows.push_back(bench_gemm(dev, 1024, repeats));
  if (only.empty() || only == "resnet") rows.push_back(bench_resnet(dev, repeats));
  for (const std::string preset : {"small", "paper"}) {
    if (!only.empty() && only != "dpod-" + preset) continue;
    auto cfg = net::DpodNetConfig::from_preset(preset, 8);
    rows.push_back(bench_network(dev, net::dpod_network(cfg), "DPOD " + preset + " forward 1x3x240x320", 240,
                                 320, repeats));
  }
  if (a.has("model") && (only.empty() || only == "model"))
    for (Row& r : model_rows(dev, a, repeats)) rows.push_back(std::move(r));
  return rows;
}

// The table of `rows` (none: no table); returns them as JSON.
nlohmann::json print_rows(const std::vector<Row>& rows) {
  bench::Table t{{"case", "GFLOP", "dpod ms", "dpod GFLOP/s", "Eigen ms", "Eigen GFLOP/s",
                  "ratio (Eigen/dpod)", "max rel diff"}};
  nlohmann::json j = nlohmann::json::array();
  for (const auto& r : rows) {
    t.rows.push_back({r.name, bench::fmt(r.flops / 1e9, 3), bench::fmt(r.dpod_ms),
                      bench::fmt(r.flops / r.dpod_ms / 1e6, 1), bench::fmt(r.cpu_ms),
                      bench::fmt(r.flops / r.cpu_ms / 1e6, 1), bench::fmt(r.cpu_ms / r.dpod_ms, 3),
                      bench::fmt(r.diff * 1e6, 2) + "e-6"});
    j.push_back({{"case", r.name},
                 {"gflop", r.flops / 1e9},
                 {"dpod_ms", r.dpod_ms},
                 {"eigen_ms", r.cpu_ms},
                 {"ratio", r.cpu_ms / r.dpod_ms},
                 {"max_rel_diff", r.diff}});
  }
  if (!rows.empty()) t.print();
  return j;
}

int run_bench_ops(const cli::Args& a) {
  a.allow_only({"device", "repeats", "threads", "only", "json", "model", "size"}, {"profile"});
  const int repeats = static_cast<int>(a.integer("repeats", 5));
  const int threads = static_cast<int>(a.integer("threads", 2));
  if (repeats < 1 || threads < 1) throw cli::UsageError("--repeats and --threads must be >= 1");
  Eigen::setNbThreads(threads);
  vk::Device dev(a.str("device"));
  const std::string only = a.str("only");
  std::printf("device: %s (%s); CPU baseline: Eigen %d.%d.%d, %d threads; median of %d runs\n\n",
              dev.info().name.c_str(), dev.info().type.c_str(), EIGEN_WORLD_VERSION, EIGEN_MAJOR_VERSION,
              EIGEN_MINOR_VERSION, threads, repeats);
  const nlohmann::json j = print_rows(bench_rows(dev, a, only, repeats));
  if (only.empty() || only == "memory") print_memory_bound(dev, repeats);
  if (a.has("profile")) print_profile(dev);
  if (a.has("json")) {
    std::ofstream f(a.required("json"));
    f << nlohmann::json{{"device", dev.info().name}, {"rows", j}}.dump(2) << "\n";
  }
  return 0;
}

}  // namespace

DPOD_COMMAND("bench ops",
             "[--device D] [--repeats N] [--threads T] [--only "
             "conv3|conv1|depthwise|gemm|resnet|dpod-small|dpod-paper|model|memory] [--model NET.dpod "
             "[--size WxH]] [--profile] [--json FILE]",
             "Layer and ResNet-18 speed on the Vulkan device against Eigen on the CPU", run_bench_ops);
