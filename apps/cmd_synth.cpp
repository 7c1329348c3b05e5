// dpod synth: writes synthetic training samples (image, mask, (u, v) target) as PNGs to look at, and prints
// the generator's throughput; dpod bench synth times next_batch alone.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "bench_util.h"
#include "cli.h"
#include "pipeline/synthetic.h"

namespace fs = std::filesystem;
using namespace dpod;

namespace {

bool is_model_file(const fs::path& p) {
  std::string e = p.extension().string();
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return e == ".ply" || e == ".gltf" || e == ".glb";
}

// --models: a folder (every model file in it, sorted: a BOP models/ folder gives obj ids in order) or a
// comma-separated list of files; positional arguments add more files.
std::vector<std::string> model_files(const cli::Args& a) {
  std::vector<std::string> files;
  std::stringstream list(a.required("models"));
  for (std::string item; std::getline(list, item, ',');) {
    if (item.empty()) continue;
    if (fs::is_directory(item)) {
      std::vector<std::string> in_dir;
      for (const auto& e : fs::directory_iterator(item))
        if (e.is_regular_file() && is_model_file(e.path())) in_dir.push_back(e.path().string());
      std::sort(in_dir.begin(), in_dir.end());
      files.insert(files.end(), in_dir.begin(), in_dir.end());
    } else {
      files.push_back(item);
    }
  }
  for (const auto& p : a.positional()) files.push_back(p);
  if (files.empty()) throw cli::UsageError("--models names no model files");
  if (files.size() > 255) throw cli::UsageError("at most 255 object classes");
  return files;
}

render::SynthConfig config_from(const cli::Args& a) {
  render::SynthConfig c;
  const std::string size = a.str("size", "320x240");
  if (std::sscanf(size.c_str(), "%dx%d", &c.width, &c.height) != 2 || c.width <= 0 || c.height <= 0)
    throw cli::UsageError("--size wants WxH, got " + size);
  if (a.has("view-scale")) {
    const double s = a.number("view-scale", 1);
    if (!(s >= 0.25 && s <= 8)) throw cli::UsageError("--view-scale expects 0.25..8");
    c.K = render::linemod_window_K(c.width, c.height, s);
  }
  if (a.has("fill")) {  // object crops (the zoom stage's training images)
    if (std::sscanf(a.str("fill").c_str(), "%f:%f", &c.min_fill, &c.max_fill) != 2 || !(c.min_fill > 0) ||
        !(c.max_fill >= c.min_fill) || c.max_fill > 2)
      throw cli::UsageError("--fill expects MIN:MAX with 0 < MIN <= MAX <= 2, got '" + a.str("fill") + "'");
    if (a.has("view-scale")) throw cli::UsageError("--fill and --view-scale exclude each other");
  }
  c.backgrounds = a.str("backgrounds");
  c.min_objects = int(a.integer("min-objects", c.min_objects));
  c.max_objects = int(a.integer("max-objects", c.max_objects));
  c.min_distance = float(a.number("min-distance", c.min_distance));
  c.max_distance = float(a.number("max-distance", c.max_distance));
  c.background_shapes = int(a.integer("shapes", c.background_shapes));
  c.max_distractors = int(a.integer("distractors", c.max_distractors));
  c.occluders = a.str("occluders");
  c.max_occluders = int(a.integer("max-occluders", c.occluders.empty() ? 0 : 3));
  c.scale_jitter = float(a.number("scale-jitter", 0));
  c.hue = float(a.number("hue", 0));
  c.blur = float(a.number("blur", 0));
  c.motion_blur = float(a.number("motion-blur", 0));
  return c;
}

struct Setup {
  vk::Device device;
  render::Renderer renderer;
  std::vector<render::SynthObject> objects;
  std::vector<std::string> names;
  std::vector<render::SynthObject> distractors;  // with --distractors N > 0
  Setup(const cli::Args& a) : device(a.str("device")), renderer(device) {
    if (a.integer("distractors", 0) > 0) distractors = render::make_distractors(renderer);
    const auto projection = render::parse_projection(a.str("projection", "auto"));
    for (const auto& f : model_files(a)) {
      const render::CorrespondenceModel cm =
          render::make_correspondence_model(render::load_model(f), projection);
      objects.push_back(render::make_synth_object(renderer, cm, uint16_t(objects.size() + 1)));
      names.push_back(fs::path(f).filename().string());
    }
  }
};

const std::vector<std::string> kCommonOptions = {
    "models",     "size",   "backgrounds", "min-objects", "max-objects", "min-distance", "max-distance",
    "projection", "device", "seed",        "batch",       "shapes",      "distractors",
    "occluders",  "max-occluders", "scale-jitter", "hue", "blur", "motion-blur", "view-scale", "fill"};

// Sample `k` of a downloaded batch as pictures: the image (BGR for imwrite), the mask with a colour per
// class and the (u, v) map.
struct SamplePictures {
  cv::Mat rgb, mask, uv;
};

// A distinct colour per class from a golden-angle hue walk; black = background.
cv::Vec3b class_colour(int cls) {
  if (!cls) return cv::Vec3b(0, 0, 0);
  cv::Mat hsv(1, 1, CV_8UC3, cv::Scalar((cls * 47) % 180, 220, 255)), bgr;
  cv::cvtColor(hsv, bgr, cv::COLOR_HSV2BGR);
  return bgr.at<cv::Vec3b>(0, 0);
}

SamplePictures sample_pictures(const std::vector<float>& img, const std::vector<float>& mask,
                               const std::vector<float>& u, const std::vector<float>& v, int k, int W,
                               int H) {
  const int P = W * H;
  SamplePictures s{cv::Mat(H, W, CV_8UC3), cv::Mat(H, W, CV_8UC3), cv::Mat(H, W, CV_8UC3)};
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const int i = y * W + x;
      cv::Vec3b& c = s.rgb.at<cv::Vec3b>(y, x);
      for (int ch = 0; ch < 3; ++ch)  // stored BGR for imwrite
        c[2 - ch] = cv::saturate_cast<uint8_t>(img[(k * 3 + ch) * P + i] * 255.f + 0.5f);
      const int cls = int(mask[k * P + i]);
      s.mask.at<cv::Vec3b>(y, x) = class_colour(cls);
      // u in red, v in green, blue marks the object so that class (0, 0) still shows.
      s.uv.at<cv::Vec3b>(y, x) =
          cls ? cv::Vec3b(64, uint8_t(v[k * P + i]), uint8_t(u[k * P + i])) : cv::Vec3b(0, 0, 0);
    }
  return s;
}

