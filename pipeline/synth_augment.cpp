#include "pipeline/synth_augment.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <stdexcept>

namespace dpod::render {
namespace fs = std::filesystem;

namespace {
constexpr size_t kMaxCachedImages = 64;

double polygon_area(const std::vector<cv::Point2f>& p) {
  double a = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    const auto& u = p[i];
    const auto& v = p[(i + 1) % p.size()];
    a += double(u.x) * v.y - double(v.x) * u.y;
  }
  return std::abs(a) / 2;
}
}  // namespace

OccluderLibrary::OccluderLibrary(const std::string& folder, double min_area) {
  const fs::path images = fs::path(folder) / "images", labels = fs::path(folder) / "labels";
  if (!fs::is_directory(images) || !fs::is_directory(labels))
    throw std::invalid_argument("occluders: " + folder + " needs images/ and labels/ (YOLO-seg polygons)");
  std::vector<fs::path> label_files;
  for (const auto& e : fs::directory_iterator(labels))
    if (e.is_regular_file() && e.path().extension() == ".txt") label_files.push_back(e.path());
  std::sort(label_files.begin(), label_files.end());  // indices independent of the listing order
  for (const auto& lf : label_files) {
    fs::path img;
    for (const char* ext : {".jpg", ".png", ".jpeg"})
      if (fs::exists(images / (lf.stem().string() + ext))) img = images / (lf.stem().string() + ext);
    if (img.empty()) continue;  // a label without its photograph
    std::ifstream in(lf);
    std::string line;
    int lineno = 0;
    const int file = int(files_.size());
    bool used = false;
    while (std::getline(in, line)) {
      ++lineno;
      std::istringstream ls(line);
      int cls;
      if (!(ls >> cls)) continue;  // blank line
      Instance inst{file, {}};
      float x, y;
      while (ls >> x >> y) {
        if (!(x >= 0 && x <= 1 && y >= 0 && y <= 1))
          throw std::runtime_error("occluders: " + lf.string() + ":" + std::to_string(lineno) +
                                   ": coordinates must be in [0, 1]");
        inst.polygon.emplace_back(x, y);
      }
      if (inst.polygon.size() < 3 || polygon_area(inst.polygon) < min_area) continue;
      instances_.push_back(std::move(inst));
      used = true;
    }
    if (used) files_.push_back(img.string());
  }
  if (instances_.empty()) throw std::invalid_argument("occluders: no usable instance polygons in " + folder);
}

const cv::Mat& OccluderLibrary::image(int file) {
  auto it = cache_.find(file);
  if (it != cache_.end()) return it->second;
  if (cache_.size() >= kMaxCachedImages) cache_.erase(cache_.begin());
  cv::Mat bgr = cv::imread(files_[file], cv::IMREAD_COLOR), rgb;
  if (bgr.empty()) throw std::runtime_error("occluders: cannot read " + files_[file]);
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return cache_.emplace(file, rgb).first->second;
}

