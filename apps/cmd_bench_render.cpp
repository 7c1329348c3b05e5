// dpod bench render: renders per second and the split between drawing and reading back, per LM-O model, for
// a full 640x480 frame and a 128x128 crop around the object, all outputs (RGB, depth, ids, (u, v)) in one
// pass.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>

#include "cli.h"
#include "pose/bop_io.h"
#include "renderer/bop_scene.h"

namespace fs = std::filesystem;
using namespace dpod;

namespace {

double median(std::vector<double> v) {
  if (v.empty()) return -1;
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

std::string default_dataset() {
  for (const char* p : {"../shared/datasets/lmo", "../../shared/datasets/lmo"})
    if (fs::is_directory(p)) return p;
  return "";
}

// A real pose per object: its first GT pose in the first test scene, when there is one.
std::map<int, pose::GtPose> first_gt_poses(const std::string& dataset) {
  std::map<int, pose::GtPose> poses;
  const fs::path test = fs::path(dataset) / "test";
  if (fs::is_directory(test))
    for (const auto& d : fs::directory_iterator(test))
      if (fs::exists(d.path() / "scene_gt.json")) {
        for (const auto& [im, list] : pose::read_scene_gt((d.path() / "scene_gt.json").string()))
          for (const auto& g : list) poses.emplace(g.obj_id, g);
        break;
      }
  return poses;
}

// The obj ids of the dataset's models/obj_NNNNNN.ply, sorted.
std::vector<int> model_ids(const std::string& dataset) {
  std::vector<int> ids;
  for (const auto& f : fs::directory_iterator(fs::path(dataset) / "models")) {
    const std::string n = f.path().filename().string();
    if (n.rfind("obj_", 0) == 0 && f.path().extension() == ".ply") ids.push_back(std::stoi(n.substr(4, 6)));
  }
  std::sort(ids.begin(), ids.end());
  return ids;
}

// One row: `repeats` renders of `obj` through `cam` after a warm-up, medians.
void bench_row(render::Renderer& renderer, const render::Camera& cam, const render::Object& obj,
               int repeats) {
  const render::RenderOptions opt;   // rgb, depth, ids, uv
  renderer.render(cam, {obj}, opt);  // warm-up: targets, pipeline
  std::vector<double> wall, draw, readback;
  for (int r = 0; r < repeats; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    render::Frame f = renderer.render(cam, {obj}, opt);
    wall.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    draw.push_back(f.draw_ms);
    readback.push_back((f.copy_ms >= 0 ? f.copy_ms : 0) + f.host_ms);
  }
  const double w = median(wall);
  std::printf("%-6d %9zu %9s %11.1f %9.3f %12.3f %9.3f\n", int(obj.object_id), obj.mesh->triangles(),
              (std::to_string(cam.width) + "x" + std::to_string(cam.height)).c_str(), 1000.0 / w,
              median(draw), median(readback), w);
}

int run_bench_render(const cli::Args& a) {
  a.allow_only({"dataset", "repeats", "device"});
  const std::string dataset = a.str("dataset", default_dataset());
  if (dataset.empty()) throw cli::UsageError("no --dataset given and ../shared/datasets/lmo does not exist");
  const int repeats = int(std::max(1L, a.integer("repeats", 30)));
  vk::Device dev(a.str("device"));
  render::Renderer renderer(dev);
  render::ModelCache models(renderer, (fs::path(dataset) / "models").string(), render::Projection::Spherical);
  std::map<int, pose::GtPose> poses = first_gt_poses(dataset);
  const std::vector<int> ids = model_ids(dataset);
  std::printf("device: %s (%s); %d timed renders per row after a warm-up; outputs rgb+depth+ids+uv\n",
              dev.info().name.c_str(), dev.info().type.c_str(), repeats);
  std::printf("draw = GPU time of the render pass, readback = GPU copies + host conversion to cv::Mat\n");
  std::printf("%-6s %9s %9s %11s %9s %12s %9s\n", "obj", "triangles", "size", "renders/s", "draw ms",
              "readback ms", "total ms");
  for (int id : ids) {
    auto gpu = models.gpu(id);
    pose::GtPose g{id, Eigen::Matrix3d::Identity(), Eigen::Vector3d(0, 0, 800)};
    if (poses.count(id)) g = poses[id];
    render::Camera full;
    const Eigen::Vector3d c = full.K() * g.t;
    const int u = int(c.x() / c.z()), v = int(c.y() / c.z());
    for (const render::Camera& cam : {full, full.crop(u - 64, v - 64, 128, 128)})
      bench_row(renderer, cam, render::Object{gpu, g.R, g.t, uint16_t(id), 1}, repeats);
  }
  return 0;
}

}  // namespace

DPOD_COMMAND("bench render", "[--dataset DIR] [--repeats N] [--device D]",
             "Benchmark the renderer per LM-O model: 640x480 and 128x128, draw and readback times",
             run_bench_render);