// NNNNNN_image.png, NNNNNN_mask.png and NNNNNN_uv.png in `out`.
void write_sample(const fs::path& out, int index, const SamplePictures& p) {
  char name[32];
  std::snprintf(name, sizeof name, "%06d", index);
  cv::imwrite((out / (std::string(name) + "_image.png")).string(), p.rgb);
  cv::imwrite((out / (std::string(name) + "_mask.png")).string(), p.mask);
  cv::imwrite((out / (std::string(name) + "_uv.png")).string(), p.uv);
}

// `count` samples from `gen` in batches of `batch` written to `out`, with sheet.png (rows image | mask |
// uv of the first 8); prints the generator's throughput.
void write_samples(render::SyntheticGenerator& gen, const fs::path& out, int count, int batch) {
  const int W = gen.config().width, H = gen.config().height;
  double gen_ms = 0, render_ms = 0;
  int done = 0;
  std::vector<cv::Mat> sheet;  // rows image | mask | uv of the first samples, for one look
  while (done < count) {
    const int B = std::min(batch, count - done);
    const auto t0 = std::chrono::steady_clock::now();
    render::SynthBatch b = gen.next_batch(B);
    gen_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    render_ms += b.render_ms;
    const auto img = b.image.download(), mask = b.mask.download(), u = b.u.download(), v = b.v.download();
    for (int k = 0; k < B; ++k, ++done) {
      const SamplePictures p = sample_pictures(img, mask, u, v, k, W, H);
      write_sample(out, done, p);
      if (sheet.size() < 8) {
        cv::Mat row;
        cv::hconcat(std::vector<cv::Mat>{p.rgb, p.mask, p.uv}, row);
        sheet.push_back(row);
      }
    }
  }
  if (!sheet.empty()) {
    cv::Mat all;
    cv::vconcat(sheet, all);
    cv::imwrite((out / "sheet.png").string(), all);
  }
  std::printf(
      "%d samples %dx%d to %s (sheet.png: the first %zu); next_batch(%d): %.1f images/s (render "
      "passes %.0f%% of it)\n",
      count, W, H, out.string().c_str(), sheet.size(), batch, count / (gen_ms * 1e-3),
      100 * render_ms / gen_ms);
}

