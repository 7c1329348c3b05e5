#include "pose/decode.h"

#include <algorithm>
#include <opencv2/imgproc.hpp>
#include <set>
#include <stdexcept>

namespace dpod::pose {
namespace {

// The non-zero class ids in the mask, ascending, each with the bounding box of its pixels, so that the
// per-class labelling runs on that box only (an object covers a few percent of the frame: labelling the
// whole frame per class made decoding 3-4x slower than the PnP of all regions). Ids outside 1..255 are
// rare and get the whole frame.
struct ClassBox {
  int id;
  cv::Rect box;
};
template <typename T>
std::vector<ClassBox> classes_present(const cv::Mat& mask) {
  int x0[256], y0[256], x1[256], y1[256];
  std::fill(x0, x0 + 256, mask.cols);
  std::fill(y0, y0 + 256, mask.rows);
  std::fill(x1, x1 + 256, -1);
  std::fill(y1, y1 + 256, -1);
  std::set<int> other;
  for (int y = 0; y < mask.rows; ++y) {
    const T* row = mask.ptr<T>(y);
    for (int x = 0; x < mask.cols; ++x) {
      const int v = int(row[x]);
      if (v == 0) continue;
      if (v > 0 && v < 256) {
        x0[v] = std::min(x0[v], x), x1[v] = std::max(x1[v], x);
        y0[v] = std::min(y0[v], y), y1[v] = std::max(y1[v], y);
      } else {
        other.insert(v);
      }
    }
  }
  std::vector<ClassBox> out;
  const cv::Rect all(0, 0, mask.cols, mask.rows);
  for (int v : other)
    if (v < 0) out.push_back({v, all});
  for (int v = 1; v < 256; ++v)
    if (x1[v] >= 0) out.push_back({v, cv::Rect(x0[v], y0[v], x1[v] - x0[v] + 1, y1[v] - y0[v] + 1)});
  for (int v : other)
    if (v > 0) out.push_back({v, all});
  return out;
}

}  // namespace

std::vector<Region> decode_regions(const cv::Mat& mask, const cv::Mat& u, const cv::Mat& v,
                                   const TableSet& tables, const DecodeOptions& opt) {
  if (mask.empty()) return {};
  if (mask.type() != CV_8U && mask.type() != CV_32S)
    throw std::invalid_argument("decode_regions: the ID mask must be CV_8U or CV_32S");
  if (u.type() != CV_8U || v.type() != CV_8U)
    throw std::invalid_argument("decode_regions: the U and V maps must be CV_8U");
  if (u.size() != mask.size() || v.size() != mask.size())
    throw std::invalid_argument("decode_regions: mask, U and V differ in size");
  if (opt.connectivity != 4 && opt.connectivity != 8)
    throw std::invalid_argument("decode_regions: connectivity must be 4 or 8");
  const std::vector<ClassBox> present =
      mask.type() == CV_8U ? classes_present<uint8_t>(mask) : classes_present<int32_t>(mask);
  const double s = opt.pixel_scale, c0 = opt.pixel_centre;
  std::vector<Region> regions;
  // Per-frame images reused across calls: on these machines fresh pages cost more than the labelling.
  thread_local cv::Mat binary, labels, stats, centroids;
  for (const auto& [cls, roi] : present) {
    const auto table = tables.find(cls);
    if (table == tables.end()) continue;
    cv::compare(mask(roi), cv::Scalar(cls), binary, cv::CMP_EQ);
    const int n =
        cv::connectedComponentsWithStats(binary, labels, stats, centroids, opt.connectivity, CV_32S);
    for (int label = 1; label < n; ++label) {  // label 0 is everything else
      const int area = stats.at<int>(label, cv::CC_STAT_AREA);
      if (area < opt.min_region_px) continue;
      // In labels' (ROI) coordinates; pixels and u, v are read at the frame position + roi offset.
      const cv::Rect box(stats.at<int>(label, cv::CC_STAT_LEFT), stats.at<int>(label, cv::CC_STAT_TOP),
                         stats.at<int>(label, cv::CC_STAT_WIDTH), stats.at<int>(label, cv::CC_STAT_HEIGHT));
      const cv::Rect frame_box = box + roi.tl();
      Region r;
      r.class_id = cls;
      r.area = area;
      r.bbox = cv::Rect(int(std::floor(frame_box.x * s)), int(std::floor(frame_box.y * s)),
                        int(std::ceil(frame_box.width * s)), int(std::ceil(frame_box.height * s)));
      r.correspondences.pixels.reserve(area);
      r.correspondences.points.reserve(area);
      for (int y = box.y; y < box.y + box.height; ++y) {
        const int* lab = labels.ptr<int>(y);
        const uint8_t* ur = u.ptr<uint8_t>(y + roi.y) + roi.x;
        const uint8_t* vr = v.ptr<uint8_t>(y + roi.y) + roi.x;
        for (int x = box.x; x < box.x + box.width; ++x) {
          if (lab[x] != label) continue;
          const Eigen::Vector3f* p = table->second.lookup(ur[x], vr[x]);
          if (!p) {
            ++r.dropped;
            continue;
          }
          const double px = (x + roi.x + 0.5) * s - 0.5 + c0, py = (y + roi.y + 0.5) * s - 0.5 + c0;
          r.correspondences.add(Eigen::Vector2f(float(px), float(py)), *p);
        }
      }
      regions.push_back(std::move(r));
    }
  }
  return regions;
}

}  // namespace dpod::pose
