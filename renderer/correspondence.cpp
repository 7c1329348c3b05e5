#include "renderer/correspondence.h"

#include <algorithm>
#include <cmath>

namespace dpod::render {
namespace {

constexpr float kPi = 3.14159265358979f;

// Barycentric coordinates of the point of triangle (a, b, c) closest to p (Ericson, Real-Time Collision
// Detection 5.1.5), in 2D. Degenerate (zero-area) triangles fall back to the closest of the three edges.
Eigen::Vector3f closest_barycentric(const Eigen::Vector2f& p, const Eigen::Vector2f& a,
                                    const Eigen::Vector2f& b, const Eigen::Vector2f& c) {
  const Eigen::Vector2f ab = b - a, ac = c - a, ap = p - a;
  const float d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return {1, 0, 0};
  const Eigen::Vector2f bp = p - b;
  const float d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return {0, 1, 0};
  const float vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const float v = d1 / (d1 - d3);
    return {1 - v, v, 0};
  }
  const Eigen::Vector2f cp = p - c;
  const float d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return {0, 0, 1};
  const float vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const float w = d2 / (d2 - d6);
    return {1 - w, 0, w};
  }
  const float va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const float w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    return {0, 1 - w, w};
  }
  const float sum = va + vb + vc;
  if (!(std::fabs(sum) > 1e-12f)) {
    // Zero area: the closest point lies on one of the edges; take the best of the three.
    auto on_segment = [&](const Eigen::Vector2f& s, const Eigen::Vector2f& e, float* t) {
      Eigen::Vector2f d = e - s;
      float len2 = d.squaredNorm();
      *t = len2 > 0 ? std::clamp((p - s).dot(d) / len2, 0.f, 1.f) : 0.f;
      return (s + *t * d - p).squaredNorm();
    };
    float t0, t1, t2;
    float e0 = on_segment(a, b, &t0), e1 = on_segment(b, c, &t1), e2 = on_segment(c, a, &t2);
    if (e0 <= e1 && e0 <= e2) return {1 - t0, t0, 0};
    if (e1 <= e2) return {0, 1 - t1, t1};
    return {t2, 0, 1 - t2};
  }
  const float v = vb / sum, w = vc / sum;
  return {1 - v - w, v, w};
}

// Separating-axis test: does triangle (a, b, c) intersect the closed square [x0, x0+1] x [y0, y0+1]?
bool overlaps_cell(const Eigen::Vector2f* t, float x0, float y0) {
  const Eigen::Vector2f corners[4] = {{x0, y0}, {x0 + 1, y0}, {x0, y0 + 1}, {x0 + 1, y0 + 1}};
  for (int e = 0; e < 3; ++e) {
    const Eigen::Vector2f d = t[(e + 1) % 3] - t[e];
    const Eigen::Vector2f n(-d.y(), d.x());
    float tmin = 1e30f, tmax = -1e30f, smin = 1e30f, smax = -1e30f;
    for (int k = 0; k < 3; ++k) tmin = std::min(tmin, n.dot(t[k])), tmax = std::max(tmax, n.dot(t[k]));
    for (const auto& c : corners) smin = std::min(smin, n.dot(c)), smax = std::max(smax, n.dot(c));
    if (tmax < smin || smax < tmin) return false;
  }
  return true;  // the caller only visits cells inside the triangle's bounding box (the x and y axes)
}

}  // namespace

Projection parse_projection(const std::string& name) {
  if (name == "spherical") return Projection::Spherical;
  if (name == "cylindrical") return Projection::Cylindrical;
  if (name == "uvw") return Projection::UVW;
  throw std::runtime_error("unknown projection '" + name + "' (expected spherical, cylindrical or uvw)");
}

const char* projection_name(Projection p) {
  switch (p) {
    case Projection::Spherical:
      return "spherical";
    case Projection::Cylindrical:
      return "cylindrical";
    case Projection::UVW:
      return "uvw";
  }
  return "?";
}

