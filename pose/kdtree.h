// A small static 3D k-d tree for nearest-neighbour queries (ADD-S). libnanoflann is not installed here, and
// the metric needs nothing more than exact 1-NN over a fixed model point cloud.
#pragma once
#include <Eigen/Core>
#include <vector>

namespace dpod::pose {

class KdTree3 {
 public:
  KdTree3() = default;
  explicit KdTree3(std::vector<Eigen::Vector3f> points);

  struct Hit {
    int index = -1;       // into the points given to the constructor; -1 when the tree is empty
    float distance2 = 0;  // squared Euclidean distance
  };
  Hit nearest(const Eigen::Vector3f& query) const;
  size_t size() const { return points_.size(); }

 private:
  // Implicit layout: the node for index range [lo, hi) splits at its median m = (lo + hi) / 2 on axis_[m];
  // points_ is permuted so that the left subtree is [lo, m) and the right one [m + 1, hi).
  void build(int lo, int hi);  // permutes original_ only; points_ is still in input order
  void search(int lo, int hi, const Eigen::Vector3f& q, Hit& best) const;

  std::vector<Eigen::Vector3f> points_;
  std::vector<int> original_;  // original index of points_[i]
  std::vector<signed char> axis_;
};

}  // namespace dpod::pose
