// DPOD correspondence models: every surface point of an object gets a colour code from which its 3D model
// point can be recovered. Spherical and cylindrical projections around a centre give two 8-bit classes
// (u, v) (DPOD's choice: the network classifies 256 bins per channel); UVW gives three channels,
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

// Auto: of the spherical and cylindrical variants tried (see CorrespondenceOptions), the one whose table
// leaves the least surface area on layers it does not keep (wrong_layer_area; fewer layered cells on ties).
// Measured on LM-O that ranks better than the layered-cell count (oracle ADD(-S) with decoded points, --noise
// 2 --outliers 0.3: 96.5% vs 92.9%). A built model always holds the projection actually used, never Auto.
enum class Projection { Spherical, Cylindrical, UVW, Auto };
Projection parse_projection(const std::string& name);  // "spherical", "cylindrical", "uvw", "auto"
const char* projection_name(Projection p);

// The projection centre: the bounding-box centre, the vertex mean, the area-weighted surface centroid, or
// (Auto) whichever of the three gives the table the least wrong-layer area (as for Projection::Auto).
enum class CentreChoice { Bbox, VertexMean, SurfaceCentroid, Auto };
CentreChoice parse_centre_choice(const std::string& name);  // "bbox", "mean", "centroid", "auto"
const char* centre_choice_name(CentreChoice c);

// Which layer a table cell keeps when several surface layers project into it: the outermost (farthest from
// the centre) or the one with the largest surface area inside the cell, i.e. the layer most pixels show.
// LargestArea measured better on LM-O (oracle, decoded points, spherical about the bbox centre: 98.0% vs
// 97.4% clean; auto projection and centre, noisy: 96.5% vs 86.1%).
enum class LayerChoice { Outermost, LargestArea };

struct CorrespondenceOptions {
  Projection projection = Projection::Auto;
  CentreChoice centre = CentreChoice::Auto;
  // Cylindrical: the axis (through the centre) is the model z axis or one of the surface's three principal
  // axes, whichever gives the least wrong-layer area (z on ties). Spherical: the polar axis is model z.
  LayerChoice layer = LayerChoice::LargestArea;
};

constexpr int kClasses = 256;

// The continuous class of a coordinate in [0, 1) (u may lie in [1, 2) on seam duplicates: wrap first).
inline int to_class(float c, bool wrap) {
  if (wrap) c -= std::floor(c);
  int k = int(std::floor(c * kClasses));
  return k < 0 ? 0 : (k >= kClasses ? kClasses - 1 : k);
}

// encode() is evaluated per vertex and the renderer interpolates the per-vertex (u, v) attributes, so the
// parameters below (centre, axes, height range) live only here: the shader never needs them.
struct CorrespondenceModel {
  Projection projection = Projection::Spherical;     // Spherical, Cylindrical or UVW (never Auto)
  CentreChoice centre_choice = CentreChoice::Bbox;   // which candidate `centre` is (never Auto)
  Eigen::Vector3f centre = Eigen::Vector3f::Zero();  // projection centre, mm
  // Rows: the projection frame's x, y, z axes in model coordinates. z is the polar axis (spherical, the model
  // z axis) or the cylinder axis; u is the azimuth about it, measured from x towards y.
  Eigen::Matrix3f axes = Eigen::Matrix3f::Identity();
  float height_min = 0, height_size = 1;  // cylindrical v: (axes.row(2) . (p - centre) - height_min) / size
  Eigen::Vector3f bbox_min = Eigen::Vector3f::Zero(), bbox_size = Eigen::Vector3f::Ones();  // for UVW
  // The model with `correspondence` filled; for spherical/cylindrical, vertices of triangles that cross the
  // u seam are duplicated with u + 1 so that interpolation across the seam is continuous.
  Mesh mesh;
  // (u, v) -> 3D point for spherical/cylindrical; empty (size 0) for UVW, which decodes analytically.
  pose::CorrespondenceTable table;
  size_t occupied_cells = 0;   // valid table cells
  size_t ambiguous_cells = 0;  // layered cells: several distinct surface layers cover the cell centre
  // Surface area (in the table's rasterisation) on layers that a layered cell did not keep, as a fraction
  // of the whole: roughly the share of the surface whose (u, v) decodes to another layer's point.
  double wrong_layer_area = 0;

  bool wraps_u() const { return projection != Projection::UVW; }
  // Continuous (u, v, w) of a model point (w = 0 except UVW); u in [0, 1).
  Eigen::Vector3f encode(const Eigen::Vector3f& p) const;
  // The 3D model point (mm) of a class triple; w is ignored except for UVW. nullopt for invalid cells.
  std::optional<Eigen::Vector3f> decode(int u, int v, int w = 0) const;
  // One line: projection, centre choice and point, axis, occupied / layered cells.
  std::string describe() const;
};

// Builds the correspondence model and, for the 2-channel projections, fills the 256x256 table by
// rasterising every triangle in the (u, v) domain (see correspondence.cpp for the coverage rule).
CorrespondenceModel make_correspondence_model(const Mesh& mesh, const CorrespondenceOptions& options);
// The given projection (Auto allowed) with the other options at their defaults.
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