Eigen::Vector3f CorrespondenceModel::encode(const Eigen::Vector3f& p) const {
  const Eigen::Vector3f d = p - centre;
  if (projection == Projection::UVW) {
    Eigen::Vector3f q = (p - bbox_min).cwiseQuotient(bbox_size);
    // Keep the far faces inside the last class rather than on the boundary of a 257th.
    return q.cwiseMax(0.f).cwiseMin(std::nextafter(1.f, 0.f));
  }
  // u: azimuth around the model z axis, in [0, 1). The seam is at azimuth +-pi (u = 0).
  float u = std::atan2(d.y(), d.x()) / (2 * kPi) + 0.5f;
  u -= std::floor(u);
  if (u >= 1.f) u = 0.f;
  float v;
  if (projection == Projection::Spherical) {
    const float r = d.norm();
    v = r > 0 ? std::acos(std::clamp(d.z() / r, -1.f, 1.f)) / kPi : 0.5f;  // polar angle from +z
  } else {
    v = (p.z() - bbox_min.z()) / bbox_size.z();  // height along z
  }
  return {u, std::clamp(v, 0.f, 1.f), 0.f};
}

std::optional<Eigen::Vector3f> CorrespondenceModel::decode(int u, int v, int w) const {
  if (projection == Projection::UVW) {
    if (u < 0 || v < 0 || w < 0 || u >= kClasses || v >= kClasses || w >= kClasses) return std::nullopt;
    Eigen::Vector3f q((u + 0.5f) / kClasses, (v + 0.5f) / kClasses, (w + 0.5f) / kClasses);
    return Eigen::Vector3f(bbox_min + q.cwiseProduct(bbox_size));
  }
  const Eigen::Vector3f* p = table.lookup(u, v);
  if (!p) return std::nullopt;
  return *p;
}

