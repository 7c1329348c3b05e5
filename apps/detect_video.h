// dpod detect --video (apps/detect_video.cpp): the detector and refiner over the frames of a video.
#pragma once
#include <string>

#include "pipeline/tracker.h"
#include "pose/bop_io.h"

namespace dpod::detect_video {

struct Setup {
  std::string source;  // a file, a camera index ("0") or /dev/videoN
  pose::CameraInfo camera;
  std::string camera_path;
  std::string json_path;  // "" = stdout
  std::string out_path;   // "" = no overlay video
  render::Detector& detector;
  render::Refiner* refiner = nullptr;
  const render::RefinerModel* refiner_model = nullptr;
  render::TrackOptions track;
  long max_frames = 0;  // 0 = all
};

int run(const Setup& setup);

}  // namespace dpod::detect_video
