// CorrespondenceTable: what a DPOD (u, v) colour pair means on one object.
// DPOD colours every model surface point with two 8-bit classes (u, v); the network predicts those classes
// per pixel and this table turns a predicted pair back into a 3D model point (mm, model frame), which gives
// the 2D-3D correspondence for PnP. The renderer fills one table per object class when it builds the UV
// texture; pairs that no surface point received stay invalid and are dropped by decoding.
#pragma once
#include <Eigen/Core>
#include <cstdint>
#include <vector>

namespace dpod::pose {

struct CorrespondenceTable {
  int size = 256;                       // classes per axis; u and v are both in [0, size)
  std::vector<Eigen::Vector3f> points;  // size * size model points (mm), indexed by index(u, v)
  std::vector<uint8_t> valid;           // 1 where points[] holds a real surface point

  // An empty (all invalid) table of size x size cells.
  static CorrespondenceTable empty(int size = 256) {
    CorrespondenceTable t;
    t.size = size;
    t.points.assign(size_t(size) * size, Eigen::Vector3f::Zero());
    t.valid.assign(size_t(size) * size, 0);
    return t;
  }

  // Row-major in u: all v of u = 0 first. Callers never need this unless they fill the arrays directly.
  size_t index(int u, int v) const { return size_t(u) * size + v; }

  void set(int u, int v, const Eigen::Vector3f& p) {
    points[index(u, v)] = p;
    valid[index(u, v)] = 1;
  }

  // The model point of class pair (u, v), or nullptr when the pair is out of range or invalid.
  const Eigen::Vector3f* lookup(int u, int v) const {
    if (u < 0 || v < 0 || u >= size || v >= size) return nullptr;
    size_t i = index(u, v);
    if (i >= valid.size() || !valid[i]) return nullptr;
    return &points[i];
  }
};

}  // namespace dpod::pose
