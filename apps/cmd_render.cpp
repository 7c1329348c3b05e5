// dpod render: renders one BOP test image's GT objects (RGB, depth, instance mask, (u, v) map) and an overlay
// on the real photo, as PNGs, to look at what the renderer and the correspondence code produce.
#include <cstdio>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "cli.h"
#include "pose/bop_io.h"
#include "pipeline/bop_eval.h"
#include "renderer/bop_scene.h"
#include "train_loop.h"

namespace fs = std::filesystem;
using namespace dpod;

namespace {

void save_rgb(const fs::path& out, const std::string& name, const cv::Mat& rgb) {
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);  // OpenCV writes BGR
  cv::imwrite((out / name).string(), bgr);
}

// instances.png (a colour per instance) and uv.png ((u, v) as red and green) of the render.
void save_instances_and_uv(const fs::path& out, const render::Frame& f) {
  cv::Mat inst(f.rgb.size(), CV_8UC3, cv::Scalar(0, 0, 0)), uv(f.rgb.size(), CV_8UC3, cv::Scalar(0, 0, 0));
  for (int y = 0; y < inst.rows; ++y)
    for (int x = 0; x < inst.cols; ++x) {
      const int k = f.instance_id.at<uint16_t>(y, x);
      if (!k) continue;
      // A distinct colour per instance from a golden-angle hue walk.
      cv::Mat hsv(1, 1, CV_8UC3, cv::Scalar((k * 47) % 180, 220, 255)), rgb;
      cv::cvtColor(hsv, rgb, cv::COLOR_HSV2RGB);
      inst.at<cv::Vec3b>(y, x) = rgb.at<cv::Vec3b>(0, 0);
      const cv::Vec2b c = f.uv.at<cv::Vec2b>(y, x);
      uv.at<cv::Vec3b>(y, x) = cv::Vec3b(c[0], c[1], 0);
    }
  save_rgb(out, "instances.png", inst);
  save_rgb(out, "uv.png", uv);
}

// overlay.png: the render blended into the photo (RGB), each of the `instances` outlined.
void save_overlay(const fs::path& out, cv::Mat photo, const render::Frame& f, size_t instances) {
  cv::cvtColor(photo, photo, cv::COLOR_BGR2RGB);
  cv::Mat overlay = photo.clone();
  cv::Mat fg = f.instance_id != 0;
  cv::addWeighted(photo, 0.45, f.rgb, 0.55, 0, overlay);
  photo.copyTo(overlay, ~fg);
  // Outline each instance's visible region on the photo.
  for (size_t i = 0; i < instances; ++i) {
    std::vector<std::vector<cv::Point>> contours;
    cv::findContours(cv::Mat(f.instance_id == int(i + 1)), contours, cv::RETR_EXTERNAL,
                     cv::CHAIN_APPROX_NONE);
    cv::drawContours(overlay, contours, -1, cv::Scalar(255, 255, 0), 1);
  }
  save_rgb(out, "overlay.png", overlay);
}

int run_render(const cli::Args& a) {
  a.allow_only({"dataset", "split", "image", "scene", "projection", "out", "device"});
  const fs::path dataset = a.required("dataset"), out = a.required("out");
  const int im_id = int(a.integer("image", -1)), scene = int(a.integer("scene", 2));
  const fs::path scene_dir = render::scene_path(dataset.string(), train_loop::split_option(a), scene);
  const auto gts = pose::read_scene_gt((scene_dir / "scene_gt.json").string());
  const auto cams = pose::read_scene_camera((scene_dir / "scene_camera.json").string());
  if (!gts.count(im_id) || !cams.count(im_id))
    throw std::runtime_error("image " + std::to_string(im_id) + " is not in " + scene_dir.string());
  const auto info = pose::read_camera((dataset / "camera.json").string());
  vk::Device dev(a.str("device"));
  render::Renderer renderer(dev);
  render::ModelCache models(renderer, (dataset / "models").string(),
                            render::parse_projection(a.str("projection", "spherical")));
  const render::Camera cam = render::Camera::from_K(cams.at(im_id).K, info.width, info.height);
  std::vector<render::Object> objs;
  const auto& list = gts.at(im_id);
  for (size_t i = 0; i < list.size(); ++i)
    objs.push_back(
        {models.gpu(list[i].obj_id), list[i].R, list[i].t, uint16_t(list[i].obj_id), uint16_t(i + 1)});
  render::Frame f = renderer.render(cam, objs);
  fs::create_directories(out);
  save_rgb(out, "rgb.png", f.rgb);
  cv::Mat depth16;
  f.depth.convertTo(depth16, CV_16U);  // BOP depth PNG convention: mm, 0 = none
  cv::imwrite((out / "depth.png").string(), depth16);
  save_instances_and_uv(out, f);
  const cv::Mat photo = cv::imread(render::image_path(scene_dir, im_id), cv::IMREAD_COLOR);
  if (!photo.empty()) save_overlay(out, photo, f, list.size());
  std::printf("image %d: %zu objects; wrote rgb.png depth.png instances.png uv.png%s to %s\n", im_id,
              list.size(), photo.empty() ? "" : " overlay.png", out.string().c_str());
  return 0;
}

}  // namespace

DPOD_COMMAND("render",
             "--dataset DIR [--split test] --image ID [--scene N] [--projection P] --out DIR [--device D]",
             "Render the GT objects of one BOP image: rgb, depth, instance mask, (u,v) map, overlay PNGs",
             run_render);