void OccluderLibrary::paste(const OccluderDraw& d, cv::Mat& rgb, std::vector<cv::Mat*> targets) {
  const Instance& inst = instances_.at(size_t(d.instance));
  const cv::Mat& src = image(inst.file);
  std::vector<cv::Point> poly;
  for (const auto& p : inst.polygon)
    poly.emplace_back(int(std::lround(p.x * (src.cols - 1))), int(std::lround(p.y * (src.rows - 1))));
  const cv::Rect box = cv::boundingRect(poly) & cv::Rect(0, 0, src.cols, src.rows);
  if (box.width < 2 || box.height < 2) return;
  cv::Mat mask(box.size(), CV_8U, cv::Scalar(0));
  for (auto& p : poly) p -= box.tl();
  cv::fillPoly(mask, std::vector<std::vector<cv::Point>>{poly}, cv::Scalar(255));
  const double s = d.size_px / std::max(box.width, box.height);
  const cv::Size size(std::max(1, int(std::lround(box.width * s))),
                      std::max(1, int(std::lround(box.height * s))));
  cv::Mat patch, m;
  cv::resize(src(box), patch, size, 0, 0, s < 1 ? cv::INTER_AREA : cv::INTER_LINEAR);
  cv::resize(mask, m, size, 0, 0, cv::INTER_LINEAR);
  if (d.flip) cv::flip(patch, patch, 1), cv::flip(m, m, 1);
  const int x0 = int(std::lround(d.cx - size.width / 2.0)), y0 = int(std::lround(d.cy - size.height / 2.0));
  for (int y = std::max(0, y0); y < std::min(rgb.rows, y0 + size.height); ++y)
    for (int x = std::max(0, x0); x < std::min(rgb.cols, x0 + size.width); ++x) {
      const uint8_t a = m.at<uint8_t>(y - y0, x - x0);
      if (a < 128) continue;  // a hard edge: the targets must agree with the image
      const cv::Vec3b c = patch.at<cv::Vec3b>(y - y0, x - x0);
      rgb.at<cv::Vec3f>(y, x) = cv::Vec3f(c[0], c[1], c[2]) / 255.0f;
      for (cv::Mat* t : targets) t->at<float>(y, x) = 0.0f;
    }
}

void apply_augment(const ImageAugment& a, cv::Mat& rgb, std::vector<cv::Mat*> targets) {
  if (a.zoom != 1 || a.shift_x != 0 || a.shift_y != 0) {
    const double cx = (rgb.cols - 1) / 2.0, cy = (rgb.rows - 1) / 2.0;
    const cv::Mat M = (cv::Mat_<double>(2, 3) << a.zoom, 0, cx - a.zoom * cx + a.shift_x, 0, a.zoom,
                       cy - a.zoom * cy + a.shift_y);
    // Reflected borders for both, so that an object mirrored into view is in the targets too.
    cv::Mat warped;  // not in place: warpAffine does not take its own output as input
    cv::warpAffine(rgb, warped, M, rgb.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT_101);
    warped.copyTo(rgb);
    for (cv::Mat* t : targets) {
      cv::warpAffine(*t, warped, M, t->size(), cv::INTER_NEAREST, cv::BORDER_REFLECT_101);
      warped.copyTo(*t);  // into the caller's buffer (same size and type: no reallocation)
    }
  }
  if (a.hue != 0) {
    cv::Mat hsv;
    cv::cvtColor(rgb, hsv, cv::COLOR_RGB2HSV);  // float: H in degrees [0, 360)
    const float dh = 360.0f * a.hue;
    for (int y = 0; y < hsv.rows; ++y)
      for (int x = 0; x < hsv.cols; ++x) {
        float& h = hsv.at<cv::Vec3f>(y, x)[0];
        h = std::fmod(h + dh + 720.0f, 360.0f);
      }
    cv::cvtColor(hsv, rgb, cv::COLOR_HSV2RGB);
  }
  if (a.blur_sigma > 0)
    cv::GaussianBlur(rgb, rgb, cv::Size(0, 0), a.blur_sigma, a.blur_sigma, cv::BORDER_REFLECT_101);
  if (a.motion_length >= 2) {
    const int k = 2 * int(std::ceil(a.motion_length / 2)) + 1;
    cv::Mat kernel(k, k, CV_32F, cv::Scalar(0));
    const double c = k / 2, dx = std::cos(a.motion_angle) * a.motion_length / 2,
                 dy = std::sin(a.motion_angle) * a.motion_length / 2;
    cv::line(kernel, cv::Point2d(c - dx, c - dy), cv::Point2d(c + dx, c + dy), cv::Scalar(1.0), 1,
             cv::LINE_AA);
    kernel /= cv::sum(kernel)[0];
    cv::filter2D(rgb, rgb, -1, kernel, cv::Point(-1, -1), 0, cv::BORDER_REFLECT_101);
  }
  cv::min(cv::max(rgb, 0.0), 1.0, rgb);
}

}  // namespace dpod::render
