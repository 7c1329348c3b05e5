// dpod make-objects: writes the project's own demo objects (renderer/procedural_objects) as BOP-style models:
// obj_000001.gltf .. obj_000004.gltf (self-contained glTF 2.0, textured) and models_info.json (diameter and
// bounding box in mm, no symmetries), so that `dpod train --models DIR` takes them like any BOP models
// folder. assets/objects/ is this command's output.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "cli.h"
#include "renderer/procedural_objects.h"

namespace fs = std::filesystem;
using namespace dpod;

namespace {

// BOP's models_info.json, written atomically like the models.
void write_models_info(const std::vector<render::NamedMesh>& objects, const fs::path& path) {
  nlohmann::ordered_json info;
  for (size_t i = 0; i < objects.size(); ++i) {
    const render::Mesh& m = objects[i].mesh;
    const Eigen::Vector3f size = m.bbox_max - m.bbox_min;
    // Rounded to 1 um: the file stays readable and still exact far below any pose tolerance.
    auto um = [](float mm) { return std::round(double(mm) * 1000.0) / 1000.0; };
    info[std::to_string(i + 1)] = {{"diameter", um(m.diameter)},  {"min_x", um(m.bbox_min.x())},
                                   {"min_y", um(m.bbox_min.y())}, {"min_z", um(m.bbox_min.z())},
                                   {"size_x", um(size.x())},      {"size_y", um(size.y())},
                                   {"size_z", um(size.z())}};
  }
  const fs::path tmp = path.string() + ".tmp";
  {
    std::ofstream f(tmp);
    f << info.dump(2) << "\n";
    f.close();
    if (!f) throw std::runtime_error(tmp.string() + ": could not write the file");
  }
  fs::rename(tmp, path);
}

}  // namespace

DPOD_COMMAND("make-objects", "--out DIR",
             "Build the project's own textured demo objects: obj_00000N.gltf and models_info.json in DIR",
             [](const cli::Args& a) {
               a.allow_only({"out"});
               const fs::path out = a.required("out");
               fs::create_directories(out);
               const auto objects = render::build_demo_objects();
               std::printf("%-8s %-16s %9s %9s %13s  %s\n", "obj_id", "file", "triangles", "vertices",
                           "diameter_mm", "name");
               for (size_t i = 0; i < objects.size(); ++i) {
                 char file[32];
                 std::snprintf(file, sizeof file, "obj_%06zu.gltf", i + 1);
                 const render::Mesh& m = objects[i].mesh;
                 render::save_gltf(m, (out / file).string());
                 std::printf("%-8zu %-16s %9zu %9zu %13.2f  %s\n", i + 1, file, m.triangle_count(),
                             m.vertex_count(), m.diameter, objects[i].name.c_str());
               }
               write_models_info(objects, out / "models_info.json");
               std::printf("wrote %zu objects and models_info.json to %s\n", objects.size(), out.c_str());
               return 0;
             });
