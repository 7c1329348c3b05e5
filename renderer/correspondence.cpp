#include "renderer/correspondence.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstdio>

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

// Area of triangle t clipped to the square [x0, x0+1] x [y0, y0+1] (Sutherland-Hodgman, then shoelace).
float clipped_area(const Eigen::Vector2f* t, float x0, float y0) {
  Eigen::Vector2f buf[2][10];
  int n = 3;
  for (int k = 0; k < 3; ++k) buf[0][k] = t[k];
  int cur = 0;
  for (int side = 0; side < 4 && n > 0; ++side) {
    const int axis = side / 2;
    const float bound = side % 2 ? (axis ? y0 : x0) + 1 : (axis ? y0 : x0);
    const float sign = side % 2 ? -1.f : 1.f;  // inside: sign * (c - bound) >= 0
    const Eigen::Vector2f* in = buf[cur];
    Eigen::Vector2f* out = buf[1 - cur];
    int m = 0;
    for (int k = 0; k < n; ++k) {
      const Eigen::Vector2f &p = in[k], &q = in[(k + 1) % n];
      const float dp = sign * (p[axis] - bound), dq = sign * (q[axis] - bound);
      if (dp >= 0) out[m++] = p;
      if ((dp >= 0) != (dq >= 0)) out[m++] = p + (q - p) * (dp / (dp - dq));
    }
    n = m, cur = 1 - cur;
  }
  float area = 0;
  for (int k = 0; k < n; ++k) {
    const Eigen::Vector2f &p = buf[cur][k], &q = buf[cur][(k + 1) % n];
    area += p.x() * q.y() - q.x() * p.y();
  }
  return 0.5f * std::fabs(area);
}

// The area-weighted surface centroid and the principal axes of the surface about it (columns, by
// decreasing variance), from the triangles' centroids weighted by their areas.
void surface_moments(const Mesh& m, Eigen::Vector3f* centroid, Eigen::Matrix3f* axes) {
  double total = 0;
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  Eigen::Matrix3d second = Eigen::Matrix3d::Zero();
  for (size_t t = 0; t + 2 < m.indices.size(); t += 3) {
    const Eigen::Vector3d a = m.positions[m.indices[t]].cast<double>(),
                          b = m.positions[m.indices[t + 1]].cast<double>(),
                          d = m.positions[m.indices[t + 2]].cast<double>();
    const double area = 0.5 * (b - a).cross(d - a).norm();
    const Eigen::Vector3d g = (a + b + d) / 3;
    total += area, c += area * g, second += area * g * g.transpose();
  }
  if (!(total > 0)) {
    *centroid = m.centre, *axes = Eigen::Matrix3f::Identity();
    return;
  }
  c /= total;
  const Eigen::Matrix3d cov = second / total - c * c.transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(cov);
  *centroid = c.cast<float>();
  for (int k = 0; k < 3; ++k) axes->col(k) = es.eigenvectors().col(2 - k).cast<float>();
}

// A right-handed frame (rows) whose z row is `z` (normalised; sign fixed so that its largest component is
// positive, for determinism).
Eigen::Matrix3f frame_about(Eigen::Vector3f z) {
  z.normalize();
  int big = 0;
  for (int k = 1; k < 3; ++k)
    if (std::fabs(z[k]) > std::fabs(z[big])) big = k;
  if (z[big] < 0) z = -z;
  if (z.isApprox(Eigen::Vector3f::UnitZ(), 1e-6f)) return Eigen::Matrix3f::Identity();
  const Eigen::Vector3f helper =
      std::fabs(z.x()) < 0.9f ? Eigen::Vector3f::UnitX() : Eigen::Vector3f::UnitY();
  const Eigen::Vector3f x = (helper - helper.dot(z) * z).normalized();
  Eigen::Matrix3f f;
  f.row(0) = x, f.row(1) = z.cross(x), f.row(2) = z;
  return f;
}

// One surface layer covering a cell centre: its point there, distance from the centre, area in the cell.
struct Layer {
  Eigen::Vector3f point;
  float radius = 0, area = 0;
};

