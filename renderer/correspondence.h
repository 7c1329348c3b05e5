// DPOD correspondence models: every surface point of an object gets a colour code from which its 3D model
// point can be recovered. Spherical and cylindrical projections around the model centre give two 8-bit
// classes (u, v) (DPOD's choice: the network classifies 256 bins per channel); UVW gives three channels,
// the normalised x, y, z in the model's bounding box, and decodes analytically.
//
// Class of a continuous coordinate c: floor(c * 256), with u wrapped to [0, 1) for the projections whose u
// is an angle. The renderer's fragment shader and the table below use exactly this rule.
#pragma once
#include <optional>
#include <string>

#include "pose/correspondence_table.h"
#include "renderer/model.h"

namespace dpod::render {

enum class Projection { Spherical, Cylindrical, UVW };
Projection parse_projection(const std::string& name);  // "spherical", "cylindrical", "uvw"
const char* projection_name(Projection p);

constexpr int kClasses = 256;

// The continuous class of a coordinate in [0, 1) (u may lie in [1, 2) on seam duplicates: wrap first).
inline int to_class(float c, bool wrap) {
  if (wrap) c -= std::floor(c);
  int k = int(std::floor(c * kClasses));
  return k < 0 ? 0 : (k >= kClasses ? kClasses - 1 : k);
}

struct CorrespondenceModel {
  Projection projection = Projection::Spherical;
  Eigen::Vector3f centre = Eigen::Vector3f::Zero();  // projection centre (bbox centre), mm
  Eigen::Vector3f bbox_min = Eigen::Vector3f::Zero(), bbox_size = Eigen::Vector3f::Ones();  // for UVW and v
  // The model with `correspondence` filled; for spherical/cylindrical, vertices of triangles that cross the
  // u seam are duplicated with u + 1 so that interpolation across the seam is continuous.
  Mesh mesh;
  // (u, v) -> 3D point for spherical/cylindrical; empty (size 0) for UVW, which decodes analytically.
  pose::CorrespondenceTable table;
  size_t occupied_cells = 0;   // valid table cells
  size_t ambiguous_cells = 0;  // cells that several distinct surface layers project into (concavities)

  bool wraps_u() const { return projection != Projection::UVW; }
  // Continuous (u, v, w) of a model point (w = 0 except UVW); u in [0, 1).
  Eigen::Vector3f encode(const Eigen::Vector3f& p) const;
  // The 3D model point (mm) of a class triple; w is ignored except for UVW. nullopt for invalid cells.
  std::optional<Eigen::Vector3f> decode(int u, int v, int w = 0) const;
};

// Builds the correspondence model and, for the 2-channel projections, fills the 256x256 table by
// rasterising every triangle in the (u, v) domain (see correspondence.cpp for the coverage rule).
CorrespondenceModel make_correspondence_model(const Mesh& mesh, Projection projection);

// A 256x256 RGB8 picture of the table: each valid cell coloured by its 3D point normalised to the bbox,
// invalid cells black. Row = v class, column = u class.
cv::Mat table_image(const CorrespondenceModel& model);
// A 256x256 RGBA8 texture whose texel (u, v) holds (u class, v class, 0, 255): the correspondence map as
// an ordinary base-colour texture for glTF viewers (with NEAREST filtering and REPEAT wrap on u).
cv::Mat class_texture();

// Writes the correspondence model as glTF 2.0 (positions in metres per the spec, NORMAL, COLOR_0 = (u, v,
// w), TEXCOORD_0 = (u, v) with the class texture as base colour). Throws std::runtime_error on failure.
void write_correspondence_gltf(const CorrespondenceModel& model, const std::string& path);

}  // namespace dpod::render
