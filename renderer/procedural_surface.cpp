// Solids to one textured mesh (see procedural_surface.h): grid triangulation of the patches, removal of
// buried triangles, the texture atlas, and the colour scheme baked into it.
//
// The colour is a function of the model point only, so every texel of every tile is the colour of the
// point it covers and the texture is seamless across tile borders (each tile carries a 2-texel border of
// clamped samples so bilinear filtering never reads a neighbour). The scheme, per object:
//   base:     a smooth gradient in hue, saturation and value along three different directions, plus a slow
//             sine in hue: no two distant points share a colour, and there is no period;
//   bands:    two wide stripes around the object (planes cut at random angles);
//   spots:    discs and rings at well-spread surface points (farthest-point sampling);
//   strokes:  letter-like polylines of 3-4 thick segments in the local tangent plane.
// Markings are shaded by the distance to their core and by position, so none is a flat-coloured area.
#include "renderer/procedural_surface.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <random>

namespace dpod::render::procedural {
namespace {

constexpr int kAtlas = 1024;         // texels per side; the atlas is square
constexpr int kPad = 2;              // border texels around each tile
constexpr float kMaxDensity = 2.5f;  // texels per mm; renders at 320x240 need under 1.5
constexpr float kEdge = 1.2f;        // mm, soft edge of the markings (anti-aliasing in the bake)

// Raw mt19937 outputs mapped by hand: the sequence is fixed by the C++ standard, the mapping by this code
// (std::uniform_real_distribution's output differs between standard libraries).
class Rng {
 public:
  explicit Rng(uint32_t seed) : g_(seed) {}
  float uniform() { return float(g_() >> 8) * (1.f / 16777216.f); }  // [0, 1), 24 bits
  float range(float a, float b) { return a + (b - a) * uniform(); }
  V3 direction() {
    for (;;) {  // rejection sampling in the unit ball: uniform directions
      V3 d(range(-1, 1), range(-1, 1), range(-1, 1));
      if (d.squaredNorm() > 0.01f && d.squaredNorm() <= 1.f) return d.normalized();
    }
  }

 private:
  std::mt19937 g_;
};

V3 hsv(float h, float s, float v) {
  h -= std::floor(h);
  s = std::clamp(s, 0.f, 1.f), v = std::clamp(v, 0.f, 1.f);
  const float f = h * 6, c = v * s, x = c * (1 - std::abs(std::fmod(f, 2.f) - 1)), m = v - c;
  const int i = std::min(5, int(f));
  const V3 rgb[6] = {{c, x, 0}, {x, c, 0}, {0, c, x}, {0, x, c}, {x, 0, c}, {c, 0, x}};
  return rgb[i] + V3::Constant(m);
}

float segment_distance(const V3& p, const V3& a, const V3& b) {
  const V3 ab = b - a;
  const float t = std::clamp((p - a).dot(ab) / std::max(ab.squaredNorm(), 1e-12f), 0.f, 1.f);
  return (p - a - t * ab).norm();
}

struct Marking {
  enum Kind { Band, Spot, Ring, Stroke } kind = Spot;
  std::vector<V3> points;  // Band: point, normal; Spot/Ring: centre; Stroke: polyline
  float radius = 0;        // half-width of the band or stroke, spot radius, ring radius
  float width = 0;         // ring half-width
  V3 colour = V3::Zero();
};

struct Scheme {
  V3 centre = V3::Zero();
  float radius = 1;
  float hue = 0, phase = 0;
  V3 axis[4];
  std::vector<Marking> marks;

  V3 colour(const V3& p) const {
    const V3 q = (p - centre) / radius;  // about [-1, 1]^3
    const float g0 = q.dot(axis[0]), g1 = q.dot(axis[1]);
    V3 c = hsv(hue + 0.07f * g0 + 0.035f * std::sin(2.7f * g1 + phase), 0.72f + 0.22f * q.dot(axis[2]),
               0.72f + 0.2f * q.dot(axis[3]));
    for (const Marking& m : marks) {
      float d = 0, core = 0;  // distance to the marking's outline (<= 0 inside), to its core (0..1)
      switch (m.kind) {
        case Marking::Band:
          core = std::abs((p - m.points[0]).dot(m.points[1])) / m.radius;
          d = (core - 1) * m.radius;
          break;
        case Marking::Spot:
          core = (p - m.points[0]).norm() / m.radius;
          d = (core - 1) * m.radius;
          break;
        case Marking::Ring:
          core = std::abs((p - m.points[0]).norm() - m.radius) / m.width;
          d = (core - 1) * m.width;
          break;
        case Marking::Stroke: {
          float best = 1e30f;
          for (size_t i = 0; i + 1 < m.points.size(); ++i)
            best = std::min(best, segment_distance(p, m.points[i], m.points[i + 1]));
          core = best / m.radius;
          d = best - m.radius;
          break;
        }
      }
      const float alpha = std::clamp(0.5f - d / kEdge, 0.f, 1.f);
      if (alpha <= 0) continue;
      const V3 mc = m.colour * ((0.8f + 0.2f * (1 - std::min(core, 1.f))) * (0.92f + 0.08f * g1));
      c = (1 - alpha) * c + alpha * mc;
    }
    return c.cwiseMax(0.f).cwiseMin(1.f);
  }
};

struct Tile {
  int x0 = 0, y0 = 0, w = 0, h = 0;  // texels, border included
};

// Shelf packing, tallest first (ties by index, so the layout is deterministic). False if it does not fit.
bool pack(const std::vector<Patch>& patches, float density, std::vector<Tile>& tiles) {
  tiles.assign(patches.size(), {});
  std::vector<size_t> order(patches.size());
  for (size_t i = 0; i < patches.size(); ++i) {
    order[i] = i;
    tiles[i].w = std::max(4, int(std::ceil(patches[i].len_s * density))) + 2 * kPad;
    tiles[i].h = std::max(4, int(std::ceil(patches[i].len_t * density))) + 2 * kPad;
    if (tiles[i].w > kAtlas) return false;
  }
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return tiles[a].h > tiles[b].h; });
  int x = 0, y = 0, shelf = 0;
  for (size_t i : order) {
    if (x + tiles[i].w > kAtlas) x = 0, y += shelf, shelf = 0;
    tiles[i].x0 = x, tiles[i].y0 = y;
    x += tiles[i].w, shelf = std::max(shelf, tiles[i].h);
    if (y + tiles[i].h > kAtlas) return false;
  }
  return true;
}

