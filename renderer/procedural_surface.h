// Internal to the procedural demo objects (procedural_objects.cpp): solids described by parametric surface
// patches, and their conversion into one textured Mesh whose colour is a function of the 3D point.
#pragma once
#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "renderer/model.h"

namespace dpod::render::procedural {

using V3 = Eigen::Vector3f;
using M3 = Eigen::Matrix3f;
constexpr float kPi = 3.14159265358979f;

// A surface patch: point and outward normal at (s, t) in [0, 1]^2, triangulated on `ns` x `nt` grid cells;
// `len_s`, `len_t` (mm, the longest iso-line in each direction) size its texture tile.
struct Patch {
  std::function<void(float s, float t, V3& p, V3& n)> at;
  int ns = 1, nt = 1;
  float len_s = 1, len_t = 1;
};

struct Solid {
  std::vector<Patch> patches;
  // Point-in-solid test; tol > 0 widens the solid (inclusive test), tol < 0 shrinks it (strict test).
  std::function<bool(const V3&, float tol)> inside;
};

// How an object is coloured: the centre of its hue family (0..1, HSV) and the seed placing its markings.
struct Look {
  float hue = 0;
  uint32_t seed = 1;
};

// Triangulates every patch, drops triangles buried in another solid (all three corners inside it, which for
// convex solids means the whole triangle is), bakes the look into an atlas texture (one tile per patch) and
// centres the mesh at its bounding-box centre. One part, white vertex colours, texture 0.
Mesh mesh_from_solids(const std::string& name, const std::vector<Solid>& solids, const Look& look);

}  // namespace dpod::render::procedural
