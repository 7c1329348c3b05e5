#include "pipeline/image_input.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

namespace dpod::render {

void network_input(const cv::Mat& bgr, const net::InputConvention& c, int W, int H, double crop,
                   std::vector<float>& out) {
  if (bgr.empty() || bgr.type() != CV_8UC3)
    throw std::invalid_argument("network_input: expects an 8-bit colour image");
  if (!(crop > 0 && crop <= 1))
    throw std::invalid_argument("network_input: the crop fraction must be in (0, 1]");
  if (W <= 0 || H <= 0) throw std::invalid_argument("network_input: the network input size must be positive");
  const int cw = std::max(1, int(std::lround(bgr.cols * crop))),
            ch = std::max(1, int(std::lround(bgr.rows * crop)));
  const cv::Mat centre = bgr(cv::Rect((bgr.cols - cw) / 2, (bgr.rows - ch) / 2, cw, ch));
  cv::Mat small;
  cv::resize(centre, small, cv::Size(W, H), 0, 0, cv::INTER_LINEAR);
  const bool rgb = c.channels == "RGB";
  const size_t base = out.size(), plane = size_t(W) * H;
  out.resize(base + 3 * plane);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const cv::Vec3b p = small.at<cv::Vec3b>(y, x);
      for (int k = 0; k < 3; ++k) {
        const float v = p[rgb ? 2 - k : k];  // OpenCV's BGR to the convention's order
        out[base + k * plane + size_t(y) * W + x] = (v - c.mean[k]) / c.std[k];
      }
    }
}

std::vector<int> top_k(const float* values, int count, int k) {
  std::vector<int> idx(count);
  std::iota(idx.begin(), idx.end(), 0);
  k = std::clamp(k, 0, count);
  std::partial_sort(idx.begin(), idx.begin() + k, idx.end(),
                    [&](int a, int b) { return values[a] > values[b] || (values[a] == values[b] && a < b); });
  idx.resize(k);
  return idx;
}

}  // namespace dpod::render
