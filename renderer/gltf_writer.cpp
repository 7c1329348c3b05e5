// glTF 2.0 writers: a correspondence model as a self-contained file (buffers and the class texture embedded
// as data URIs), so that any glTF viewer shows the DPOD colour code and load_gltf() reads it back in mm; and
// save_gltf(), any Mesh with its vertex colours and PNG textures (the procedural demo objects).
#include <tiny_gltf.h>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "renderer/correspondence.h"

namespace dpod::render {
namespace {

// Appends `bytes` to the single buffer (4-byte aligned) and returns a new bufferView over them.
int add_view(tinygltf::Model& m, const void* data, size_t bytes, int target) {
  auto& buf = m.buffers[0].data;
  while (buf.size() % 4) buf.push_back(0);
  const size_t offset = buf.size();
  buf.resize(offset + bytes);
  std::memcpy(buf.data() + offset, data, bytes);
  tinygltf::BufferView v;
  v.buffer = 0;
  v.byteOffset = offset;
  v.byteLength = bytes;
  v.target = target;
  m.bufferViews.push_back(v);
  return int(m.bufferViews.size()) - 1;
}

int add_accessor(tinygltf::Model& m, int view, int component, int type, size_t count) {
  tinygltf::Accessor a;
  a.bufferView = view;
  a.componentType = component;
  a.type = type;
  a.count = count;
  m.accessors.push_back(a);
  return int(m.accessors.size()) - 1;
}

// Makes `gm` the model's one mesh, in the one node (named as the mesh) of its default scene.
void add_single_mesh_scene(tinygltf::Model& m, const tinygltf::Mesh& gm) {
  m.meshes.push_back(gm);
  tinygltf::Node node;
  node.mesh = 0;
  node.name = gm.name;
  m.nodes.push_back(node);
  m.scenes.emplace_back().nodes = {0};
  m.defaultScene = 0;
}

}  // namespace

void write_correspondence_gltf(const CorrespondenceModel& cm, const std::string& path) {
  const Mesh& mesh = cm.mesh;
  const size_t n = mesh.positions.size();
  tinygltf::Model m;
  m.asset.version = "2.0";
  m.asset.generator = "dpod texture";
  m.buffers.emplace_back();

  std::vector<float> pos(3 * n), nrm(3 * n), col(3 * n), uv(2 * n);
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(1e30f), hi = -lo;
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector3f p = mesh.positions[i] / 1000.f;  // glTF lengths are metres
    lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
    const Eigen::Vector3f c = mesh.correspondence[i];
    for (int k = 0; k < 3; ++k) pos[3 * i + k] = p[k], nrm[3 * i + k] = mesh.normals[i][k];
    // Vertex colour shows the code directly (u wrapped); the texture path keeps seam triangles exact.
    col[3 * i] = c.x() - std::floor(c.x()), col[3 * i + 1] = c.y(), col[3 * i + 2] = c.z();
    // Texel centres: class k is texel k of the 256-wide class texture, sampled with REPEAT on u.
    uv[2 * i] = c.x(), uv[2 * i + 1] = c.y();
  }
  tinygltf::Primitive prim;
  prim.mode = TINYGLTF_MODE_TRIANGLES;
  int a = add_accessor(m, add_view(m, pos.data(), pos.size() * 4, TINYGLTF_TARGET_ARRAY_BUFFER),
                       TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC3, n);
  m.accessors[a].minValues = {lo.x(), lo.y(), lo.z()};  // required for POSITION by the spec
  m.accessors[a].maxValues = {hi.x(), hi.y(), hi.z()};
  prim.attributes["POSITION"] = a;
  prim.attributes["NORMAL"] =
      add_accessor(m, add_view(m, nrm.data(), nrm.size() * 4, TINYGLTF_TARGET_ARRAY_BUFFER),
                   TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC3, n);
  prim.attributes["COLOR_0"] =
      add_accessor(m, add_view(m, col.data(), col.size() * 4, TINYGLTF_TARGET_ARRAY_BUFFER),
                   TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC3, n);
  prim.attributes["TEXCOORD_0"] =
      add_accessor(m, add_view(m, uv.data(), uv.size() * 4, TINYGLTF_TARGET_ARRAY_BUFFER),
                   TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC2, n);
  prim.indices = add_accessor(
      m, add_view(m, mesh.indices.data(), mesh.indices.size() * 4, TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER),
      TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT, TINYGLTF_TYPE_SCALAR, mesh.indices.size());

