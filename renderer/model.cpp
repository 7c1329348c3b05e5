#include "renderer/model.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cctype>
#include <cmath>
#include <filesystem>
#include <numeric>
#include <regex>
#include <sstream>

namespace dpod::render {

namespace fs = std::filesystem;

void Mesh::compute_normals() {
  normals.assign(positions.size(), Eigen::Vector3f::Zero());
  for (size_t t = 0; t + 2 < indices.size(); t += 3) {
    const uint32_t a = indices[t], b = indices[t + 1], c = indices[t + 2];
    // The cross product's length is twice the area: larger faces weigh more, slivers barely count.
    Eigen::Vector3f n = (positions[b] - positions[a]).cross(positions[c] - positions[a]);
    normals[a] += n;
    normals[b] += n;
    normals[c] += n;
  }
  for (auto& n : normals) {
    float len = n.norm();
    n = len > 0 ? Eigen::Vector3f(n / len) : Eigen::Vector3f(0, 0, 1);
  }
}

float max_pairwise_distance(const std::vector<Eigen::Vector3f>& points) {
  if (points.size() < 2) return 0;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& p : points) mean += p.cast<double>();
  const Eigen::Vector3f c = (mean / double(points.size())).cast<float>();
  std::vector<std::pair<float, uint32_t>> by_radius(points.size());
  for (uint32_t i = 0; i < points.size(); ++i) by_radius[i] = {(points[i] - c).norm(), i};
  std::sort(by_radius.begin(), by_radius.end(), [](auto& x, auto& y) { return x.first > y.first; });
  // |p_i - p_j| <= r_i + r_j: once the two largest remaining radii cannot beat the best, stop.
  float best = 0;
  for (size_t i = 0; i < by_radius.size(); ++i) {
    if (2 * by_radius[i].first <= best) break;
    const Eigen::Vector3f& pi = points[by_radius[i].second];
    for (size_t j = i + 1; j < by_radius.size(); ++j) {
      if (by_radius[i].first + by_radius[j].first <= best) break;
      best = std::max(best, (pi - points[by_radius[j].second]).norm());
    }
  }
  return best;
}

void Mesh::update_bounds() {
  if (positions.empty()) {
    bbox_min = bbox_max = centre = Eigen::Vector3f::Zero();
    diameter = 0;
    return;
  }
  bbox_min = bbox_max = positions[0];
  for (const auto& p : positions) {
    bbox_min = bbox_min.cwiseMin(p);
    bbox_max = bbox_max.cwiseMax(p);
  }
  centre = 0.5f * (bbox_min + bbox_max);
  diameter = max_pairwise_distance(positions);
}

void Mesh::validate(const std::string& file) const {
  const size_t n = positions.size();
  if (n == 0) throw ModelError(file, "the model has no vertices");
  if (indices.empty()) throw ModelError(file, "the model has no triangles");
  if (indices.size() % 3) throw ModelError(file, "the index count is not a multiple of 3");
  auto same = [&](size_t m, const char* what) {
    if (m != 0 && m != n)
      throw ModelError(file, std::string(what) + " count " + std::to_string(m) +
                                 " differs from the vertex count " + std::to_string(n));
  };
  same(normals.size(), "normal");
  same(colors.size(), "colour");
  same(texcoords.size(), "texture coordinate");
  same(correspondence.size(), "correspondence coordinate");
  for (size_t i = 0; i < n; ++i)
    if (!positions[i].allFinite())
      throw ModelError(file, "vertex " + std::to_string(i) + " has a non-finite coordinate (NaN or inf)");
  for (size_t i = 0; i < normals.size(); ++i)
    if (!normals[i].allFinite()) throw ModelError(file, "normal " + std::to_string(i) + " is not finite");
  for (size_t i = 0; i < texcoords.size(); ++i)
    if (!texcoords[i].allFinite())
      throw ModelError(file, "texture coordinate " + std::to_string(i) + " is not finite");
  for (size_t i = 0; i < indices.size(); ++i)
    if (indices[i] >= n)
      throw ModelError(file, "face " + std::to_string(i / 3) + " references vertex " +
                                 std::to_string(indices[i]) + " but there are only " + std::to_string(n) +
                                 " vertices");
  if (parts.empty()) throw ModelError(file, "the mesh has no parts");
  for (const auto& p : parts) {
    if (size_t(p.first_index) + p.index_count > indices.size() || p.index_count % 3)
      throw ModelError(file, "a mesh part's index range is out of bounds");
    if (p.texture >= int(textures.size())) throw ModelError(file, "a mesh part references a missing texture");
  }
}

Mesh load_model(const std::string& path) {
  std::string ext;
  auto dot = path.find_last_of('.');
  if (dot != std::string::npos) ext = path.substr(dot + 1);
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  if (ext == "ply") return load_ply(path);
  if (ext == "gltf" || ext == "glb") return load_gltf(path);
  throw ModelError(path, "unknown model format '." + ext + "' (expected .ply, .gltf or .glb)");
}

std::vector<ModelSource> list_model_sources(const std::string& arg) {
  std::vector<std::string> files;
  if (fs::is_directory(arg)) {
    for (const auto& e : fs::directory_iterator(arg)) {
      std::string ext = e.path().extension().string();
      std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
      if (e.is_regular_file() && (ext == ".ply" || ext == ".gltf" || ext == ".glb")) files.push_back(e.path().string());
    }
    std::sort(files.begin(), files.end());
    if (files.empty()) throw std::runtime_error(arg + ": no .ply, .gltf or .glb models in this folder");
  } else {
    std::stringstream ss(arg);
    std::string f;
    while (std::getline(ss, f, ','))
      if (!f.empty()) files.push_back(f);
  }
  std::vector<ModelSource> out;
  const std::regex bop("obj_0*([0-9]+)");
  for (size_t i = 0; i < files.size(); ++i) {
    if (!fs::exists(files[i])) throw std::runtime_error(files[i] + ": no such model file");
    ModelSource s{files[i], fs::path(files[i]).stem().string(), static_cast<int>(i + 1)};
    std::smatch m;
    if (std::regex_match(s.name, m, bop)) s.obj_id = std::stoi(m[1]);
    out.push_back(s);
  }
  for (size_t i = 0; i < out.size(); ++i)
    for (size_t j = i + 1; j < out.size(); ++j)
      if (out[i].obj_id == out[j].obj_id)
        throw std::runtime_error("two models have object id " + std::to_string(out[i].obj_id) + ": " + out[i].path +
                                 " and " + out[j].path);
  if (out.size() > 254) throw std::runtime_error("at most 254 objects per model");
  return out;
}

}  // namespace dpod::render