// Visits the cells (cu unwrapped, cv clamped to the table) that the (u, v)-domain triangle overlaps.
template <class F>
void for_each_cell(const Eigen::Vector2f* tri, F&& f) {
  const Eigen::Vector2f lo = tri[0].cwiseMin(tri[1]).cwiseMin(tri[2]);
  const Eigen::Vector2f hi = tri[0].cwiseMax(tri[1]).cwiseMax(tri[2]);
  const int cu0 = int(std::floor(lo.x())), cu1 = int(std::floor(hi.x()));
  const int cv0 = std::max(0, int(std::floor(lo.y()))), cv1 = std::min(kClasses - 1, int(std::floor(hi.y())));
  for (int cu = cu0; cu <= cu1; ++cu)
    for (int cv = cv0; cv <= cv1; ++cv)
      if (overlaps_cell(tri, float(cu), float(cv))) f(cu, cv);
}

// Encodes the mesh with the parameters in `cm` (projection, centre, axes, height range already set),
// duplicates seam vertices, and fills the table and its statistics.
void build(const Mesh& in, LayerChoice layer_choice, CorrespondenceModel& cm) {
  cm.mesh = in;
  Mesh& m = cm.mesh;
  const size_t n = m.positions.size();
  m.correspondence.resize(n);
  for (size_t i = 0; i < n; ++i) m.correspondence[i] = cm.encode(m.positions[i]);
  if (!cm.wraps_u()) {
    cm.table = pose::CorrespondenceTable{0, {}, {}};
    return;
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

  // Table: every cell that any triangle overlaps (in cell units, u unwrapped) gets a 3D point, so every
  // class a rendered pixel can produce is valid. Pass 1 collects the surface layers that cover each cell
  // centre (points more than 5% of the diameter apart are distinct layers); a cell no triangle covers the
  // centre of takes the point of the triangle closest to it. Pass 2 adds every triangle's area inside the
  // cell (its clipped (u, v) area scaled to 3D) to the nearest layer. A layered cell keeps the layer the
  // options ask for: the outermost (usually the one seen from outside) or the one with the largest area.
  cm.table = pose::CorrespondenceTable::empty(kClasses);
  const size_t cells = size_t(kClasses) * kClasses;
  std::vector<std::vector<Layer>> layers(cells);
  std::vector<float> partial_dist(cells, 1e30f);
  const float layer_gap = 0.05f * std::max(in.diameter, 1e-3f);
  auto triangle = [&](size_t t, Eigen::Vector2f* tri, Eigen::Vector3f* pos) {
    for (int k = 0; k < 3; ++k) {
      const uint32_t i = m.indices[t + k];
      tri[k] = m.correspondence[i].head<2>() * float(kClasses);
      pos[k] = m.positions[i];
    }
  };
  auto cell_index = [&](int cu, int cv) {
    return cm.table.index(((cu % kClasses) + kClasses) % kClasses, cv);
  };
  for (size_t t = 0; t + 2 < m.indices.size(); t += 3) {
    Eigen::Vector2f tri[3];
    Eigen::Vector3f pos[3];
    triangle(t, tri, pos);
    for_each_cell(tri, [&](int cu, int cv) {
      const Eigen::Vector2f centre(cu + 0.5f, cv + 0.5f);
      const Eigen::Vector3f bc = closest_barycentric(centre, tri[0], tri[1], tri[2]);
      const float dist = (bc.x() * tri[0] + bc.y() * tri[1] + bc.z() * tri[2] - centre).norm();
      const Eigen::Vector3f p = bc.x() * pos[0] + bc.y() * pos[1] + bc.z() * pos[2];
      const size_t idx = cell_index(cu, cv);
      std::vector<Layer>& ls = layers[idx];
      if (dist < 1e-4f) {
        const float radius = (p - cm.centre).norm();
        auto same = std::find_if(ls.begin(), ls.end(),
                                 [&](const Layer& l) { return (l.point - p).norm() <= layer_gap; });
        if (same == ls.end())
          ls.push_back({p, radius, 0.f});
        else if (radius > same->radius)
          same->point = p, same->radius = radius;
      } else if (ls.empty() && dist < partial_dist[idx]) {
        partial_dist[idx] = dist;
        cm.table.set(((cu % kClasses) + kClasses) % kClasses, cv, p);
      }
    });
  }
  double total_area = 0, wrong_area = 0;
  for (size_t t = 0; t + 2 < m.indices.size(); t += 3) {
    Eigen::Vector2f tri[3];
    Eigen::Vector3f pos[3];
    triangle(t, tri, pos);
    const float area3 = 0.5f * (pos[1] - pos[0]).cross(pos[2] - pos[0]).norm();
    const float area2 = 0.5f * std::fabs((tri[1] - tri[0]).x() * (tri[2] - tri[0]).y() -
                                         (tri[1] - tri[0]).y() * (tri[2] - tri[0]).x());
    if (!(area2 > 1e-9f) || !(area3 > 0)) continue;
    for_each_cell(tri, [&](int cu, int cv) {
      std::vector<Layer>& ls = layers[cell_index(cu, cv)];
      if (ls.empty()) return;
      const float a = area3 * std::min(1.f, clipped_area(tri, float(cu), float(cv)) / area2);
      const Eigen::Vector2f centre(cu + 0.5f, cv + 0.5f);
      const Eigen::Vector3f bc = closest_barycentric(centre, tri[0], tri[1], tri[2]);
      const Eigen::Vector3f p = bc.x() * pos[0] + bc.y() * pos[1] + bc.z() * pos[2];
      Layer* best = &ls[0];
      for (Layer& l : ls)
        if ((l.point - p).squaredNorm() < (best->point - p).squaredNorm()) best = &l;
      best->area += a;
    });
  }
  for (int u = 0; u < kClasses; ++u)
    for (int v = 0; v < kClasses; ++v) {
      const std::vector<Layer>& ls = layers[cm.table.index(u, v)];
      if (ls.empty()) continue;
      const Layer* keep = &ls[0];
      float area = 0;
      for (const Layer& l : ls) {
        area += l.area;
        const bool better = layer_choice == LayerChoice::Outermost
                                ? l.radius > keep->radius
                                : (l.area > keep->area || (l.area == keep->area && l.radius > keep->radius));
        if (better) keep = &l;
      }
      cm.table.set(u, v, keep->point);
      cm.ambiguous_cells += ls.size() > 1;
      total_area += area, wrong_area += area - keep->area;
    }
  for (uint8_t valid : cm.table.valid) cm.occupied_cells += valid;
  cm.wrong_layer_area = total_area > 0 ? wrong_area / total_area : 0;
}

}  // namespace