  // The class texture: texel (u, v) = (u, v, 0); NEAREST so classes do not blend, REPEAT on u for the seam.
  const cv::Mat tex = class_texture();
  tinygltf::Image img;
  img.name = "dpod_classes";
  img.width = tex.cols;
  img.height = tex.rows;
  img.component = 4;
  img.bits = 8;
  img.pixel_type = TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE;
  img.mimeType = "image/png";
  img.image.assign(tex.data, tex.data + tex.total() * tex.elemSize());
  m.images.push_back(img);
  tinygltf::Sampler s;
  s.magFilter = TINYGLTF_TEXTURE_FILTER_NEAREST;
  s.minFilter = TINYGLTF_TEXTURE_FILTER_NEAREST;
  s.wrapS = TINYGLTF_TEXTURE_WRAP_REPEAT;
  s.wrapT = TINYGLTF_TEXTURE_WRAP_CLAMP_TO_EDGE;
  m.samplers.push_back(s);
  tinygltf::Texture t;
  t.source = 0;
  t.sampler = 0;
  m.textures.push_back(t);
  tinygltf::Material mat;
  mat.name = std::string("dpod_") + projection_name(cm.projection);
  mat.pbrMetallicRoughness.baseColorTexture.index = 0;
  mat.pbrMetallicRoughness.metallicFactor = 0;
  mat.doubleSided = true;
  m.materials.push_back(mat);
  prim.material = 0;

  tinygltf::Mesh gm;
  gm.name = mesh.name;
  gm.primitives.push_back(prim);
  add_single_mesh_scene(m, gm);

  tinygltf::TinyGLTF writer;
  const bool binary = path.size() > 4 && path.substr(path.size() - 4) == ".glb";
  if (!writer.WriteGltfSceneToFile(&m, path, true, true, !binary, binary))
    throw std::runtime_error(path + ": could not write the glTF file");
}

