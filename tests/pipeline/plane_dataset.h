// A small BOP dataset written from renders with known poses (tests of the real-image training data of the
// refiner and the detector): five 160 x 120 images of a plane (obj 3) in scene 1, each also listing an obj 4
// (not rendered, no model file) at 800 mm; image 4's plane is marked barely visible (visib_fract 0.2).
#pragma once
#include <unistd.h>
#include <Eigen/Geometry>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "pipeline/refiner_bop_data.h"
#include "renderer/renderer.h"
#include "support/test_meshes.h"

namespace dpod::render::test {

namespace fs = std::filesystem;

inline constexpr int kW = 160, kH = 120;

inline Camera small_camera() {
  Camera c;
  c.fx = 280, c.fy = 282, c.cx = 81.5, c.cy = 58.25, c.width = kW, c.height = kH;
  return c;
}

inline nlohmann::json row_major(const Eigen::Matrix3d& M) {
  nlohmann::json j = nlohmann::json::array();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) j.push_back(M(r, c));
  return j;
}

// A BOP dataset of five images of the plane (obj 3) at known poses over a grey background, in scene 1 of
// `split` (BOP's test/ by default), as `ext` files (.png; .jpg as BOP's PBR renders); each image also lists
// an obj 4 (not rendered) and image 4's plane is marked barely visible.
struct PlaneDataset {
  vk::Device& dev = test::device();
  Renderer renderer{dev};
  Mesh mesh = test::plane(80.f, 6);
  fs::path dir = fs::temp_directory_path() / ("dpod_bop_planes_" + std::to_string(::getpid()));
  std::vector<Pose> poses;
  std::vector<cv::Mat> bgr;

  fs::path scene;

  explicit PlaneDataset(const std::string& split = "test", const std::string& ext = ".png") {
    fs::remove_all(dir);
    scene = dir / split / "000001";
    fs::create_directories(scene / "rgb");
    const Camera cam = small_camera();
    nlohmann::json gt, info, cams;
    auto gpu = renderer.upload(mesh);
    for (int i = 0; i < 5; ++i) {
      Pose p;
      p.R = (Eigen::AngleAxisd(0.3 * i - 0.5, Eigen::Vector3d::UnitY()) *
             Eigen::AngleAxisd(0.2 * i + 0.3, Eigen::Vector3d::UnitX()))
                .toRotationMatrix();
      p.t = Eigen::Vector3d(-20 + 10 * i, 8 - 4 * i, 420 + 15 * i);
      poses.push_back(p);
      Object o;
      o.mesh = gpu;
      o.R = p.R, o.t = p.t;
      RenderOptions opt;
      opt.shading.background = Eigen::Vector3f(0.45f, 0.5f, 0.55f);
      const Frame f = renderer.render(cam, {o}, opt);
      cv::Mat b;
      cv::cvtColor(f.rgb, b, cv::COLOR_RGB2BGR);
      bgr.push_back(b);
      const int im_id = 10 + 7 * i;  // not consecutive, as LM-O's
      char name[16];
      std::snprintf(name, sizeof name, "%06d%s", im_id, ext.c_str());
      cv::imwrite((scene / "rgb" / name).string(), b);
      const std::string key = std::to_string(im_id);
      gt[key] = {{{"obj_id", 3}, {"cam_R_m2c", row_major(p.R)}, {"cam_t_m2c", {p.t.x(), p.t.y(), p.t.z()}}},
                 {{"obj_id", 4}, {"cam_R_m2c", row_major(p.R)}, {"cam_t_m2c", {0, 0, 800}}}};
      const nlohmann::json box = {10, 10, 40, 40};
      info[key] = {{{"bbox_obj", box}, {"bbox_visib", box}, {"visib_fract", i == 4 ? 0.2 : 0.9}},
                   {{"bbox_obj", box}, {"bbox_visib", box}, {"visib_fract", 1.0}}};
      cams[key] = {{"cam_K", row_major(cam.K())}, {"depth_scale", 1.0}};
    }
    std::ofstream(scene / "scene_gt.json") << gt.dump();
    std::ofstream(scene / "scene_gt_info.json") << info.dump();
    std::ofstream(scene / "scene_camera.json") << cams.dump();
    std::ofstream(dir / "camera.json")
        << nlohmann::json{{"fx", cam.fx}, {"fy", cam.fy}, {"cx", cam.cx},      {"cy", cam.cy},
                          {"width", kW},  {"height", kH}, {"depth_scale", 1.0}}
               .dump();
  }
  ~PlaneDataset() { fs::remove_all(dir); }

  BopTrainingSource source() const {
    BopTrainingSource s;
    s.dataset = dir.string();
    s.jitter = false;
    return s;
  }
  // Which of the five images (by pose) an item's GT pose is.
  int image_of(const Eigen::Matrix3d& R, const Eigen::Vector3d& t) const {
    for (size_t i = 0; i < poses.size(); ++i)
      if ((poses[i].R - R).norm() < 1e-9 && (poses[i].t - t).norm() < 1e-9) return int(i);
    return -1;
  }
};

}  // namespace dpod::render::test
