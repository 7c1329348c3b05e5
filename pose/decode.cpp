#include "pose/decode.h"

#include <opencv2/imgproc.hpp>
#include <set>
#include <stdexcept>

namespace dpod::pose {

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
  cv::Mat ids;
  mask.convertTo(ids, CV_32S);

  // Only classes that occur and have a table are worth a connected-components pass.
  std::set<int> present;
  for (int y = 0; y < ids.rows; ++y) {
    const int* row = ids.ptr<int>(y);
    for (int x = 0; x < ids.cols; ++x)
      if (row[x] != 0) present.insert(row[x]);
  }
  const double s = opt.pixel_scale;
  std::vector<Region> regions;
  cv::Mat labels, stats, centroids;
  for (int cls : present) {
    const auto table = tables.find(cls);
    if (table == tables.end()) continue;
    const cv::Mat binary = ids == cls;
    const int n =
        cv::connectedComponentsWithStats(binary, labels, stats, centroids, opt.connectivity, CV_32S);
    for (int label = 1; label < n; ++label) {  // label 0 is everything else
      const int area = stats.at<int>(label, cv::CC_STAT_AREA);
      if (area < opt.min_region_px) continue;
      const cv::Rect box(stats.at<int>(label, cv::CC_STAT_LEFT), stats.at<int>(label, cv::CC_STAT_TOP),
                         stats.at<int>(label, cv::CC_STAT_WIDTH), stats.at<int>(label, cv::CC_STAT_HEIGHT));
      Region r;
      r.class_id = cls;
      r.area = area;
      r.bbox = cv::Rect(int(std::floor(box.x * s)), int(std::floor(box.y * s)), int(std::ceil(box.width * s)),
                        int(std::ceil(box.height * s)));
      r.correspondences.pixels.reserve(area);
      r.correspondences.points.reserve(area);
      for (int y = box.y; y < box.y + box.height; ++y) {
        const int* lab = labels.ptr<int>(y);
        const uint8_t* ur = u.ptr<uint8_t>(y);
        const uint8_t* vr = v.ptr<uint8_t>(y);
        for (int x = box.x; x < box.x + box.width; ++x) {
          if (lab[x] != label) continue;
          const Eigen::Vector3f* p = table->second.lookup(ur[x], vr[x]);
          if (!p) {
            ++r.dropped;
            continue;
          }
          r.correspondences.add(Eigen::Vector2f(float((x + 0.5) * s - 0.5), float((y + 0.5) * s - 0.5)), *p);
        }
      }
      regions.push_back(std::move(r));
    }
  }
  return regions;
}

}  // namespace dpod::pose
