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

namespace {

// Ctrl-C and SIGTERM end the loop after the current frame while this lives (also when a frame throws).
struct StopOnSignal {
  StopOnSignal() {
    g_stop = false;
    std::signal(SIGINT, on_stop);
    std::signal(SIGTERM, on_stop);
  }
  ~StopOnSignal() {
    std::signal(SIGINT, SIG_DFL);
    std::signal(SIGTERM, SIG_DFL);
  }
};

// The sums behind the closing line.
struct Totals {
  render::StageTimes sum;
  double refine_ms = 0, wall_ms = 0;
  int64_t frames = 0, detections = 0;
  void add(const render::TrackedFrame& f, double ms) {
    const auto& t = f.detection.times;
    sum.upload += t.upload, sum.network += t.network, sum.decode += t.decode, sum.pnp += t.pnp;
    refine_ms += f.refine_ms, wall_ms += ms;
    ++frames;
    detections += int64_t(f.detection.instances.size());
  }
  void print(bool stopped) const {
    const double n = double(frames);
    std::fprintf(
        stderr,
        "%lld frames%s, %lld detections; mean per frame: upload %.1f ms, network %.1f ms, decode %.1f ms, "
        "PnP %.1f ms, refine %.1f ms; %.2f frames/s\n",
        static_cast<long long>(frames), stopped ? " (stopped)" : "", static_cast<long long>(detections),
        sum.upload / n, sum.network / n, sum.decode / n, sum.pnp / n, refine_ms / n, 1000.0 * n / wall_ms);
  }
};

// --json FILE, or stdout.
std::unique_ptr<std::FILE, int (*)(std::FILE*)> open_lines(const std::string& path) {
  if (path.empty()) return {stdout, [](std::FILE* f) { return std::fflush(f); }};
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> file(std::fopen(path.c_str(), "w"), &std::fclose);
  if (!file) throw std::runtime_error("cannot write " + path);
  return file;
}

void check_size(const Setup& s, const cv::Mat& bgr, int64_t frame) {
  if (bgr.cols != s.camera.width || bgr.rows != s.camera.height)
    throw std::runtime_error(s.source + ": frame " + std::to_string(frame) + " is " +
                             std::to_string(bgr.cols) + "x" + std::to_string(bgr.rows) + " but " +
                             s.camera_path + " describes " + std::to_string(s.camera.width) + "x" +
                             std::to_string(s.camera.height));
}

// The overlay of a frame into --out, the writer opened at the first frame's overlay size.
void write_overlay(const Setup& s, cv::VideoWriter& writer, double fps, const cv::Mat& bgr,
                   const render::TrackedFrame& f) {
  const cv::Mat vis = render::detection_overlay(bgr, f.detection, s.detector.model(), s.camera.K);
  if (!writer.isOpened() &&
      !writer.open(s.out_path, cv::VideoWriter::fourcc('m', 'p', '4', 'v'), fps > 0 ? fps : 30, vis.size()))
    throw std::runtime_error("cannot write the video " + s.out_path + " (OpenCV has no mp4v encoder?)");
  writer.write(vis);
}

}  // namespace

int run(const Setup& s) {
  cv::VideoCapture cap = open_video(s.source);
  const double fps = cap.get(cv::CAP_PROP_FPS);
  const auto count = int64_t(cap.get(cv::CAP_PROP_FRAME_COUNT));
  const auto lines = open_lines(s.json_path);
  render::PoseTracker tracker(s.detector, s.refiner, s.refiner_model, s.track);
  cv::VideoWriter writer;
  const StopOnSignal stop;
  const bool progress = count > 0 && isatty(fileno(stderr));
  Totals totals;
  cv::Mat bgr;
  while (!g_stop && (s.max_frames <= 0 || totals.frames < s.max_frames) && cap.read(bgr)) {
    check_size(s, bgr, totals.frames);
    const auto start = std::chrono::steady_clock::now();
    const render::TrackedFrame f = tracker.next(bgr, s.camera.K);
    const double ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    std::fprintf(lines.get(), "%s\n", frame_json(totals.frames, fps, f, s.detector.model()).dump().c_str());
    std::fflush(lines.get());
    if (!s.out_path.empty()) write_overlay(s, writer, fps, bgr, f);
    totals.add(f, ms);
    if (progress)
      std::fprintf(stderr, "\rframe %lld/%lld", static_cast<long long>(totals.frames),
                   static_cast<long long>(count));
  }
  if (progress) std::fprintf(stderr, "\n");
  writer.release();
  if (totals.frames == 0) throw std::runtime_error(s.source + ": no frames could be read");
  totals.print(g_stop);
  if (!s.out_path.empty()) std::fprintf(stderr, "wrote %s\n", s.out_path.c_str());
  return 0;
}

}  // namespace dpod::detect_video
