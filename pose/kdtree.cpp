#include "pose/kdtree.h"

#include <algorithm>
#include <limits>
#include <numeric>

namespace dpod::pose {
namespace {
constexpr int kLeaf = 8;  // ranges this small are scanned; deeper splitting costs more than it saves
}

KdTree3::KdTree3(std::vector<Eigen::Vector3f> points) : points_(std::move(points)) {
  original_.resize(points_.size());
  std::iota(original_.begin(), original_.end(), 0);
  axis_.assign(points_.size(), 0);
  build(0, int(points_.size()));
  // build() permuted only the indices; lay the points out in tree order for cache-friendly queries.
  std::vector<Eigen::Vector3f> ordered(points_.size());
  for (size_t i = 0; i < ordered.size(); ++i) ordered[i] = points_[original_[i]];
  points_.swap(ordered);
}

void KdTree3::build(int lo, int hi) {
  if (hi - lo <= kLeaf) return;
  // Split on the axis of largest extent, which keeps cells compact for elongated objects.
  Eigen::Vector3f mn = points_[original_[lo]], mx = mn;
  for (int i = lo + 1; i < hi; ++i) {
    mn = mn.cwiseMin(points_[original_[i]]);
    mx = mx.cwiseMax(points_[original_[i]]);
  }
  int ax;
  (mx - mn).maxCoeff(&ax);
  const int m = (lo + hi) / 2;
  std::nth_element(original_.begin() + lo, original_.begin() + m, original_.begin() + hi,
                   [&](int a, int b) { return points_[a][ax] < points_[b][ax]; });
  axis_[m] = static_cast<signed char>(ax);
  build(lo, m);
  build(m + 1, hi);
}

void KdTree3::search(int lo, int hi, const Eigen::Vector3f& q, Hit& best) const {
  if (hi - lo <= kLeaf) {
    for (int i = lo; i < hi; ++i) {
      const float d2 = (points_[i] - q).squaredNorm();
      if (d2 < best.distance2) best.distance2 = d2, best.index = i;
    }
    return;
  }
  const int m = (lo + hi) / 2;
  const int ax = axis_[m];
  const float diff = q[ax] - points_[m][ax];
  const float d2 = (points_[m] - q).squaredNorm();
  if (d2 < best.distance2) best.distance2 = d2, best.index = m;
  if (diff < 0) {
    search(lo, m, q, best);
    if (diff * diff < best.distance2) search(m + 1, hi, q, best);
  } else {
    search(m + 1, hi, q, best);
    if (diff * diff < best.distance2) search(lo, m, q, best);
  }
}

KdTree3::Hit KdTree3::nearest(const Eigen::Vector3f& query) const {
  Hit best;
  if (points_.empty()) return best;
  best.distance2 = std::numeric_limits<float>::infinity();
  search(0, int(points_.size()), query, best);
  best.index = original_[best.index];
  return best;
}

}  // namespace dpod::pose
