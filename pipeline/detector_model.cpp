#include "pipeline/detector_model.h"

#include <algorithm>
#include <filesystem>
#include <regex>
#include <sstream>
#include <stdexcept>

namespace dpod::render {
namespace fs = std::filesystem;

const ModelObject* DetectorModel::by_class(int class_id) const {
  for (const auto& o : objects)
    if (o.class_id == class_id) return &o;
  return nullptr;
}

net::Description detector_description(const DetectorModel& m) {
  net::Description d = m.network;
  d.metadata["format"] = "dpod-model";
  nlohmann::json objs = nlohmann::json::array();
  for (const auto& o : m.objects) {
    objs.push_back({{"class_id", o.class_id}, {"obj_id", o.obj_id}, {"name", o.name}, {"source", o.source},
                    {"diameter", o.diameter}, {"symmetric", o.symmetric},
                    {"projection", projection_name(o.projection)}, {"table_size", o.table.size}});
    if (!o.symmetries.empty()) {
      nlohmann::json& sym = objs.back()["symmetries_discrete"];
      for (const Eigen::Matrix4d& S : o.symmetries) {
        std::vector<double> row_major;
        for (int r = 0; r < 4; ++r)
          for (int c = 0; c < 4; ++c) row_major.push_back(S(r, c));
        sym.push_back(row_major);
      }
    }
    const std::string key = "table/" + std::to_string(o.class_id);
    std::vector<float> pts, valid;
    pts.reserve(o.table.points.size() * 3);
    for (const auto& p : o.table.points) pts.insert(pts.end(), {p.x(), p.y(), p.z()});
    for (uint8_t v : o.table.valid) valid.push_back(v ? 1.0f : 0.0f);
    d.blobs[key + "/points"] = std::move(pts);
    d.blobs[key + "/valid"] = std::move(valid);
  }
  d.metadata["objects"] = objs;
  return d;
}

DetectorModel detector_model_from(net::Description d, const std::string& what) {
  if (d.metadata.value("format", std::string()) != "dpod-model")
    throw std::runtime_error(what + ": a network file but not a dpod model (no \"format\": \"dpod-model\")");
  DetectorModel m;
  try {
    for (const auto& j : d.metadata.at("objects")) {
      ModelObject o;
      o.class_id = j.at("class_id").get<int>();
      o.obj_id = j.at("obj_id").get<int>();
      o.name = j.value("name", std::string());
      o.source = j.value("source", std::string());
      o.diameter = j.at("diameter").get<double>();
      o.symmetric = j.value("symmetric", false);
      for (const auto& s : j.value("symmetries_discrete", nlohmann::json::array())) {
        const std::vector<double> v = s.get<std::vector<double>>();
        if (v.size() != 16)
          throw std::runtime_error("a symmetry of object " + std::to_string(o.obj_id) + " is not 4x4");
        Eigen::Matrix4d S;
        for (int r = 0; r < 4; ++r)
          for (int c = 0; c < 4; ++c) S(r, c) = v[size_t(4 * r + c)];
        o.symmetries.push_back(S);
      }
      o.projection = parse_projection(j.value("projection", std::string("spherical")));
      const int size = j.value("table_size", 256);
      const std::string key = "table/" + std::to_string(o.class_id);
      auto pi = d.blobs.find(key + "/points"), vi = d.blobs.find(key + "/valid");
      if (pi == d.blobs.end() || vi == d.blobs.end())
        throw std::runtime_error("object " + std::to_string(o.obj_id) + " has no correspondence table");
      const size_t cells = static_cast<size_t>(size) * size;
      if (pi->second.size() != cells * 3 || vi->second.size() != cells)
        throw std::runtime_error("object " + std::to_string(o.obj_id) + ": correspondence table of the wrong size");
      o.table = pose::CorrespondenceTable::empty(size);
      for (size_t c = 0; c < cells; ++c) {
        o.table.points[c] = Eigen::Vector3f(pi->second[3 * c], pi->second[3 * c + 1], pi->second[3 * c + 2]);
        o.table.valid[c] = vi->second[c] != 0.0f;
      }
      m.objects.push_back(std::move(o));
    }
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(what + ": malformed object list: " + e.what());
  } catch (const std::runtime_error& e) {
    throw std::runtime_error(what + ": " + e.what());
  }
  if (m.objects.empty()) throw std::runtime_error(what + ": the model has no objects");
  for (auto it = d.blobs.begin(); it != d.blobs.end();)
    it = it->first.rfind("table/", 0) == 0 ? d.blobs.erase(it) : std::next(it);
  m.network = std::move(d);
  return m;
}

DetectorModel load_detector_model(const std::string& path) {
  return detector_model_from(net::load(path), path);
}

void save_detector_model(const DetectorModel& m, const std::string& path) { net::save(detector_description(m), path); }


}  // namespace dpod::render