struct GridVertex {
  V3 p, n;
  uint32_t patch;
  float s, t;
};

// The markings, placed on the visible surface (`anchors`: points with their normals).
std::vector<Marking> place_markings(const std::vector<std::pair<V3, V3>>& anchors, const Scheme& sc,
                                    const Look& look, Rng& rng) {
  const float D = 2 * sc.radius;
  const V3 palette[4] = {hsv(look.hue + 0.5f, 0.75f, 0.92f), hsv(look.hue, 0.08f, 0.97f),
                         hsv(look.hue + 0.33f, 0.8f, 0.78f), hsv(look.hue + 0.05f, 0.6f, 0.16f)};
  auto pick = [&](int k) {
    const V3 base = palette[k % 4];
    return (base * rng.range(0.85f, 1.05f)).cwiseMin(1.f).eval();
  };
  std::vector<Marking> marks;
  for (int k = 0; k < 2; ++k) {
    Marking b;
    b.kind = Marking::Band;
    b.points = {sc.centre + rng.range(-0.25f, 0.25f) * sc.radius * rng.direction(), rng.direction()};
    b.radius = rng.range(0.03f, 0.045f) * D;
    b.colour = pick(2 * k);
    marks.push_back(b);
  }
  // Farthest-point sampling from a seeded start: well spread, so every side gets some markings.
  const size_t count = std::min<size_t>(18, anchors.size());
  std::vector<float> dist(anchors.size(), 1e30f);
  size_t next = size_t(rng.uniform() * float(anchors.size())) % anchors.size();
  for (size_t k = 0; k < count; ++k) {
    const auto [p, n] = anchors[next];
    for (size_t i = 0; i < anchors.size(); ++i) dist[i] = std::min(dist[i], (anchors[i].first - p).norm());
    next = size_t(std::max_element(dist.begin(), dist.end()) - dist.begin());
    Marking m;
    m.colour = pick(int(k + k / 4) + 1);  // kinds and colours do not repeat in step
    if (k % 2 == 0) {
      m.kind = k % 4 == 0 ? Marking::Spot : Marking::Ring;
      m.points = {p};
      m.radius = rng.range(0.05f, 0.085f) * D;
      m.width = 0.018f * D;
    } else {
      // A letter-like stroke: segments in the tangent plane at p, turning by up to 120 degrees.
      m.kind = Marking::Stroke;
      V3 dir = rng.direction();
      dir = (dir - dir.dot(n) * n).normalized();
      if (!dir.allFinite()) dir = n.unitOrthogonal();
      m.points = {p};
      const int segments = 3 + int(rng.uniform() * 2);
      for (int s = 0; s < segments; ++s) {
        m.points.push_back(m.points.back() + rng.range(0.07f, 0.13f) * D * dir);
        dir = Eigen::AngleAxisf(rng.range(-2.1f, 2.1f), n) * dir;
      }
      m.radius = rng.range(0.017f, 0.024f) * D;
    }
    marks.push_back(m);
  }
  return marks;
}

}  // namespace