int run_synth(const cli::Args& a) {
  std::vector<std::string> known = kCommonOptions;
  known.insert(known.end(), {"out", "count"});
  a.allow_only(known);
  const fs::path out = a.required("out");
  const int count = int(a.integer("count", 16)), batch = int(a.integer("batch", 8));
  Setup s(a);
  render::SyntheticGenerator gen(s.device, s.renderer, s.objects, config_from(a),
                                 uint64_t(a.integer("seed", 0)), s.distractors);
  for (size_t i = 0; i < s.names.size(); ++i) std::printf("class %zu: %s\n", i + 1, s.names[i].c_str());
  fs::create_directories(out);
  write_samples(gen, out, count, batch);
  return 0;
}

}  // namespace

DPOD_COMMAND(
    "synth",
    "--models DIR|FILES --out DIR [--count N] [--seed S] [--size WxH] [--backgrounds DIR] "
    "[--batch B] [--min-objects N] [--max-objects N] [--min-distance MM] [--max-distance MM] "
    "[--distractors N] [--occluders DIR [--max-occluders 3]] [--scale-jitter S] [--hue H] [--blur P] "
    "[--motion-blur P] [--view-scale S | --fill MIN:MAX] [--projection P] [--device D]",
    "Write synthetic training samples (image, mask, uv PNGs) and print the generator's images/s", run_synth);

DPOD_COMMAND("bench synth",
             "--models DIR|FILES [--batch B] [--repeats N] [--size WxH] [--backgrounds DIR] [--device D]",
             "Benchmark the synthetic data generator: images/s of next_batch(B) and where the time goes",
             [](const cli::Args& a) {
               std::vector<std::string> known = kCommonOptions;
               known.push_back("repeats");
               a.allow_only(known);
               const int batch = int(a.integer("batch", 8)), repeats = int(a.integer("repeats", 5));
               Setup s(a);
               render::SyntheticGenerator gen(s.device, s.renderer, s.objects, config_from(a),
                                              uint64_t(a.integer("seed", 0)), s.distractors);
               double sample = 0, render = 0, composite = 0;
               int runs = 0, warm = 0;
               const double ms = bench::median_ms(
                   [&] {
                     render::SynthBatch b = gen.next_batch(batch);
                     if (warm++ == 0) return;  // the warm-up run also compiles the pipelines
                     sample += b.sample_ms, render += b.render_ms, composite += b.composite_ms, ++runs;
                   },
                   repeats);
               char buf[5][32];
               std::snprintf(buf[0], 32, "%dx%d", gen.config().width, gen.config().height);
               std::snprintf(buf[1], 32, "%.1f", ms);
               std::snprintf(buf[2], 32, "%.1f", batch / (ms * 1e-3));
               std::snprintf(buf[3], 32, "%.0f / %.0f / %.0f", sample / runs, render / runs,
                             composite / runs);
               bench::Table t;
               t.header = {"objects",
                           "size",
                           "batch",
                           "backgrounds",
                           "ms/batch (median)",
                           "images/s",
                           "sample / render / composite ms (mean)"};
               t.rows.push_back({std::to_string(s.objects.size()), buf[0], std::to_string(batch),
                                 gen.config().backgrounds.empty() ? "procedural" : "folder", buf[1], buf[2],
                                 buf[3]});
               t.print();
               std::printf("device: %s\n", s.device.info().name.c_str());
               return 0;
             });