void save_gltf(const Mesh& mesh, const std::string& path) {
  mesh.validate(path);
  tinygltf::Model m;
  m.asset.version = "2.0";
  m.asset.generator = "dpod";
  m.buffers.emplace_back();
  // Textures as PNG inside the buffer (images by bufferView), encoded by OpenCV: tighter than the stb encoder
  // tinygltf would use for raw pixels. zlib level 6: level 9 takes 8x longer for 10% less.
  for (const cv::Mat& tex : mesh.textures) {
    cv::Mat bgr;
    std::vector<uchar> png;
    bool opaque = true;
    for (int y = 0; y < tex.rows && opaque; ++y)
      for (int x = 0; x < tex.cols && opaque; ++x) opaque = tex.at<cv::Vec4b>(y, x)[3] == 255;
    cv::cvtColor(tex, bgr, opaque ? cv::COLOR_RGBA2BGR : cv::COLOR_RGBA2BGRA);  // OpenCV encodes BGR(A)
    if (!cv::imencode(".png", bgr, png, {cv::IMWRITE_PNG_COMPRESSION, 6}))
      throw std::runtime_error(path + ": could not encode a texture as PNG");
    tinygltf::Image img;
    img.mimeType = "image/png";
    img.bufferView = add_view(m, png.data(), png.size(), 0);
    m.images.push_back(img);
    tinygltf::Texture t;
    t.source = int(m.images.size()) - 1;
    m.textures.push_back(t);
    tinygltf::Material mat;
    mat.pbrMetallicRoughness.baseColorTexture.index = t.source;
    mat.pbrMetallicRoughness.metallicFactor = 0;
    m.materials.push_back(mat);
  }
  int plain = -1;  // the material of untextured parts, made when first needed
  bool white = true;
  for (const auto& c : mesh.colors) white = white && c == Eigen::Vector3f::Ones();

  tinygltf::Mesh gm;
  gm.name = mesh.name;
  for (const MeshPart& part : mesh.parts) {
    // Each primitive carries the vertices its part uses, in their original order: load_gltf() reads every
    // primitive's attributes separately, so shared accessors would duplicate vertices. A single-part mesh
    // using all its vertices is written (and read back) unchanged.
    std::vector<uint32_t> remap(mesh.positions.size(), UINT32_MAX), used;
    for (uint32_t k = 0; k < part.index_count; ++k) remap[mesh.indices[part.first_index + k]] = 0;
    for (uint32_t v = 0; v < remap.size(); ++v)
      if (remap[v] == 0) remap[v] = uint32_t(used.size()), used.push_back(v);
    if (used.empty()) continue;
    std::vector<float> pos, nrm, col, uv;
    std::vector<uint32_t> idx;
    Eigen::Vector3f lo = Eigen::Vector3f::Constant(1e30f), hi = -lo;
    for (uint32_t v : used) {
      const Eigen::Vector3f p = mesh.positions[v] / 1000.f;  // glTF lengths are metres
      lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
      pos.insert(pos.end(), {p.x(), p.y(), p.z()});
      if (!mesh.normals.empty())
        nrm.insert(nrm.end(), {mesh.normals[v].x(), mesh.normals[v].y(), mesh.normals[v].z()});
      if (!white) col.insert(col.end(), {mesh.colors[v].x(), mesh.colors[v].y(), mesh.colors[v].z()});
      if (!mesh.texcoords.empty()) uv.insert(uv.end(), {mesh.texcoords[v].x(), mesh.texcoords[v].y()});
    }
    for (uint32_t k = 0; k < part.index_count; ++k) idx.push_back(remap[mesh.indices[part.first_index + k]]);
    auto attribute = [&](const std::vector<float>& data, int type, int comps) {
      return add_accessor(m, add_view(m, data.data(), data.size() * 4, TINYGLTF_TARGET_ARRAY_BUFFER),
                          TINYGLTF_COMPONENT_TYPE_FLOAT, type, data.size() / comps);
    };
    tinygltf::Primitive prim;
    prim.mode = TINYGLTF_MODE_TRIANGLES;
    const int a = attribute(pos, TINYGLTF_TYPE_VEC3, 3);
    m.accessors[a].minValues = {lo.x(), lo.y(), lo.z()};  // required for POSITION by the spec
    m.accessors[a].maxValues = {hi.x(), hi.y(), hi.z()};
    prim.attributes["POSITION"] = a;
    if (!nrm.empty()) prim.attributes["NORMAL"] = attribute(nrm, TINYGLTF_TYPE_VEC3, 3);
    if (!col.empty()) prim.attributes["COLOR_0"] = attribute(col, TINYGLTF_TYPE_VEC3, 3);
    if (!uv.empty()) prim.attributes["TEXCOORD_0"] = attribute(uv, TINYGLTF_TYPE_VEC2, 2);
    prim.indices =
        add_accessor(m, add_view(m, idx.data(), idx.size() * 4, TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER),
                     TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT, TINYGLTF_TYPE_SCALAR, idx.size());
    if (part.texture < 0 && plain < 0) {
      tinygltf::Material mat;
      mat.pbrMetallicRoughness.metallicFactor = 0;
      m.materials.push_back(mat);
      plain = int(m.materials.size()) - 1;
    }
    prim.material = part.texture >= 0 ? part.texture : plain;
    gm.primitives.push_back(prim);
  }
  add_single_mesh_scene(m, gm);

  const bool binary =
      path.size() > 4 && (path.substr(path.size() - 4) == ".glb" || path.substr(path.size() - 4) == ".GLB");
  std::ostringstream out;
  tinygltf::TinyGLTF writer;
  if (!writer.WriteGltfSceneToStream(&m, out, true, binary))
    throw std::runtime_error(path + ": could not serialise the glTF model");
  // Atomic: a crash or a full disk leaves the old file (or none), never a truncated model.
  const std::string tmp = path + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    const std::string bytes = out.str();
    f.write(bytes.data(), std::streamsize(bytes.size()));
    f.close();
    if (!f) {
      std::remove(tmp.c_str());
      throw std::runtime_error(path + ": could not write the file");
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::remove(tmp.c_str());
    throw std::runtime_error(path + ": could not rename the temporary file: " + ec.message());
  }
}

}  // namespace dpod::render
