// dpod detect --video FILE|DEVICE: frames from OpenCV's VideoCapture (a file, or a camera by index or
// /dev/videoN) through the detector and refiner (pipeline/tracker.h: --track starts each frame's refiner
// from the previous frame's pose). One JSON line per frame (poses, confidences, whether the pose was
// tracked, ms per stage) goes to stdout or --json FILE; --out FILE.mp4 writes the overlay video. Ctrl-C ends
// after the current frame with everything written so far kept (the JSON lines flushed, the video closed).
#include "detect_video.h"

#include <unistd.h>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <opencv2/videoio.hpp>

#include "pipeline/tracker.h"

namespace fs = std::filesystem;

namespace dpod::detect_video {

namespace {

std::atomic<bool> g_stop{false};
void on_stop(int) {
  g_stop = true;
}

cv::VideoCapture open_video(const std::string& source) {
  cv::VideoCapture cap;
  const bool index = !source.empty() && std::all_of(source.begin(), source.end(), ::isdigit);
  if (index) {
    cap.open(std::stoi(source));
  } else {
    if (!source.starts_with("/dev/") && !fs::exists(source))
      throw std::runtime_error("video not found: " + source);
    cap.open(source);
  }
  if (!cap.isOpened())
    throw std::runtime_error("cannot open video " + source +
                             (index ? " (no such camera)" : " (not a video OpenCV can read, or corrupt)"));
  return cap;
}

nlohmann::json frame_json(int64_t frame, double fps, const render::TrackedFrame& f,
                          const render::DetectorModel& model) {
  const auto& t = f.detection.times;
  nlohmann::json j = {{"frame", frame},
                      {"time_s", fps > 0 ? double(frame) / fps : 0.0},
                      {"times_ms",
                       {{"upload", t.upload},
                        {"network", t.network},
                        {"decode", t.decode},
                        {"pnp", t.pnp},
                        {"refine", f.refine_ms}}},
                      {"detections", nlohmann::json::array()}};
  std::map<int, bool> first;
  for (const auto& inst : f.detection.instances) {
    const pose::Detection& p = inst.pose;
    const render::ModelObject* o = model.by_class(p.class_id);
    std::vector<double> R, tv;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) R.push_back(p.R(r, c));
    for (int r = 0; r < 3; ++r) tv.push_back(p.t(r));
    const bool best = first.emplace(p.obj_id, true).second;
    const auto tracked = f.started_from_track.find(p.obj_id);
    j["detections"].push_back(
        {{"obj_id", p.obj_id},
         {"name", o ? o->name : ""},
         {"cam_R_m2c", R},
         {"cam_t_m2c", tv},
         {"confidence", p.confidence},
         {"tracked", best && tracked != f.started_from_track.end() && tracked->second}});
  }
  return j;
}

}  // namespace

int run(const Setup& s) {
  cv::VideoCapture cap = open_video(s.source);
  const double fps = cap.get(cv::CAP_PROP_FPS);
  const auto count = int64_t(cap.get(cv::CAP_PROP_FRAME_COUNT));
  std::FILE* lines = stdout;
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> file(nullptr, &std::fclose);
  if (!s.json_path.empty()) {
    file.reset(std::fopen(s.json_path.c_str(), "w"));
    if (!file) throw std::runtime_error("cannot write " + s.json_path);
    lines = file.get();
  }
  render::PoseTracker tracker(s.detector, s.refiner, s.refiner_model, s.track);
  cv::VideoWriter writer;
  g_stop = false;
  std::signal(SIGINT, on_stop);
  std::signal(SIGTERM, on_stop);
  render::StageTimes sum;
  double refine_sum = 0, wall_ms = 0;
  int64_t frame = 0, detections = 0;
  const bool progress = count > 0 && isatty(fileno(stderr));
  cv::Mat bgr;
  while (!g_stop && (s.max_frames <= 0 || frame < s.max_frames) && cap.read(bgr)) {
    if (bgr.cols != s.camera.width || bgr.rows != s.camera.height)
      throw std::runtime_error(s.source + ": frame " + std::to_string(frame) + " is " +
                               std::to_string(bgr.cols) + "x" + std::to_string(bgr.rows) + " but " +
                               s.camera_path + " describes " + std::to_string(s.camera.width) + "x" +
                               std::to_string(s.camera.height));
    const auto start = std::chrono::steady_clock::now();
    const render::TrackedFrame f = tracker.next(bgr, s.camera.K);
    wall_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    const auto& t = f.detection.times;
    sum.upload += t.upload, sum.network += t.network, sum.decode += t.decode, sum.pnp += t.pnp;
    refine_sum += f.refine_ms;
    detections += int64_t(f.detection.instances.size());
    std::fprintf(lines, "%s\n", frame_json(frame, fps, f, s.detector.model()).dump().c_str());
    std::fflush(lines);
    if (!s.out_path.empty()) {
      const cv::Mat vis = render::detection_overlay(bgr, f.detection, s.detector.model(), s.camera.K);
      if (!writer.isOpened() && !writer.open(s.out_path, cv::VideoWriter::fourcc('m', 'p', '4', 'v'),
                                             fps > 0 ? fps : 30, vis.size()))
        throw std::runtime_error("cannot write the video " + s.out_path + " (OpenCV has no mp4v encoder?)");
      writer.write(vis);
    }
    ++frame;
    if (progress)
      std::fprintf(stderr, "\rframe %lld/%lld", static_cast<long long>(frame), static_cast<long long>(count));
  }
  std::signal(SIGINT, SIG_DFL);
  std::signal(SIGTERM, SIG_DFL);
  if (progress) std::fprintf(stderr, "\n");
  writer.release();
  if (frame == 0) throw std::runtime_error(s.source + ": no frames could be read");
  const double n = double(frame);
  std::fprintf(
      stderr,
      "%lld frames%s, %lld detections; mean per frame: upload %.1f ms, network %.1f ms, decode %.1f ms, "
      "PnP %.1f ms, refine %.1f ms; %.2f frames/s\n",
      static_cast<long long>(frame), g_stop ? " (stopped)" : "", static_cast<long long>(detections),
      sum.upload / n, sum.network / n, sum.decode / n, sum.pnp / n, refine_sum / n, 1000.0 * n / wall_ms);
  if (!s.out_path.empty()) std::fprintf(stderr, "wrote %s\n", s.out_path.c_str());
  return 0;
}

}  // namespace dpod::detect_video
