// The demo's scenes, shared by `dpod demo` and `dpod bench`: the bundled assets (model and objects), and
// rendered, cluttered scenes with known poses from the training generator with the model's own settings
// (size, distances, lights, backgrounds), from a seed training never used, with the objects kept apart
// enough that none is buried (SynthConfig::min_separation): they show the detector, not occlusion limits.
#pragma once
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <opencv2/core.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "pose/bop_io.h"
#include "pipeline/corr_eval.h"
#include "pipeline/detector.h"
#include "pipeline/refiner.h"
#include "pipeline/synthetic.h"

namespace dpod::demo {

constexpr uint64_t kSeedOffset = 7000003;  // default scenes: training seed + this (never trained on)
// RANSAC inlier threshold of the demo and the bench, in input pixels: one head pixel (the heads run at half
// resolution), looser than the pose block's 1 px default because the network's correspondences are coarser.
constexpr double kRansacThresholdPx = 2.0;

// The assets folder holding demo.dpod: $DPOD_ASSETS, ./assets, beside the executable's folder
// (build/../assets), or the source tree the executable was built from.
inline std::filesystem::path find_assets() {
  namespace fs = std::filesystem;
  std::vector<fs::path> candidates;
  if (const char* env = std::getenv("DPOD_ASSETS")) candidates.emplace_back(env);
  candidates.emplace_back("assets");
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) candidates.push_back(exe.parent_path().parent_path() / "assets");
#ifdef DPOD_SOURCE_DIR
  candidates.push_back(fs::path(DPOD_SOURCE_DIR) / "assets");
#endif
  for (const auto& c : candidates)
    if (fs::is_regular_file(c / "demo.dpod")) return c;
  throw std::runtime_error(
      "no assets/demo.dpod found (looked in $DPOD_ASSETS, ./assets, next to the executable and in the source "
      "tree): run from the repository root or set DPOD_ASSETS");
}

// RGB [0, 1] planar image n of a batch tensor's download as 8-bit BGR.
inline cv::Mat batch_image_bgr(const std::vector<float>& chw, int n, int W, int H) {
  cv::Mat bgr(H, W, CV_8UC3);
  const size_t plane = size_t(W) * H, base = size_t(n) * 3 * plane;
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const size_t i = size_t(y) * W + x;
      auto q = [&](int c) { return cv::saturate_cast<uint8_t>(chw[base + c * plane + i] * 255.0f + 0.5f); };
      bgr.at<cv::Vec3b>(y, x) = cv::Vec3b(q(2), q(1), q(0));
    }
  return bgr;
}

struct Scene {
  cv::Mat bgr;
  Eigen::Matrix3d K;
  render::Camera camera;                         // the render's camera (K and size)
  std::vector<render::SynthInstance> instances;  // object index into the model's objects, GT pose
  double render_ms = 0;                          // render, composite and download
};

class SceneSource {
 public:
  // objects_dir: where the model's object files are (empty: the paths recorded at training).
  SceneSource(vk::Device& dev, const render::DetectorModel& model, const std::string& objects_dir,
              uint64_t seed)
      : renderer_(dev), synth_(render::synth_objects_of(renderer_, model, objects_dir, &models_)) {
    render::SynthConfig sc = render::training_synth_config(model);
    sc.min_separation = 0.8f;
    sc.scale_jitter = 0, sc.max_occluders = 0;  // the true poses must hold for the image (no host warp)
    sc.min_objects = sc.max_objects = std::min<int>(3, int(model.objects.size()));  // 4 do not fit apart
    gen_ = std::make_unique<render::SyntheticGenerator>(dev, renderer_, synth_, sc, seed);
  }
  Scene next() {
    const auto t0 = std::chrono::steady_clock::now();
    render::SynthBatch b = gen_->next_batch(1);
    Scene s;
    s.bgr = batch_image_bgr(b.image.download(), 0, gen_->config().width, gen_->config().height);
    s.K = b.camera.K();
    s.camera = b.camera;
    s.instances = b.info[0].instances;
    s.render_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    return s;
  }
  // The correspondence model (mesh with the model's points, mm) of object index i.
  const render::CorrespondenceModel& object_model(int i) const { return models_[size_t(i)]; }
  render::Renderer& renderer() { return renderer_; }
  // The scene's objects for the renderer (class id as object id, instance id = index + 1).
  std::vector<render::Object> render_objects(const Scene& s) const {
    std::vector<render::Object> out;
    for (size_t k = 0; k < s.instances.size(); ++k) {
      const auto& in = s.instances[k];
      out.push_back({synth_[size_t(in.object)].mesh, in.R, in.t, in.class_id, uint16_t(k + 1)});
    }
    return out;
  }

 private:
  render::Renderer renderer_;
  std::vector<render::CorrespondenceModel> models_;
  std::vector<render::SynthObject> synth_;
  std::unique_ptr<render::SyntheticGenerator> gen_;
};

}  // namespace dpod::demo