Projection parse_projection(const std::string& name) {
  if (name == "spherical") return Projection::Spherical;
  if (name == "cylindrical") return Projection::Cylindrical;
  if (name == "uvw") return Projection::UVW;
  if (name == "auto") return Projection::Auto;
  throw std::runtime_error("unknown projection '" + name +
                           "' (expected spherical, cylindrical, uvw or auto)");
}

const char* projection_name(Projection p) {
  switch (p) {
    case Projection::Spherical:
      return "spherical";
    case Projection::Cylindrical:
      return "cylindrical";
    case Projection::UVW:
      return "uvw";
    case Projection::Auto:
      return "auto";
  }
  return "?";
}

CentreChoice parse_centre_choice(const std::string& name) {
  if (name == "bbox") return CentreChoice::Bbox;
  if (name == "mean") return CentreChoice::VertexMean;
  if (name == "centroid") return CentreChoice::SurfaceCentroid;
  if (name == "auto") return CentreChoice::Auto;
  throw std::runtime_error("unknown projection centre '" + name +
                           "' (expected bbox, mean, centroid or auto)");
}

const char* centre_choice_name(CentreChoice c) {
  switch (c) {
    case CentreChoice::Bbox:
      return "bbox";
    case CentreChoice::VertexMean:
      return "mean";
    case CentreChoice::SurfaceCentroid:
      return "centroid";
    case CentreChoice::Auto:
      return "auto";
  }
  return "?";
}