Mesh mesh_from_solids(const std::string& name, const std::vector<Solid>& solids, const Look& look) {
  std::vector<Patch> patches;
  std::vector<GridVertex> grid;
  std::vector<uint32_t> tris;
  constexpr float kTol = 0.01f;  // mm: corners on another solid's surface count as buried
  for (size_t si = 0; si < solids.size(); ++si)
    for (const Patch& pa : solids[si].patches) {
      const uint32_t pi = uint32_t(patches.size()), base = uint32_t(grid.size());
      patches.push_back(pa);
      for (int jt = 0; jt <= pa.nt; ++jt)
        for (int is = 0; is <= pa.ns; ++is) {
          GridVertex g{V3::Zero(), V3::Zero(), pi, float(is) / pa.ns, float(jt) / pa.nt};
          pa.at(g.s, g.t, g.p, g.n);
          grid.push_back(g);
        }
      auto id = [&](int is, int jt) { return base + uint32_t(jt * (pa.ns + 1) + is); };
      for (int jt = 0; jt < pa.nt; ++jt)
        for (int is = 0; is < pa.ns; ++is) {
          const uint32_t a = id(is, jt), b = id(is + 1, jt), c = id(is, jt + 1), d = id(is + 1, jt + 1);
          for (std::array<uint32_t, 3> tri :
               {std::array<uint32_t, 3>{a, b, d}, std::array<uint32_t, 3>{a, d, c}}) {
            const V3 &p0 = grid[tri[0]].p, &p1 = grid[tri[1]].p, &p2 = grid[tri[2]].p;
            const V3 cr = (p1 - p0).cross(p2 - p0);
            if (cr.norm() < 1e-6f) continue;  // the collapsed row at a pole or a disc centre
            // Wind counter-clockwise seen from outside, whatever the patch's parameter orientation.
            if (cr.dot(grid[tri[0]].n + grid[tri[1]].n + grid[tri[2]].n) < 0) std::swap(tri[1], tri[2]);
            bool buried = false;
            for (size_t o = 0; o < solids.size() && !buried; ++o)
              buried = o != si && solids[o].inside(p0, kTol) && solids[o].inside(p1, kTol) &&
                       solids[o].inside(p2, kTol);
            if (!buried) tris.insert(tris.end(), tri.begin(), tri.end());
          }
        }
    }

  // Keep the vertices the triangles use, in grid order.
  Mesh mesh;
  mesh.name = name;
  std::vector<uint32_t> remap(grid.size(), UINT32_MAX);
  std::vector<uint32_t> kept;
  for (uint32_t v : tris) remap[v] = 0;
  for (uint32_t v = 0; v < grid.size(); ++v)
    if (remap[v] == 0) remap[v] = uint32_t(kept.size()), kept.push_back(v);
  for (uint32_t v : tris) mesh.indices.push_back(remap[v]);
  for (uint32_t v : kept) mesh.positions.push_back(grid[v].p), mesh.normals.push_back(grid[v].n);
  mesh.colors.assign(kept.size(), V3::Ones());
  mesh.update_bounds();

  Scheme sc;
  sc.centre = mesh.centre;
  sc.radius = 0.5f * (mesh.bbox_max - mesh.bbox_min).norm();
  Rng rng(look.seed);
  sc.hue = look.hue;
  sc.phase = rng.range(0, 2 * kPi);
  for (V3& a : sc.axis) a = rng.direction();
  // Anchors: vertices not strictly inside another solid (straddling triangles keep buried corners).
  std::vector<std::pair<V3, V3>> anchors;
  for (uint32_t v : kept) {
    bool hidden = false;
    for (size_t o = 0; o < solids.size() && !hidden; ++o) hidden = solids[o].inside(grid[v].p, -0.5f);
    // Its own solid never counts: a surface point is not inside the solid shrunk by 0.5 mm.
    if (!hidden) anchors.push_back({grid[v].p, grid[v].n});
  }
  sc.marks = place_markings(anchors, sc, look, rng);

  // The atlas: the largest density (up to kMaxDensity) whose tiles fit.
  std::vector<Tile> tiles;
  float density = kMaxDensity;
  while (!pack(patches, density, tiles)) density *= 0.92f;
  cv::Mat tex(kAtlas, kAtlas, CV_8UC4, cv::Scalar(128, 128, 128, 255));
  for (size_t i = 0; i < patches.size(); ++i) {
    const Tile& t = tiles[i];
    for (int y = 0; y < t.h; ++y)
      for (int x = 0; x < t.w; ++x) {
        const float s = std::clamp((x + 0.5f - kPad) / float(t.w - 2 * kPad), 0.f, 1.f);
        const float tt = std::clamp((y + 0.5f - kPad) / float(t.h - 2 * kPad), 0.f, 1.f);
        V3 p, n;
        patches[i].at(s, tt, p, n);
        const V3 c = sc.colour(p) * 255.f + V3::Constant(0.5f);
        tex.at<cv::Vec4b>(t.y0 + y, t.x0 + x) = cv::Vec4b(uchar(c.x()), uchar(c.y()), uchar(c.z()), 255);
      }
  }
  for (uint32_t v : kept) {
    const GridVertex& g = grid[v];
    const Tile& t = tiles[g.patch];
    mesh.texcoords.emplace_back((t.x0 + kPad + g.s * (t.w - 2 * kPad)) / float(kAtlas),
                                (t.y0 + kPad + g.t * (t.h - 2 * kPad)) / float(kAtlas));
  }
  mesh.textures.push_back(tex);
  mesh.parts = {{0, uint32_t(mesh.indices.size()), 0}};

  const V3 shift = mesh.centre;
  for (V3& p : mesh.positions) p -= shift;
  mesh.update_bounds();
  mesh.validate(name);
  return mesh;
}

}  // namespace dpod::render::procedural
