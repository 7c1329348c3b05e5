// Builds the demo objects (see procedural_objects.h). Each object is a union of simple solids (boxes,
// cylinders, ellipsoids, a tube arc, planar quads of an extrusion). Every solid's surface is a set of
// parametric patches (s, t) in [0, 1]^2, triangulated on a grid and given its own tile of the texture atlas.
// Triangles buried in another solid (all three corners inside it) are dropped, so the internal faces where
// parts meet neither waste triangles nor become surface layers of the correspondence table; triangles that
// straddle a junction stay, their buried half hidden by the other solid.
#include "renderer/procedural_objects.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <random>

#include "renderer/procedural_surface.h"

namespace dpod::render {
namespace {

using namespace procedural;

M3 rotation(const V3& axis, float degrees) {
  return Eigen::AngleAxisf(degrees * kPi / 180.f, axis.normalized()).toRotationMatrix();
}

int cells(float length, float spacing, int at_least) {
  return std::max(at_least, int(std::ceil(length / spacing)));
}

// A planar parallelogram p00 + s (p10 - p00) + t (p01 - p00).
Patch quad(const V3& p00, const V3& p10, const V3& p01, const V3& normal, float spacing) {
  Patch q;
  const V3 ds = p10 - p00, dt = p01 - p00, n = normal.normalized();
  q.at = [=](float s, float t, V3& p, V3& nn) { p = p00 + s * ds + t * dt, nn = n; };
  q.len_s = ds.norm(), q.len_t = dt.norm();
  q.ns = cells(q.len_s, spacing, 1), q.nt = cells(q.len_t, spacing, 1);
  return q;
}

Solid box(const V3& c, const V3& h, const M3& R, float spacing) {
  Solid b;
  for (int k = 0; k < 3; ++k)
    for (float sign : {-1.f, 1.f}) {
      const int a = (k + 1) % 3, bb = (k + 2) % 3;
      V3 l00 = V3::Zero(), ea = V3::Zero(), eb = V3::Zero(), nk = V3::Zero();
      l00[k] = sign * h[k], l00[a] = -h[a], l00[bb] = -h[bb];
      ea[a] = 2 * h[a], eb[bb] = 2 * h[bb], nk[k] = sign;
      b.patches.push_back(quad(c + R * l00, c + R * (l00 + ea), c + R * (l00 + eb), R * nk, spacing));
    }
  b.inside = [=](const V3& p, float tol) {
    const V3 l = R.transpose() * (p - c);
    return (l.cwiseAbs() - h).maxCoeff() <= tol;
  };
  return b;
}

// Axis = R's z column, through c, from -half to +half; both caps (a buried one is dropped later).
Solid cylinder(const V3& c, const M3& R, float r, float half, float spacing) {
  Solid cy;
  const int na = cells(2 * kPi * r, spacing, 12);
  Patch side;
  side.at = [=](float s, float t, V3& p, V3& n) {
    const float a = 2 * kPi * (s >= 1 ? 0.f : s);  // the seam closes exactly
    n = R * V3(std::cos(a), std::sin(a), 0);
    p = c + R * V3(r * std::cos(a), r * std::sin(a), half * (2 * t - 1));
  };
  side.ns = na, side.nt = cells(2 * half, spacing, 1), side.len_s = 2 * kPi * r, side.len_t = 2 * half;
  cy.patches.push_back(side);
  for (float sign : {-1.f, 1.f}) {
    Patch cap;
    cap.at = [=](float s, float t, V3& p, V3& n) {
      const float a = 2 * kPi * (s >= 1 ? 0.f : s);
      n = R * V3(0, 0, sign);
      p = c + R * V3(r * t * std::cos(a), r * t * std::sin(a), sign * half);
    };
    cap.ns = na, cap.nt = cells(r, spacing, 2), cap.len_s = 2 * kPi * r, cap.len_t = r;
    cy.patches.push_back(cap);
  }
  cy.inside = [=](const V3& p, float tol) {
    const V3 l = R.transpose() * (p - c);
    return std::hypot(l.x(), l.y()) <= r + tol && std::abs(l.z()) <= half + tol;
  };
  return cy;
}

Solid ellipsoid(const V3& c, const V3& radii, const M3& R, float spacing) {
  Solid e;
  Patch p;
  p.at = [=](float s, float t, V3& x, V3& n) {
    const float a = 2 * kPi * (s >= 1 ? 0.f : s), b = kPi * (t - 0.5f);
    const float cb = (t <= 0 || t >= 1) ? 0.f : std::cos(b);  // exact poles
    const V3 l(radii.x() * cb * std::cos(a), radii.y() * cb * std::sin(a), radii.z() * std::sin(b));
    x = c + R * l;
    n = (R * l.cwiseQuotient(radii.cwiseProduct(radii))).normalized();
  };
  const float equator = kPi * (radii.x() + radii.y()), meridian = kPi * 0.5f * (radii.x() + radii.z());
  p.ns = cells(equator, spacing, 12), p.nt = cells(meridian, spacing, 6);
  p.len_s = equator, p.len_t = meridian;
  e.patches.push_back(p);
  e.inside = [=](const V3& x, float tol) {
    const V3 l = R.transpose() * (x - c);
    return l.cwiseQuotient(radii + V3::Constant(tol)).squaredNorm() <= 1.f;
  };
  return e;
}

// A tube of radius r around the arc of radius A in the local x-z plane, angles a0..a1 from local x towards
// z; open ends (bury them in another solid).
Solid tube_arc(const V3& c, const M3& R, float A, float r, float a0, float a1, float spacing) {
  Solid tb;
  Patch p;
  p.at = [=](float s, float t, V3& x, V3& n) {
    const float a = a0 + (a1 - a0) * s, b = 2 * kPi * (t >= 1 ? 0.f : t);
    const V3 radial(std::cos(a), 0, std::sin(a)), ln = std::cos(b) * radial + std::sin(b) * V3::UnitY();
    x = c + R * (A * radial + r * ln);
    n = R * ln;
  };
  p.len_s = A * std::abs(a1 - a0), p.len_t = 2 * kPi * r;
  p.ns = cells(p.len_s, spacing, 8), p.nt = cells(p.len_t, spacing, 8);
  tb.patches.push_back(p);
  tb.inside = [=](const V3& x, float tol) {
    const V3 l = R.transpose() * (x - c);
    float a = std::atan2(l.z(), l.x());
    if (a < std::min(a0, a1) - 1e-4f) a += 2 * kPi;  // angles may run past pi
    if (a < std::min(a0, a1) || a > std::max(a0, a1)) return false;
    return std::hypot(std::hypot(l.x(), l.z()) - A, l.y()) <= r + tol;
  };
  return tb;
}

// Rotation taking the local z axis onto `dir` (cylinder axes).
M3 z_to(const V3& dir) {
  return Eigen::Quaternionf::FromTwoVectors(V3::UnitZ(), dir.normalized()).toRotationMatrix();
}

const M3 I = M3::Identity();

// A toy robot, z up: box body and head (head off-centre), legs of different size, the left arm hanging with
// a round hand, the right arm raised forwards, an antenna off the head's centre. Parts overlap by 2-3 mm so
// that junctions have no gap.
std::vector<Solid> robot(float s) {
  const V3 shoulder(44, 0, 32), arm = V3(0.25f, -0.75f, 0.6f).normalized();
  return {box({0, 0, 0}, {40, 27, 46}, I, s),
          box({7, -2, 63}, {25, 22, 19}, I, s),
          cylinder({18, 8, 90}, I, 3.5f, 10, s),
          ellipsoid({18, 8, 104}, {7, 7, 7}, I, s),
          cylinder({-48, 0, 5}, I, 11, 36, s),
          ellipsoid({-48, 0, -35}, {13, 12, 11}, I, s),
          cylinder(shoulder + 33 * arm, z_to(arm), 11, 35, s),
          box({-18, 2, -64}, {13, 16, 20}, I, s),
          box({19, -6, -62}, {14, 15, 18}, I, s)};
}

// A mug full to 12 mm below the rim (7 mm wall) and a D-shaped handle whose tube ends inside the wall. Full,
// not empty: an empty mug's inner wall and bottom lie behind the outer ones in every (u, v) projection about
// its centre, and the table can keep only one of the two layers.
std::vector<Solid> mug(float s) {
  const float R = 44, r = 37, H = 102, B = H - 12;
  Solid cup;
  auto ring = [=](float radius, float z0, float z1, float out) {  // side wall, out = +1 or -1
    Patch p;
    p.at = [=](float u, float t, V3& x, V3& n) {
      const float a = 2 * kPi * (u >= 1 ? 0.f : u);
      n = out * V3(std::cos(a), std::sin(a), 0);
      x = V3(radius * std::cos(a), radius * std::sin(a), z0 + (z1 - z0) * t);
    };
    p.ns = cells(2 * kPi * R, s, 12), p.nt = cells(z1 - z0, s, 1);
    p.len_s = 2 * kPi * radius, p.len_t = z1 - z0;
    return p;
  };
  auto disc = [=](float r0, float r1, float z, float up) {  // annulus (r0 = 0: disc) facing +-z
    Patch p;
    p.at = [=](float u, float t, V3& x, V3& n) {
      const float a = 2 * kPi * (u >= 1 ? 0.f : u), rr = r0 + (r1 - r0) * t;
      n = V3(0, 0, up);
      x = V3(rr * std::cos(a), rr * std::sin(a), z);
    };
    p.ns = cells(2 * kPi * R, s, 12), p.nt = cells(r1 - r0, s, 2);
    p.len_s = 2 * kPi * r1, p.len_t = r1 - r0;
    return p;
  };
  // All five share the angular grid (ns from the outer radius), so the rims meet vertex to vertex.
  cup.patches = {ring(R, 0, H, 1), disc(0, R, 0, -1), disc(r, R, H, 1), ring(r, B, H, -1), disc(0, r, B, 1)};
  cup.inside = [=](const V3& x, float tol) {
    const float rr = std::hypot(x.x(), x.y());
    return rr <= R + tol && x.z() >= -tol && x.z() <= H + tol && !(rr < r - tol && x.z() > B + tol);
  };
  const float a = 100 * kPi / 180;  // past +-90 degrees: the ends sit in the wall, between r and R
  return {cup, tube_arc({R, 0, 54}, I, 30, 7, -a, a, s)};
}

// An L-shaped bracket: the L (long arm along x, short arm up z) extruded 64 mm along y, a round boss on
// the long arm and a peg out of the short arm's outer face.
std::vector<Solid> bracket(float s) {
  const float Y = 32;
  // The outline counter-clockwise in (x, z), split where the caps' rectangles meet, so cap and wall grids
  // share their vertices.
  const std::vector<Eigen::Vector2f> L = {{0, 0},   {40, 0},   {150, 0}, {150, 35},
                                          {40, 35}, {40, 100}, {0, 100}, {0, 35}};
  Solid l;
  auto at = [](const Eigen::Vector2f& q, float y) { return V3(q.x(), y, q.y()); };
  for (size_t i = 0; i < L.size(); ++i) {
    const Eigen::Vector2f p = L[i], q = L[(i + 1) % L.size()], d = q - p;
    l.patches.push_back(quad(at(p, -Y), at(q, -Y), at(p, Y), V3(d.y(), 0, -d.x()), s));
  }
  const Eigen::Vector4f rects[3] = {{0, 0, 40, 35}, {40, 0, 150, 35}, {0, 35, 40, 100}};  // x0 z0 x1 z1
  for (const auto& r : rects)
    for (float y : {-Y, Y})
      l.patches.push_back(quad(V3(r[0], y, r[1]), V3(r[2], y, r[1]), V3(r[0], y, r[3]), V3(0, y, 0), s));
  l.inside = [=](const V3& x, float tol) {
    if (std::abs(x.y()) > Y + tol) return false;
    for (const auto& r : rects)
      if (x.x() >= r[0] - tol && x.x() <= r[2] + tol && x.z() >= r[1] - tol && x.z() <= r[3] + tol)
        return true;
    return false;
  };
  return {l, cylinder({112, 4, 43}, I, 13, 10, s), cylinder({-9, 8, 78}, z_to(V3::UnitX()), 9, 11, s)};
}

// A duck: ellipsoids for body, tail (tilted up), neck, head (shifted to one side), beak and two wings of
// different size and angle.
std::vector<Solid> duck(float s) {
  const V3 y = V3::UnitY(), x = V3::UnitX();
  return {ellipsoid({0, 0, 0}, {70, 46, 40}, I, s),
          ellipsoid({-64, 0, 20}, {26, 20, 9}, rotation(y, 30), s),
          ellipsoid({44, 4, 34}, {18, 17, 26}, I, s),
          ellipsoid({52, 8, 62}, {29, 26, 25}, I, s),
          ellipsoid({81, 9, 57}, {20, 13, 6}, rotation(y, 10), s),
          ellipsoid({-8, -41, 8}, {42, 9, 20}, rotation(y, 12) * rotation(x, -10), s),
          ellipsoid({-2, 41, 12}, {36, 9, 18}, rotation(y, -8), s)};
}

}  // namespace

std::vector<Mesh> build_distractors(int count, uint32_t seed) {
  // Our own mapping from raw mt19937 outputs to floats (as the demo objects), so the shapes are the same
  // on every standard library.
  std::mt19937 rng(seed);
  auto uniform = [&](float lo, float hi) { return lo + (hi - lo) * float(rng() >> 8) * (1.f / 16777216.f); };
  auto random_rotation = [&] {  // Shoemake's uniform quaternion
    const float u1 = uniform(0, 1), u2 = uniform(0, 2 * kPi), u3 = uniform(0, 2 * kPi);
    const float a = std::sqrt(1 - u1), b = std::sqrt(u1);
    return Eigen::Quaternionf(a * std::sin(u2), a * std::cos(u2), b * std::sin(u3), b * std::cos(u3))
        .toRotationMatrix();
  };
  std::vector<Mesh> out;
  for (int i = 0; i < count; ++i) {
    const float size = uniform(25, 110);  // the first solid's largest half-extent, mm
    std::vector<Solid> solids;
    const int parts = 1 + int(rng() % 3);
    for (int k = 0; k < parts; ++k) {
      // Later parts smaller, overlapping the first so the union stays one piece. (One draw per statement:
      // the order of a call's arguments is unspecified.)
      const float s = k == 0 ? size : size * uniform(0.3f, 0.7f);
      V3 c = V3::Zero();
      if (k > 0)
        for (int d = 0; d < 3; ++d) c[d] = uniform(-0.6f, 0.6f) * size;
      const M3 R = random_rotation();
      const float spacing = std::max(4.f, s / 5);  // coarse: a few hundred triangles per part
      const uint32_t kind = rng() % 3;
      const float e1 = uniform(0.2f, 1), e2 = uniform(0.2f, 1);
      if (kind == 0)
        solids.push_back(box(c, V3(s, s * e1, s * e2), R, spacing));
      else if (kind == 1)
        solids.push_back(cylinder(c, R, s * 0.8f * e1, s, spacing));
      else
        solids.push_back(ellipsoid(c, V3(s, s * std::max(e1, 0.3f), s * std::max(e2, 0.3f)), R, spacing));
    }
    out.push_back(
        mesh_from_solids("distractor_" + std::to_string(i), solids, {uniform(0, 1), uint32_t(rng())}));
  }
  return out;
}

std::vector<NamedMesh> build_demo_objects() {
  // Hues far apart (blue, crimson, green, yellow): each object's gradient spans +-0.1 around its hue.
  const struct {
    const char* name;
    std::vector<Solid> (*make)(float spacing);
    float spacing;  // mm between grid lines, per object so that each has 3.5-5.5k triangles
    Look look;
  } objects[] = {{"robot", robot, 5.5f, {0.60f, 101}},
                 {"mug", mug, 6.f, {0.95f, 202}},
                 {"bracket", bracket, 5.f, {0.36f, 303}},
                 {"duck", duck, 6.f, {0.15f, 404}}};
  std::vector<NamedMesh> out;
  for (const auto& o : objects) out.push_back({o.name, mesh_from_solids(o.name, o.make(o.spacing), o.look)});
  return out;
}

}  // namespace dpod::render