Eigen::Vector3f CorrespondenceModel::encode(const Eigen::Vector3f& p) const {
  if (projection == Projection::UVW) {
    Eigen::Vector3f q = (p - bbox_min).cwiseQuotient(bbox_size);
    // Keep the far faces inside the last class rather than on the boundary of a 257th.
    return q.cwiseMax(0.f).cwiseMin(std::nextafter(1.f, 0.f));
  }
  const Eigen::Vector3f d = axes * (p - centre);  // in the projection frame
  // u: azimuth around the frame's z axis, in [0, 1). The seam is at azimuth +-pi (u = 0).
  float u = std::atan2(d.y(), d.x()) / (2 * kPi) + 0.5f;
  u -= std::floor(u);
  if (u >= 1.f) u = 0.f;
  float v;
  if (projection == Projection::Spherical) {
    const float r = d.norm();
    v = r > 0 ? std::acos(std::clamp(d.z() / r, -1.f, 1.f)) / kPi : 0.5f;  // polar angle from +z
  } else {
    v = (d.z() - height_min) / height_size;  // height along the axis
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

std::string CorrespondenceModel::describe() const {
  char buf[256];
  if (projection == Projection::UVW) return "uvw";
  const Eigen::Vector3f z = axes.row(2);
  std::snprintf(buf, sizeof buf,
                "%s, centre %s (%.1f, %.1f, %.1f) mm, axis (%.3f, %.3f, %.3f), %zu cells, %zu layered, "
                "%.1f%% of the area on other layers",
                projection_name(projection), centre_choice_name(centre_choice), centre.x(), centre.y(),
                centre.z(), z.x(), z.y(), z.z(), occupied_cells, ambiguous_cells, 100 * wrong_layer_area);
  return buf;
}

CorrespondenceModel make_correspondence_model(const Mesh& in, const CorrespondenceOptions& options) {
  CorrespondenceModel base;
  base.bbox_min = in.bbox_min;
  base.bbox_size = (in.bbox_max - in.bbox_min).cwiseMax(1e-6f);
  if (options.projection == Projection::UVW) {
    base.projection = Projection::UVW;
    base.centre = in.centre;
    build(in, options.layer, base);
    return base;
  }
  Eigen::Vector3f centroid, mean = Eigen::Vector3f::Zero();
  Eigen::Matrix3f principal;
  surface_moments(in, &centroid, &principal);
  for (const auto& p : in.positions) mean += p;
  if (!in.positions.empty()) mean /= float(in.positions.size());

  std::vector<std::pair<CentreChoice, Eigen::Vector3f>> centres;
  if (options.centre == CentreChoice::Auto || options.centre == CentreChoice::Bbox)
    centres.push_back({CentreChoice::Bbox, in.centre});
  if (options.centre == CentreChoice::Auto || options.centre == CentreChoice::VertexMean)
    centres.push_back({CentreChoice::VertexMean, mean});
  if (options.centre == CentreChoice::Auto || options.centre == CentreChoice::SurfaceCentroid)
    centres.push_back({CentreChoice::SurfaceCentroid, centroid});
  std::vector<Projection> projections;
  if (options.projection != Projection::Cylindrical) projections.push_back(Projection::Spherical);
  if (options.projection != Projection::Spherical) projections.push_back(Projection::Cylindrical);

  std::optional<CorrespondenceModel> best;
  for (Projection proj : projections)
    for (const auto& [choice, c] : centres) {
      std::vector<Eigen::Matrix3f> axes = {Eigen::Matrix3f::Identity()};  // spherical: the model frame
      if (proj == Projection::Cylindrical)
        for (int k = 0; k < 3; ++k) axes.push_back(frame_about(principal.col(k)));
      for (const Eigen::Matrix3f& f : axes) {
        CorrespondenceModel cm = base;
        cm.projection = proj;
        cm.centre_choice = choice;
        cm.centre = c;
        cm.axes = f;
        if (proj == Projection::Cylindrical) {
          float lo = 1e30f, hi = -1e30f;
          for (const auto& p : in.positions) {
            const float h = f.row(2).dot(p - c);
            lo = std::min(lo, h), hi = std::max(hi, h);
          }
          cm.height_min = in.positions.empty() ? 0.f : lo;
          cm.height_size = std::max(hi - lo, 1e-6f);
        }
        build(in, options.layer, cm);
        if (!best || cm.wrong_layer_area < best->wrong_layer_area ||
            (cm.wrong_layer_area == best->wrong_layer_area && cm.ambiguous_cells < best->ambiguous_cells))
          best = std::move(cm);
      }
    }
  return std::move(*best);
}

CorrespondenceModel make_correspondence_model(const Mesh& mesh, Projection projection) {
  CorrespondenceOptions o;
  o.projection = projection;
  return make_correspondence_model(mesh, o);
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
