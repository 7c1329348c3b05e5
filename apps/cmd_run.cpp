// dpod run: any dpod network file (an imported ONNX classifier, say) over images: centre crop, bilinear
// resize, the recorded input convention (pipeline/image_input.h), then the K largest values of the first
// output per image, as "INDEX VALUE" lines under the file name.
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>

#include "cli.h"
#include "pipeline/image_input.h"
#include "runtime/device.h"
#include "runtime/network.h"

namespace {
using namespace dpod;
namespace fs = std::filesystem;

std::vector<std::string> image_files(const std::string& path) {
  if (!fs::exists(path)) throw std::runtime_error("no such file or folder: " + path);
  if (!fs::is_directory(path)) return {path};
  std::vector<std::string> files;
  for (const auto& e : fs::directory_iterator(path)) {
    std::string ext = e.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
    if (e.is_regular_file() &&
        (ext == ".jpg" || ext == ".jpeg" || ext == ".png" || ext == ".bmp" || ext == ".tif"))
      files.push_back(e.path().string());
  }
  std::sort(files.begin(), files.end());
  if (files.empty()) throw std::runtime_error("no images in " + path);
  return files;
}

int run_network(const cli::Args& a) {
  a.allow_only({"image", "crop", "top", "batch", "device"});
  if (a.positional().size() != 1)
    throw cli::UsageError("give one network file: dpod run NET.dpod --image FILE|DIR");
  const double crop = a.number("crop", 1.0);
  const int top = int(a.integer("top", 5)), batch = int(a.integer("batch", 8));
  if (!(crop > 0 && crop <= 1)) throw cli::UsageError("--crop expects a fraction in (0, 1]");
  if (top < 1 || batch < 1) throw cli::UsageError("--top and --batch must be at least 1");
  const std::vector<std::string> files = image_files(a.required("image"));
  vk::Device dev(a.str("device"));
  net::Network network = net::Network::load(dev, a.positional()[0]);
  const auto& shape = network.description().layers.at(0).params.at("shape");
  const int H = shape.at(2).get<int>(), W = shape.at(3).get<int>();
  if (H <= 0 || W <= 0) throw std::runtime_error(a.positional()[0] + ": the network has no fixed input size");
  if (shape.at(1).get<int>() != 3)
    throw std::runtime_error(a.positional()[0] + ": the network's input has " + shape.at(1).dump() +
                             " channels, not 3 (an image)");
  const net::InputConvention conv = net::InputConvention::of(network.description());
  int failed = 0;
  for (size_t first = 0; first < files.size(); first += batch) {
    std::vector<float> data;
    std::vector<std::string> names;
    for (size_t i = first; i < std::min(files.size(), first + batch); ++i) {
      cv::Mat bgr = cv::imread(files[i], cv::IMREAD_COLOR);
      if (bgr.empty()) {
        std::fprintf(stderr, "%s: cannot read the image, skipped\n", files[i].c_str());
        ++failed;
        continue;
      }
      render::network_input(bgr, conv, W, H, crop, data);
      names.push_back(files[i]);
    }
    if (names.empty()) continue;
    vk::Tensor input(dev, {int64_t(names.size()), 3, H, W});
    input.upload(data);
    const std::vector<float> out = network.forward(input)[0]->download();
    const int per = int(out.size() / names.size());
    for (size_t n = 0; n < names.size(); ++n) {
      std::printf("%s\n", fs::path(names[n]).filename().c_str());
      for (int k : render::top_k(out.data() + n * per, per, top))
        std::printf("%d %.6g\n", k, out[n * per + k]);
    }
  }
  return failed ? 1 : 0;
}
}  // namespace

DPOD_COMMAND("run", "NET.dpod --image FILE|DIR [--crop F] [--top K] [--batch B] [--device D]",
             "Run a network file over images: the top K values of its first output per image", run_network);
