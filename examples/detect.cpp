// Detects the objects of a trained dpod model in an image and prints their poses (BOP convention: model to
// camera, mm). Build against an installed dpod:  cmake -S examples -B build-example -DCMAKE_PREFIX_PATH=P
// Usage: detect MODEL.dpod IMAGE fx fy cx cy
#include <dpod/dpod.h>

#include <cstdio>
#include <cstdlib>
#include <opencv2/imgcodecs.hpp>

int main(int argc, char** argv) {
  if (argc != 7) {
    std::fprintf(stderr, "usage: %s MODEL.dpod IMAGE fx fy cx cy\n", argv[0]);
    return 2;
  }
  const cv::Mat bgr = cv::imread(argv[2], cv::IMREAD_COLOR);
  if (bgr.empty()) return std::fprintf(stderr, "cannot read %s\n", argv[2]), 1;
  const double fx = std::atof(argv[3]), fy = std::atof(argv[4]), cx = std::atof(argv[5]),
               cy = std::atof(argv[6]);
  try {
    dpod::Device device;
    dpod::Detector detector(device, argv[1]);
    const dpod::ImageView image{bgr.data, bgr.cols, bgr.rows, bgr.step, dpod::ChannelOrder::BGR};
    for (const dpod::Detection& d : detector.detect(image, {fx, 0, cx, 0, fy, cy, 0, 0, 1})) {
      const auto& R = d.pose.R;
      std::printf(
          "obj %d %s confidence %.3f t %.1f %.1f %.1f R %.4f %.4f %.4f %.4f %.4f %.4f %.4f %.4f %.4f\n",
          d.object_id, d.name.c_str(), d.confidence, d.pose.t[0], d.pose.t[1], d.pose.t[2], R[0], R[1], R[2],
          R[3], R[4], R[5], R[6], R[7], R[8]);
    }
    std::printf("%s: %.1f ms\n", device.name().c_str(), detector.last_times().total());
  } catch (const dpod::Error& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
