// Writes a correspondence model as a self-contained glTF 2.0 file (buffers and the class texture embedded as
// data URIs), so that any glTF viewer shows the DPOD colour code and load_gltf() reads it back in mm.
#include <tiny_gltf.h>

#include <cstring>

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
  m.meshes.push_back(gm);
  tinygltf::Node node;
  node.mesh = 0;
  node.name = mesh.name;
  m.nodes.push_back(node);
  tinygltf::Scene scene;
  scene.nodes = {0};
  m.scenes.push_back(scene);
  m.defaultScene = 0;

  tinygltf::TinyGLTF writer;
  const bool binary = path.size() > 4 && path.substr(path.size() - 4) == ".glb";
  if (!writer.WriteGltfSceneToFile(&m, path, true, true, !binary, binary))
    throw std::runtime_error(path + ": could not write the glTF file");
}

}  // namespace dpod::render
