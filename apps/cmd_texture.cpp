// dpod texture: builds a DPOD correspondence model for one object and writes it as glTF (the (u, v) code as
// vertex colours and as a class texture), plus a PNG preview: shaded and (u, v) renders from four canonical
// views and the 256x256 correspondence table.
#include <cstdio>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "cli.h"
#include "renderer/correspondence.h"
#include "renderer/renderer.h"

namespace fs = std::filesystem;
using namespace dpod;

namespace {

// (u, v, w) classes as colour: u red, v green, w blue; background grey so that class (0, 0) stays visible.
cv::Mat uv_picture(const render::Frame& f) {
  cv::Mat out(f.uv.size(), CV_8UC3, cv::Scalar(64, 64, 64));
  for (int y = 0; y < out.rows; ++y)
    for (int x = 0; x < out.cols; ++x)
      if (f.instance_id.at<uint16_t>(y, x)) {
        const cv::Vec2b uv = f.uv.at<cv::Vec2b>(y, x);
        out.at<cv::Vec3b>(y, x) = cv::Vec3b(uv[0], uv[1], f.w.at<uint8_t>(y, x));
      }
  return out;
}

void label(cv::Mat& img, const std::string& text) {
  cv::putText(img, text, {6, 18}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
}

// The four canonical views' camera: S x S pixels, the object (its diameter 1.15 of the width) at `dist`.
render::Camera preview_camera(const render::Mesh& mesh, int S, double dist) {
  render::Camera cam;
  cam.width = cam.height = S;
  cam.fx = cam.fy = S * dist / (1.15 * mesh.diameter);
  cam.cx = cam.cy = (S - 1) / 2.0;
  cam.near_mm = float(0.1 * mesh.diameter), cam.far_mm = float(10 * dist);
  return cam;
}

// The top row of `preview` (shaded renders) and the bottom row ((u, v) renders), front, left, back, top.
void draw_views(vk::Device& dev, const render::Mesh& mesh, const render::CorrespondenceModel& cm, int S,
                cv::Mat& preview) {
  render::Renderer renderer(dev);
  auto gpu = renderer.upload(cm.mesh);
  const double dist = 2.5 * mesh.diameter;
  const render::Camera cam = preview_camera(mesh, S, dist);
  const Eigen::Vector3d c = mesh.centre.cast<double>();
  const char* names[4] = {"front", "left", "back", "top"};
  const Eigen::Vector3d dirs[4] = {{0, -1, 0.5}, {1, 0, 0.5}, {0, 1, 0.5}, {0.05, 0.05, 1}};
  for (int v = 0; v < 4; ++v) {
    render::Pose p = render::look_at(c + dist * dirs[v].normalized(), c, Eigen::Vector3d::UnitZ());
    render::Frame f = renderer.render(cam, {render::Object{gpu, p.R, p.t, 1, 1}});
    cv::Mat rgb = f.rgb.clone(), uv = uv_picture(f);
    label(rgb, names[v]);
    label(uv, std::string("(u,v) ") + names[v]);
    rgb.copyTo(preview(cv::Rect(v * S, 0, S, S)));
    uv.copyTo(preview(cv::Rect(v * S, S, S, S)));
  }
}

// The correspondence table as RGB (uvw: the analytic class texture's first S x S).
cv::Mat table_picture(const render::CorrespondenceModel& cm, render::Projection proj, int S) {
  cv::Mat table = render::table_image(cm);
  if (proj == render::Projection::UVW) table = render::class_texture()(cv::Rect(0, 0, S, S)).clone();
  if (table.channels() == 4) cv::cvtColor(table, table, cv::COLOR_RGBA2RGB);
  return table;
}

// The right column of `preview`: the table and the class colours' legend.
void draw_table_and_legend(const cv::Mat& table, render::Projection proj, int S, cv::Mat& preview) {
  cv::Mat shown = table.clone();
  label(shown, proj == render::Projection::UVW ? "uvw: analytic" : "table xyz (row v, col u)");
  shown.copyTo(preview(cv::Rect(4 * S, 0, S, S)));
  cv::Mat legend = render::class_texture();
  cv::cvtColor(legend, legend, cv::COLOR_RGBA2RGB);
  label(legend, "class colours (u red, v green)");
  legend.copyTo(preview(cv::Rect(4 * S, S, S, S)));
}

void write_bgr(const fs::path& path, const cv::Mat& rgb) {
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);  // OpenCV writes BGR
  cv::imwrite(path.string(), bgr);
}

int run_texture(const cli::Args& a) {
  a.allow_only({"model", "projection", "out", "device"});
  const std::string model_path = a.required("model");
  const render::Projection proj = render::parse_projection(a.str("projection", "spherical"));
  const fs::path out = a.required("out");
  fs::create_directories(out);
  render::Mesh mesh = render::load_model(model_path);
  render::CorrespondenceModel cm = render::make_correspondence_model(mesh, proj);
  const std::string stem = fs::path(model_path).stem().string() + "_" + render::projection_name(proj);
  const fs::path gltf = out / (stem + ".gltf");
  render::write_correspondence_gltf(cm, gltf.string());

  vk::Device dev(a.str("device"));
  const int S = 256;
  cv::Mat preview(2 * S, 5 * S, CV_8UC3, cv::Scalar(0, 0, 0));
  draw_views(dev, mesh, cm, S, preview);
  const cv::Mat table = table_picture(cm, proj, S);
  draw_table_and_legend(table, proj, S, preview);
  const fs::path png = out / (stem + "_preview.png"), table_png = out / (stem + "_table.png");
  write_bgr(png, preview);
  write_bgr(table_png, table);
  std::printf("%s: %zu vertices (%zu after seam duplication), %zu triangles, diameter %.2f mm\n",
              model_path.c_str(), mesh.vertex_count(), cm.mesh.vertex_count(), mesh.triangle_count(),
              mesh.diameter);
  if (proj != render::Projection::UVW)
    std::printf("table: %zu of 65536 cells valid, %zu covered by several surface layers\n", cm.occupied_cells,
                cm.ambiguous_cells);
  std::printf("wrote %s, %s, %s\n", gltf.string().c_str(), png.string().c_str(), table_png.string().c_str());
  return 0;
}

}  // namespace

DPOD_COMMAND("texture", "--model FILE [--projection spherical|cylindrical|uvw] --out DIR [--device D]",
             "Build a DPOD correspondence model: glTF with the (u, v) code and a PNG preview", run_texture);
