// The video test's two halves (tests/video_track.sh):
//   render_video make OBJECTS_DIR OUT.avi GT.jsonl FRAMES
//     renders two of the demo objects moving along a known trajectory (turning and drifting, 450-560 mm away)
//     over a fixed cluttered background at 160 x 128 with LineMOD's camera scaled (what dpod synth gives),
//     into an MJPG video, and writes their poses per frame, one JSON line each.
//   render_video count VIDEO  prints how many frames OpenCV reads from it.
//   render_video score OBJECTS_DIR GT.jsonl RUN.jsonl [RUN.jsonl...]
//     prints per frame each run's ADD (mm) of each object's most confident detection and a summary line per
//     run: frames, the share of object-frames correct at 10% of the diameter and the mean ADD (a missed
//     object counts 1000 mm). Frames per second are in each run's own summary line (stderr).
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "pose/metrics.h"
#include "renderer/renderer.h"

using namespace dpod;

namespace {

const int kW = 160, kH = 128;
Eigen::Matrix3d linemod_K() {
  Eigen::Matrix3d K;
  K << 572.4114 * kW / 640, 0, 325.2611 * kW / 640, 0, 573.57043 * kH / 480, 242.04899 * kH / 480, 0, 0, 1;
  return K;
}

struct Mover {
  int obj_id;
  Eigen::Vector3d eye;  // viewing direction at frame 0 (model frame)
  Eigen::Vector3d t0, t1;
  double turn_deg;  // per frame, about the model's z axis
};
const Mover kMovers[] = {{1, {0.55, 0.45, 0.7}, {-95, 0, 520}, {-70, 12, 470}, 1.5},
                         {3, {-0.6, 0.3, 0.75}, {85, -8, 490}, {105, 6, 560}, -1.0}};

render::Pose pose_at(const Mover& m, int frame, int frames) {
  const double s = frames > 1 ? double(frame) / (frames - 1) : 0;
  render::Pose p =
      render::look_at(m.eye.normalized() * 500, Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitZ());
  const double a = m.turn_deg * frame * M_PI / 180;
  Eigen::Matrix3d Rz;
  Rz << std::cos(a), -std::sin(a), 0, std::sin(a), std::cos(a), 0, 0, 0, 1;
  p.R = p.R * Rz;
  p.t = m.t0 + s * (m.t1 - m.t0);
  return p;
}

std::string model_file(const std::string& dir, int obj_id) {
  char name[32];
  std::snprintf(name, sizeof name, "/obj_%06d.gltf", obj_id);
  return dir + name;
}

int make(const std::string& objects, const std::string& video, const std::string& gt_path, int frames) {
  vk::Device dev;
  render::Renderer renderer(dev);
  std::map<int, std::shared_ptr<render::GpuMesh>> meshes;
  for (const Mover& m : kMovers)
    meshes[m.obj_id] = renderer.upload(render::load_model(model_file(objects, m.obj_id)));
  cv::theRNG().state = 17;
  cv::Mat coarse(5, 6, CV_8UC3), background;
  cv::randu(coarse, 0, 255);
  cv::resize(coarse, background, {kW, kH}, 0, 0, cv::INTER_LINEAR);
  background.convertTo(background, CV_32FC3);
  cv::VideoWriter writer(video, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 30, {kW, kH});
  if (!writer.isOpened()) throw std::runtime_error("cannot write " + video);
  std::ofstream gt(gt_path);
  const render::Camera camera = render::Camera::from_K(linemod_K(), kW, kH);
  for (int f = 0; f < frames; ++f) {
    std::vector<render::Object> objs;
    nlohmann::json line = {{"frame", f}, {"objects", nlohmann::json::array()}};
    for (const Mover& m : kMovers) {
      const render::Pose p = pose_at(m, f, frames);
      objs.push_back({meshes[m.obj_id], p.R, p.t, uint16_t(m.obj_id), uint16_t(objs.size() + 1)});
      const Eigen::Matrix3d Rt = p.R.transpose();  // column-major storage of R^T: R row by row
      const std::vector<double> R(Rt.data(), Rt.data() + 9), t(p.t.data(), p.t.data() + 3);
      line["objects"].push_back({{"obj_id", m.obj_id}, {"cam_R_m2c", R}, {"cam_t_m2c", t}});
    }
    const render::Frame fr = renderer.render(camera, objs);
    cv::Mat noise(kH, kW, CV_32FC3), noisy, bgr;
    cv::randn(noise, 0, 6);  // a camera's noise, new in every frame
    cv::Mat(background + noise).convertTo(noisy, CV_8UC3);
    noisy.copyTo(bgr);
    for (int y = 0; y < kH; ++y)
      for (int x = 0; x < kW; ++x) {
        const cv::Vec3b rgb = fr.rgb.at<cv::Vec3b>(y, x);
        bgr.at<cv::Vec3b>(y, x) =
            fr.instance_id.at<uint16_t>(y, x) ? cv::Vec3b(rgb[2], rgb[1], rgb[0]) : noisy.at<cv::Vec3b>(y, x);
      }
    writer.write(bgr);
    gt << line.dump() << "\n";
  }
  return 0;
}

Eigen::Matrix3d rows(const nlohmann::json& j) {
  Eigen::Matrix3d R;
  for (int i = 0; i < 9; ++i) R(i / 3, i % 3) = j.at(size_t(i)).get<double>();
  return R;
}

Eigen::Vector3d vec(const nlohmann::json& j) {
  return {j.at(0).get<double>(), j.at(1).get<double>(), j.at(2).get<double>()};
}

std::vector<nlohmann::json> read_lines(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::vector<nlohmann::json> out;
  for (std::string l; std::getline(in, l);)
    if (!l.empty()) out.push_back(nlohmann::json::parse(l));
  return out;
}

int score(const std::string& objects, const std::string& gt_path, const std::vector<std::string>& runs) {
  std::map<int, render::Mesh> meshes;
  for (const Mover& m : kMovers) meshes[m.obj_id] = render::load_model(model_file(objects, m.obj_id));
  const auto gt = read_lines(gt_path);
  std::vector<std::vector<nlohmann::json>> frames;
  for (const auto& r : runs) frames.push_back(read_lines(r));
  std::printf("| frame |");
  for (size_t r = 0; r < runs.size(); ++r)
    for (const Mover& m : kMovers) std::printf(" run %zu obj %d ADD |", r + 1, m.obj_id);
  std::printf("\n|---|");
  for (size_t i = 0; i < runs.size() * std::size(kMovers); ++i) std::printf("---|");
  std::printf("\n");
  std::vector<int> correct(runs.size()), count(runs.size());
  std::vector<double> sum(runs.size());
  for (size_t f = 0; f < gt.size(); ++f) {
    std::printf("| %zu |", f);
    for (size_t r = 0; r < runs.size(); ++r)
      for (const auto& o : gt[f]["objects"]) {
        const int obj = o["obj_id"];
        const render::Mesh& mesh = meshes[obj];
        double add = 1e9;
        if (f < frames[r].size())
          for (const auto& d : frames[r][f]["detections"])  // by obj_id, most confident first
            if (d["obj_id"] == obj) {
              add = pose::add_error(rows(d["cam_R_m2c"]), vec(d["cam_t_m2c"]), rows(o["cam_R_m2c"]),
                                    vec(o["cam_t_m2c"]), mesh.positions);
              break;
            }
        ++count[r];
        correct[r] += pose::correct_at(add, mesh.diameter);
        sum[r] += std::min(add, 1000.0);
        if (add < 1e9)
          std::printf(" %.1f |", add);
        else
          std::printf(" - |");
      }
    std::printf("\n");
  }
  for (size_t r = 0; r < runs.size(); ++r)
    std::printf(
        "run %zu (%s): %zu frames, %d of %d object-frames correct at 0.1d (%.1f%%), mean ADD %.1f mm\n",
        r + 1, runs[r].c_str(), frames[r].size(), correct[r], count[r],
        100.0 * correct[r] / std::max(count[r], 1), sum[r] / std::max(count[r], 1));
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    const std::string mode = argc > 1 ? argv[1] : "";
    if (mode == "make" && argc == 6) return make(argv[2], argv[3], argv[4], std::atoi(argv[5]));
    if (mode == "count" && argc == 3) {  // the frames OpenCV reads from a video
      cv::VideoCapture cap(argv[2]);
      int n = 0;
      for (cv::Mat f; cap.read(f);) ++n;
      std::printf("%d\n", n);
      return cap.isOpened() ? 0 : 1;
    }
    if (mode == "score" && argc >= 5)
      return score(argv[2], argv[3], std::vector<std::string>(argv + 4, argv + argc));
    std::cerr
        << "usage: render_video make OBJECTS OUT.avi GT.jsonl FRAMES | score OBJECTS GT.jsonl RUN.jsonl...\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "render_video: " << e.what() << "\n";
    return 1;
  }
}