CorrespondenceModel make_correspondence_model(const Mesh& in, Projection projection) {
  CorrespondenceModel cm;
  cm.projection = projection;
  cm.centre = in.centre;
  cm.bbox_min = in.bbox_min;
  cm.bbox_size = (in.bbox_max - in.bbox_min).cwiseMax(1e-6f);
  cm.mesh = in;
  Mesh& m = cm.mesh;
  const size_t n = m.positions.size();
  m.correspondence.resize(n);
  for (size_t i = 0; i < n; ++i) m.correspondence[i] = cm.encode(m.positions[i]);
  if (!cm.wraps_u()) {
    cm.table = pose::CorrespondenceTable{0, {}, {}};
    return cm;
  }

  // Seam: each triangle's u values are unwrapped so that they span the shortest arc of the circle, i.e. the
  // cut goes through the largest gap between them; vertices moved past u = 1 get a duplicate with u + 1, so a
  // triangle crossing u = 0 spans [~0.99, ~1.01] instead of the whole turn. Triangles around a pole keep a
  // wide span (azimuth is undefined there); they are tiny.
  std::vector<int64_t> duplicate(n, -1);
  for (size_t t = 0; t + 2 < m.indices.size(); t += 3) {
    int order[3] = {0, 1, 2};
    float u[3];
    for (int k = 0; k < 3; ++k) u[k] = m.correspondence[m.indices[t + k]].x();
    std::sort(order, order + 3, [&](int a, int b) { return u[a] < u[b]; });
    const float g01 = u[order[1]] - u[order[0]], g12 = u[order[2]] - u[order[1]];
    const float g20 = u[order[0]] + 1.f - u[order[2]];
    int lift = 0;  // how many of the smallest u move up by one turn
    if (g01 >= g12 && g01 >= g20)
      lift = 1;
    else if (g12 >= g01 && g12 >= g20)
      lift = 2;
    for (int j = 0; j < lift; ++j) {
      const int k = order[j];
      const uint32_t i = m.indices[t + k];
      if (duplicate[i] < 0) {
        duplicate[i] = int64_t(m.positions.size());
        m.positions.push_back(m.positions[i]);
        m.normals.push_back(m.normals[i]);
        m.colors.push_back(m.colors[i]);
        if (!m.texcoords.empty()) m.texcoords.push_back(m.texcoords[i]);
        Eigen::Vector3f c = m.correspondence[i];
        c.x() += 1.f;
        m.correspondence.push_back(c);
      }
      m.indices[t + k] = uint32_t(duplicate[i]);
    }
  }

  // Table: every cell that any triangle overlaps (in cell units, u unwrapped) gets the 3D point of the
  // triangle closest to the cell centre, so every class a rendered pixel can produce is valid. A cell
  // centre inside a triangle (distance 0) beats a partial overlap; when several surface layers cover a
  // centre (concave models seen from the centre), the outermost layer wins, since it is the one usually
  // visible from outside.
  cm.table = pose::CorrespondenceTable::empty(kClasses);
  std::vector<float> best_dist(size_t(kClasses) * kClasses, 1e30f), best_radius(best_dist.size(), -1);
  std::vector<uint8_t> layered(best_dist.size(), 0);
  const float layer_gap = 0.05f * std::max(in.diameter, 1e-3f);
  for (size_t t = 0; t + 2 < m.indices.size(); t += 3) {
    Eigen::Vector2f tri[3];
    Eigen::Vector3f pos[3];
    for (int k = 0; k < 3; ++k) {
      const uint32_t i = m.indices[t + k];
      tri[k] = m.correspondence[i].head<2>() * float(kClasses);
      pos[k] = m.positions[i];
    }
    const Eigen::Vector2f lo = tri[0].cwiseMin(tri[1]).cwiseMin(tri[2]);
    const Eigen::Vector2f hi = tri[0].cwiseMax(tri[1]).cwiseMax(tri[2]);
    const int cu0 = int(std::floor(lo.x())), cu1 = int(std::floor(hi.x()));
    const int cv0 = std::max(0, int(std::floor(lo.y()))),
              cv1 = std::min(kClasses - 1, int(std::floor(hi.y())));
    for (int cu = cu0; cu <= cu1; ++cu) {
      for (int cv = cv0; cv <= cv1; ++cv) {
        if (!overlaps_cell(tri, float(cu), float(cv))) continue;
        const Eigen::Vector2f centre(cu + 0.5f, cv + 0.5f);
        const Eigen::Vector3f bc = closest_barycentric(centre, tri[0], tri[1], tri[2]);
        const Eigen::Vector2f q = bc.x() * tri[0] + bc.y() * tri[1] + bc.z() * tri[2];
        const float dist = (q - centre).norm() < 1e-4f ? 0.f : (q - centre).norm();
        const Eigen::Vector3f p = bc.x() * pos[0] + bc.y() * pos[1] + bc.z() * pos[2];
        const float radius = (p - cm.centre).norm();
        const int u = ((cu % kClasses) + kClasses) % kClasses;
        const size_t idx = cm.table.index(u, cv);
        if (dist == 0 && best_dist[idx] == 0) {
          if ((p - cm.table.points[idx]).norm() > layer_gap) layered[idx] = 1;
          if (radius <= best_radius[idx]) continue;
        } else if (dist >= best_dist[idx]) {
          continue;
        }
        best_dist[idx] = dist;
        best_radius[idx] = radius;
        cm.table.set(u, cv, p);
      }
    }
  }
  for (size_t i = 0; i < cm.table.valid.size(); ++i) {
    cm.occupied_cells += cm.table.valid[i];
    cm.ambiguous_cells += layered[i];
  }
  return cm;
}

cv::Mat table_image(const CorrespondenceModel& model) {
  cv::Mat img(kClasses, kClasses, CV_8UC3, cv::Scalar(0, 0, 0));
  if (model.table.size == 0) return img;
  for (int u = 0; u < kClasses; ++u)
    for (int v = 0; v < kClasses; ++v) {
      const Eigen::Vector3f* p = model.table.lookup(u, v);
      if (!p) continue;
      Eigen::Vector3f q =
          ((*p - model.bbox_min).cwiseQuotient(model.bbox_size) * 255.f).cwiseMax(0).cwiseMin(255);
      img.at<cv::Vec3b>(v, u) = cv::Vec3b(uint8_t(q.x()), uint8_t(q.y()), uint8_t(q.z()));
    }
  return img;
}

cv::Mat class_texture() {
  cv::Mat tex(kClasses, kClasses, CV_8UC4);
  for (int v = 0; v < kClasses; ++v)
    for (int u = 0; u < kClasses; ++u) tex.at<cv::Vec4b>(v, u) = cv::Vec4b(uint8_t(u), uint8_t(v), 0, 255);
  return tex;
}

}  // namespace dpod::render
