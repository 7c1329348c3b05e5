#include "pipeline/bias_probe.h"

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
  const size_t plane = size_t(width) * height;
  std::vector<float> out(image, image + 3 * plane);
  // What to erase: the rendered silhouette, with a margin for where the object may really be when nothing
  // says where it was seen (10% of its projected diameter), and the seen pixels' discs.
  const int margin = seen.pixels.empty() ? std::max(1, int(std::lround(0.1 * pd))) : 1;
  const int radius = std::max(1, int(std::lround(seen.pixel_radius)));
  const cv::Rect full(0, 0, width, height);
  auto grown = [&](const cv::Rect& r, int by) {
    return cv::Rect(r.x - by, r.y - by, r.width + 2 * by, r.height + 2 * by) & full;
  };
  const cv::Rect drawn = cv::boundingRect(silhouette);  // empty when the object is off the image
  cv::Rect region = drawn.empty() ? cv::Rect() : grown(drawn, margin);
  for (const auto& p : seen.pixels)
    if (p.allFinite() && std::abs(p.x()) < 1e6f && std::abs(p.y()) < 1e6f)
      region |= grown(cv::Rect(int(std::lround(p.x())), int(std::lround(p.y())), 1, 1), radius);
  region &= full;
  if (region.empty()) return out;
  // All the work stays inside the region grown by the blur's reach (OpenCV's Gaussian kernel spans 4 sigma),
  // which gives the same probe as the whole image at a fraction of the cost on a large image.
  const double sigma = std::max(1.5, 0.1 * pd);
  const cv::Rect roi = grown(region, int(std::ceil(4 * sigma)) + 1);
  const cv::Point at(roi.x, roi.y);
  const cv::Mat sil = silhouette(roi);
  cv::Mat erase;
  cv::dilate(sil, erase,
             cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * margin + 1, 2 * margin + 1)));
  for (const auto& p : seen.pixels)
    if (p.allFinite() && std::abs(p.x()) < 1e6f && std::abs(p.y()) < 1e6f)
      cv::circle(erase, cv::Point(int(std::lround(p.x())), int(std::lround(p.y()))) - at, radius, 255, -1);

  cv::Mat keep, weight;
  cv::Mat(erase == 0).convertTo(keep, CV_32F, 1.0 / 255);
  cv::GaussianBlur(keep, weight, cv::Size(0, 0), sigma);
  for (int c = 0; c < 3; ++c) {
    const cv::Mat src = cv::Mat(size, CV_32F, const_cast<float*>(image + c * plane))(roi);
    cv::Mat dst = cv::Mat(size, CV_32F, out.data() + c * plane)(roi);
    cv::Mat sum;
    cv::GaussianBlur(src.mul(keep), sum, cv::Size(0, 0), sigma);
    const double mean = cv::countNonZero(keep) ? cv::mean(src, erase == 0)[0] : 0.5;
    for (int y = 0; y < roi.height; ++y) {
      const uint8_t* e = erase.ptr<uint8_t>(y);
      const uint8_t* s = sil.ptr<uint8_t>(y);
      const cv::Vec3b* r = rgb.ptr<cv::Vec3b>(y + roi.y) + roi.x;
      const float* w = weight.ptr<float>(y);
      const float* f = sum.ptr<float>(y);
      float* d = dst.ptr<float>(y);
      for (int x = 0; x < roi.width; ++x) {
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
