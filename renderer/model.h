// Triangle meshes for rendering and correspondence models: loaded from BOP/LineMOD PLY or glTF 2.0, always
// in millimetres in the model frame (BOP convention), with per-vertex normals and colours.
// Every loader validates what it reads and throws ModelError "<file>: <problem>" for corrupt, truncated
// or empty files, out-of-range indices and non-finite vertices, so a bad file never reaches the GPU.
#pragma once
#include <Eigen/Core>
#include <cstdint>
#include <opencv2/core.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "runtime/one_line.h"

namespace dpod::render {

class ModelError : public std::runtime_error {
 public:
  // One printable line however the problem reads: parsers (tinygltf) join several errors with newlines, and
  // names in the file may hold control characters (found by tests/fuzz/fuzz_gltf).
  ModelError(const std::string& file, const std::string& problem)
      : std::runtime_error(one_line(file + ": " + problem)), file_(file), problem_(problem) {}
  const std::string& file() const { return file_; }
  const std::string& problem() const { return problem_; }

 private:
  std::string file_, problem_;
};

// A range of indices drawn with one material (glTF primitives; a PLY is one part).
struct MeshPart {
  uint32_t first_index = 0;
  uint32_t index_count = 0;
  int texture = -1;  // index into Mesh::textures, -1 = vertex colours only
};

struct Mesh {
  std::string name;                        // file stem, for messages
  std::vector<Eigen::Vector3f> positions;  // mm, model frame
  std::vector<Eigen::Vector3f> normals;    // unit; computed from the faces when the file has none
  std::vector<Eigen::Vector3f> colors;     // linear RGB in [0, 1]; white when the file has none
  std::vector<Eigen::Vector2f> texcoords;  // material texture coordinates (glTF TEXCOORD_0); may be empty
  // Correspondence coordinates (u, v, w) per vertex, filled by make_correspondence_model(): u, v in [0, 1)
  // for spherical/cylindrical projections (u may exceed 1 on vertices duplicated at the seam, the shader
  // wraps it), w used only by the UVW projection. Empty = the mesh carries no correspondence.
  std::vector<Eigen::Vector3f> correspondence;
  std::vector<uint32_t> indices;  // triangles
  std::vector<MeshPart> parts;    // at least one part covering all indices
  std::vector<cv::Mat> textures;  // CV_8UC4 RGBA (in memory order R, G, B, A), top row first

  // Derived geometry (update_bounds() computes them; the loaders call it).
  Eigen::Vector3f bbox_min = Eigen::Vector3f::Zero();
  Eigen::Vector3f bbox_max = Eigen::Vector3f::Zero();
  Eigen::Vector3f centre = Eigen::Vector3f::Zero();  // centre of the bounding box
  float diameter = 0;                                // max distance between two vertices (BOP's diameter)

  size_t vertex_count() const { return positions.size(); }
  size_t triangle_count() const { return indices.size() / 3; }

  // Area-weighted vertex normals from the faces (replaces `normals`).
  void compute_normals();
  // Recomputes bbox, centre and diameter.
  void update_bounds();
  // Checks every invariant (sizes, index range, finite values, at least one triangle); throws ModelError
  // naming `file`. The loaders call it; call it after building a Mesh by hand.
  void validate(const std::string& file) const;
};

// Loads by extension: .ply, .gltf, .glb (case-insensitive).
Mesh load_model(const std::string& path);
Mesh load_ply(const std::string& path);
// glTF 2.0: every mesh primitive of the default scene (or of all root nodes) with its node transform,
// converted from metres to mm; base-colour textures, factors and vertex colours.
Mesh load_gltf(const std::string& path);
// Writes `mesh` as one self-contained glTF 2.0 file (.gltf: JSON with base64 data URIs; .glb: binary) in
// metres: positions, normals, vertex colours (left out when all white), TEXCOORD_0, textures as PNG, one
// primitive per part. Atomic (FILE.tmp, then rename). load_gltf() reads a single-part mesh back unchanged
// up to float rounding of the mm <-> m conversion. Throws std::runtime_error naming the file.
void save_gltf(const Mesh& mesh, const std::string& path);

// Maximum pairwise distance between points, exact; prunes with distances to the centroid so LM-O models
// (tens of thousands of vertices) take milliseconds.
float max_pairwise_distance(const std::vector<Eigen::Vector3f>& points);

// CAD models named on the command line: a folder (every .ply/.gltf/.glb, sorted; BOP's models_info.json in
// it gives diameters and symmetries) or a comma-separated list of files. obj_id from BOP names
// (obj_000005.ply -> 5), else the position in the list (1-based); class ids are 1..N in that order.
struct ModelSource {
  std::string path, name;
  int obj_id = 0;
};
std::vector<ModelSource> list_model_sources(const std::string& arg);

}  // namespace dpod::render
