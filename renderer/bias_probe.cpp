#include "renderer/bias_probe.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

namespace dpod::render {

std::vector<float> bias_probe(const float* image, int width, int height, const cv::Mat& rgb,
                              const cv::Mat& object_id, const ProbeRegion& seen, double projected_diameter) {
  const cv::Size size(width, height);
  if (rgb.type() != CV_8UC3 || object_id.type() != CV_16U || rgb.size() != size || object_id.size() != size)
    throw std::invalid_argument(
        "bias_probe: the rendering must be RGB CV_8UC3 and CV_16U ids of the image's size");
  // An estimate right in front of the camera projects larger than the image: the margin and the blur stop
  // at the image's size.
  const double pd = std::isfinite(projected_diameter)
                        ? std::clamp(projected_diameter, 0.0, 2.0 * std::max(width, height))
                        : 0.0;
  const cv::Mat silhouette = object_id > 0;
  // What to erase: the rendered silhouette, with a margin for where the object may really be when nothing
  // says where it was seen (10% of its projected diameter), and the seen pixels' discs.
  const int margin = seen.pixels.empty() ? std::max(1, int(std::lround(0.1 * pd))) : 1;
  cv::Mat erase;
  cv::dilate(silhouette, erase,
             cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * margin + 1, 2 * margin + 1)));
  const int radius = std::max(1, int(std::lround(seen.pixel_radius)));
  for (const auto& p : seen.pixels)
    if (p.allFinite())
      cv::circle(erase, cv::Point(int(std::lround(p.x())), int(std::lround(p.y()))), radius, 255, -1);

  cv::Mat keep;
  cv::Mat(erase == 0).convertTo(keep, CV_32F, 1.0 / 255);
  const double sigma = std::max(1.5, 0.1 * pd);
  cv::Mat weight;
  cv::GaussianBlur(keep, weight, cv::Size(0, 0), sigma);
  const size_t plane = size_t(width) * height;
  std::vector<float> out(image, image + 3 * plane);
  for (int c = 0; c < 3; ++c) {
    const cv::Mat src(size, CV_32F, const_cast<float*>(image + c * plane));
    cv::Mat dst(size, CV_32F, out.data() + c * plane);
    cv::Mat sum;
    cv::GaussianBlur(src.mul(keep), sum, cv::Size(0, 0), sigma);
    const double mean = cv::countNonZero(keep) ? cv::mean(src, erase == 0)[0] : 0.5;
    for (int y = 0; y < height; ++y) {
      const uint8_t* e = erase.ptr<uint8_t>(y);
      const uint8_t* s = silhouette.ptr<uint8_t>(y);
      const cv::Vec3b* r = rgb.ptr<cv::Vec3b>(y);
      const float* w = weight.ptr<float>(y);
      const float* f = sum.ptr<float>(y);
      float* d = dst.ptr<float>(y);
      for (int x = 0; x < width; ++x) {
        if (s[x])
          d[x] = r[x][c] / 255.0f;
        else if (e[x])  // far from any kept pixel the blur has no weight: the kept pixels' mean
          d[x] = w[x] > 1e-3f ? f[x] / w[x] : float(mean);
      }
    }
  }
  return out;
}

}  // namespace dpod::render
