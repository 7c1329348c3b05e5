// Small analytic meshes for the renderer tests.
#pragma once
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <string>

#include "renderer/model.h"
#include "runtime/device.h"

namespace dpod::render::test {

inline Mesh finish(Mesh m, const char* name) {
  m.name = name;
  if (m.colors.empty()) m.colors.assign(m.positions.size(), Eigen::Vector3f(0.8f, 0.6f, 0.4f));
  m.parts = {{0, uint32_t(m.indices.size()), -1}};
  if (m.normals.empty()) m.compute_normals();
  m.update_bounds();
  return m;
}

// A square of side `size` mm in the model z = 0 plane, centred at the origin, n x n quads.
inline Mesh plane(float size, int n = 4) {
  Mesh m;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i)
      m.positions.emplace_back(size * (float(i) / n - 0.5f), size * (float(j) / n - 0.5f), 0.f);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      uint32_t a = j * (n + 1) + i, b = a + 1, c = a + n + 1, d = c + 1;
      m.indices.insert(m.indices.end(), {a, b, d, a, d, c});
    }
  return finish(m, "plane");
}

// A unit icosphere scaled to `radius` mm, subdivided `levels` times.
inline Mesh sphere(float radius, int levels = 4) {
  Mesh m;
  const float t = (1.f + std::sqrt(5.f)) / 2.f;
  std::vector<Eigen::Vector3f> v = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0},
                                    {0, -1, t}, {0, 1, t}, {0, -1, -t}, {0, 1, -t},
                                    {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  std::vector<uint32_t> f = {0, 11, 5,  0, 5,  1, 0, 1, 7, 0, 7,  10, 0, 10, 11, 1, 5, 9, 5, 11,
                             4, 11, 10, 2, 10, 7, 6, 7, 1, 8, 3,  9,  4, 3,  4,  2, 3, 2, 6, 3,
                             6, 8,  3,  8, 9,  4, 9, 5, 2, 4, 11, 6,  2, 10, 8,  6, 7, 9, 8, 1};
  for (auto& p : v) p.normalize();
  for (int l = 0; l < levels; ++l) {
    std::map<std::pair<uint32_t, uint32_t>, uint32_t> mid;
    auto midpoint = [&](uint32_t a, uint32_t b) {
      auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      v.push_back((v[a] + v[b]).normalized());
      return mid[key] = uint32_t(v.size() - 1);
    };
    std::vector<uint32_t> g;
    for (size_t i = 0; i < f.size(); i += 3) {
      uint32_t a = f[i], b = f[i + 1], c = f[i + 2], ab = midpoint(a, b), bc = midpoint(b, c),
               ca = midpoint(c, a);
      g.insert(g.end(), {a, ab, ca, b, bc, ab, c, ca, bc, ab, bc, ca});
    }
    f = g;
  }
  for (auto& p : v) m.positions.push_back(p * radius), m.normals.push_back(p);
  m.indices = f;
  return finish(m, "sphere");
}

inline const char* shared_dir() {
  return std::getenv("DPOD_SHARED");
}

// ../shared/datasets/lmo when DPOD_SHARED points at it (with the test scene), else empty.
inline std::filesystem::path lmo_dir() {
  const char* s = shared_dir();
  if (!s || !std::filesystem::is_directory(s)) return {};
  const std::filesystem::path p = std::filesystem::path(s) / "datasets" / "lmo";
  return std::filesystem::exists(p / "test/000002/scene_gt_info.json") ? p : std::filesystem::path();
}

// One Vulkan device for all renderer tests (an instance per test file would be slow on lavapipe).
inline vk::Device& device() {
  static vk::Device d;
  return d;
}

}  // namespace dpod::render::test
