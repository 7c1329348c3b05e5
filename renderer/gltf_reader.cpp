// glTF 2.0 reader (tinygltf): walks the default scene's node tree, bakes each node's transform into the
// vertices of its mesh primitives, and converts metres (the glTF unit) to millimetres (dpod's unit).
// tinygltf checks the JSON and the buffers' existence, but not every accessor range against its buffer: each
// read here is bounds-checked so a corrupt file becomes a ModelError, never an out-of-bounds read.
// This file holds the one TINYGLTF_IMPLEMENTATION. Textures are decoded with OpenCV (libpng, libjpeg), not
// with the stb_image that tinygltf bundles, and only from bufferViews inside their buffer (decode_image;
// tests/fuzz/corpus/gltf/image-view-past-its-buffer.glb).
#define TINYGLTF_IMPLEMENTATION  // TINYGLTF_NO_STB_IMAGE: renderer/CMakeLists.txt
#define STB_IMAGE_WRITE_IMPLEMENTATION
#include <tiny_gltf.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstring>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "renderer/model.h"

namespace dpod::render {
namespace {

constexpr float kMetresToMm = 1000.f;

// tinygltf's image callback (user: the model being loaded): any format OpenCV reads, as 8-bit RGBA.
bool decode_image(tinygltf::Image* image, const int index, std::string* err, std::string*, int, int,
                  const unsigned char* bytes, int size, void* user) {
  // tinygltf hands over a bufferView's bytes without checking the view against its buffer: a .glb whose
  // view ran past the end made stb_image, then libpng, read past the heap buffer (found by fuzz_gltf).
  if (image->bufferView >= 0) {
    const auto& model = *static_cast<const tinygltf::Model*>(user);
    const auto& view = model.bufferViews[size_t(image->bufferView)];  // both indices checked by tinygltf
    const auto& data = model.buffers[size_t(view.buffer)].data;
    if (view.byteOffset > data.size() || view.byteLength > data.size() - view.byteOffset) {
      if (err) *err += "image " + std::to_string(index) + ": its bufferView lies outside its buffer; ";
      return false;
    }
  }
  cv::Mat m;
  try {
    if (size > 0)
      m = cv::imdecode(cv::Mat(1, size, CV_8U, const_cast<unsigned char*>(bytes)), cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception&) {
    m.release();
  }
  if (m.empty() || m.dims != 2 || (m.channels() != 1 && m.channels() != 3 && m.channels() != 4)) {
    if (err) *err += "image " + std::to_string(index) + " cannot be decoded; ";
    return false;
  }
  if (m.depth() == CV_16U) m.convertTo(m, CV_8U, 1.0 / 257);
  if (m.depth() != CV_8U) m.convertTo(m, CV_8U);
  static const int kToRgba[5] = {0, cv::COLOR_GRAY2RGBA, 0, cv::COLOR_BGR2RGBA, cv::COLOR_BGRA2RGBA};
  cv::cvtColor(m, m, kToRgba[m.channels()]);
  image->width = m.cols;
  image->height = m.rows;
  image->component = 4;
  image->bits = 8;
  image->pixel_type = TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE;
  image->image.assign(m.data, m.data + m.total() * 4);
  return true;
}

class Reader {
 public:
  Reader(const std::string& file, const tinygltf::Model& m) : file_(file), m_(m) {}

  // Reads accessor `index` as floats, `want` components per element (fewer in the file: padded with
  // `pad`; integer types normalised when the accessor says so, or when `force_normalise`).
  std::vector<float> floats(int index, int want, const char* what, bool force_normalise = false,
                            float pad = 1) {
    const tinygltf::Accessor& a = accessor(index, what);
    const int comps = tinygltf::GetNumComponentsInType(uint32_t(a.type));
    if (comps <= 0 || comps > 4) fail(std::string(what) + " accessor has an unsupported type");
    std::vector<float> out(a.count * want, pad);
    for_each_element(a, what, [&](const unsigned char* p, size_t i) {
      for (int c = 0; c < std::min(comps, want); ++c)
        out[i * want + c] = component(p, a.componentType, c, a.normalized || force_normalise, what);
    });
    return out;
  }

  std::vector<uint32_t> indices(int index) {
    const tinygltf::Accessor& a = accessor(index, "index");
    if (a.type != TINYGLTF_TYPE_SCALAR) fail("index accessor is not SCALAR");
    std::vector<uint32_t> out(a.count);
    for_each_element(a, "index", [&](const unsigned char* p, size_t i) {
      switch (a.componentType) {
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE:
          out[i] = p[0];
          break;
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: {
          uint16_t v;
          std::memcpy(&v, p, 2);
          out[i] = v;
          break;
        }
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT:
          std::memcpy(&out[i], p, 4);
          break;
        default:
          fail("index accessor has a non-unsigned component type");
      }
    });
    return out;
  }

  size_t count(int index, const char* what) { return accessor(index, what).count; }
  [[noreturn]] void fail(const std::string& problem) const { throw ModelError(file_, problem); }

 private:
  const tinygltf::Accessor& accessor(int index, const char* what) {
    if (index < 0 || size_t(index) >= m_.accessors.size())
      fail(std::string(what) + " accessor " + std::to_string(index) + " does not exist");
    const auto& a = m_.accessors[index];
    if (a.sparse.isSparse) fail(std::string(what) + " accessor is sparse (not supported)");
    return a;
  }

  template <class Fn>
  void for_each_element(const tinygltf::Accessor& a, const char* what, Fn fn) {
    if (a.count == 0) return;
    if (a.bufferView < 0 || size_t(a.bufferView) >= m_.bufferViews.size())
      fail(std::string(what) + " accessor has no valid bufferView");
    const auto& view = m_.bufferViews[a.bufferView];
    if (view.buffer < 0 || size_t(view.buffer) >= m_.buffers.size())
      fail(std::string(what) + " bufferView references a missing buffer");
    const auto& buf = m_.buffers[view.buffer].data;
    const int stride = a.ByteStride(view);
    const int csize = tinygltf::GetComponentSizeInBytes(uint32_t(a.componentType));
    const int comps = tinygltf::GetNumComponentsInType(uint32_t(a.type));
    if (stride <= 0 || csize <= 0 || comps <= 0) fail(std::string(what) + " accessor has an invalid layout");
    const size_t elem = size_t(csize) * comps;
    const size_t begin = view.byteOffset + a.byteOffset;
    const size_t last = begin + size_t(stride) * (a.count - 1) + elem;
    if (a.byteOffset + size_t(stride) * (a.count - 1) + elem > view.byteLength || last > buf.size())
      fail(std::string(what) + " accessor reads past the end of its buffer (truncated or corrupt file)");
    for (size_t i = 0; i < a.count; ++i) fn(buf.data() + begin + i * size_t(stride), i);
  }

  float component(const unsigned char* p, int type, int c, bool normalised, const char* what) {
    switch (type) {
      case TINYGLTF_COMPONENT_TYPE_FLOAT: {
        float v;
        std::memcpy(&v, p + 4 * c, 4);
        return v;
      }
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE:
        return normalised ? p[c] / 255.f : p[c];
      case TINYGLTF_COMPONENT_TYPE_BYTE: {
        float v = float(int8_t(p[c]));
        return normalised ? std::max(v / 127.f, -1.f) : v;
      }
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: {
        uint16_t v;
        std::memcpy(&v, p + 2 * c, 2);
        return normalised ? v / 65535.f : v;
      }
      case TINYGLTF_COMPONENT_TYPE_SHORT: {
        int16_t v;
        std::memcpy(&v, p + 2 * c, 2);
        return normalised ? std::max(v / 32767.f, -1.f) : float(v);
      }
      default:
        fail(std::string(what) + " accessor has an unsupported component type");
    }
  }

  const std::string& file_;
  const tinygltf::Model& m_;
};

Eigen::Matrix4d node_matrix(const tinygltf::Node& n) {
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  if (n.matrix.size() == 16) {
    for (int i = 0; i < 16; ++i) M(i % 4, i / 4) = n.matrix[i];  // glTF matrices are column-major
    return M;
  }
  Eigen::Affine3d T = Eigen::Affine3d::Identity();
  if (n.translation.size() == 3)
    T.translate(Eigen::Vector3d(n.translation[0], n.translation[1], n.translation[2]));
  if (n.rotation.size() == 4)  // glTF quaternions are (x, y, z, w)
    T.rotate(Eigen::Quaterniond(n.rotation[3], n.rotation[0], n.rotation[1], n.rotation[2]).normalized());
  if (n.scale.size() == 3) T.scale(Eigen::Vector3d(n.scale[0], n.scale[1], n.scale[2]));
  return T.matrix();
}

class Builder {
 public:
  Builder(const std::string& file, const tinygltf::Model& m, Mesh& out)
      : m_(m), r_(file, m), out_(out) {}

  void node(int index, const Eigen::Matrix4d& parent, int depth) {
    if (index < 0 || size_t(index) >= m_.nodes.size())
      r_.fail("node " + std::to_string(index) + " does not exist");
    if (depth > 64) r_.fail("the node hierarchy is deeper than 64 levels (a cycle?)");
    const auto& n = m_.nodes[index];
    const Eigen::Matrix4d M = parent * node_matrix(n);
    if (!M.allFinite()) r_.fail("node " + std::to_string(index) + " has a non-finite transform");
    if (n.mesh >= 0) {
      if (size_t(n.mesh) >= m_.meshes.size())
        r_.fail("node references missing mesh " + std::to_string(n.mesh));
      for (const auto& prim : m_.meshes[n.mesh].primitives) primitive(prim, M);
    }
    for (int c : n.children) node(c, M, depth + 1);
  }

 private:
  int texture_for(int material, Eigen::Vector4f* factor) {
    *factor = Eigen::Vector4f::Ones();
    if (material < 0) return -1;
    if (size_t(material) >= m_.materials.size()) r_.fail("primitive references missing material");
    const auto& pbr = m_.materials[material].pbrMetallicRoughness;
    for (size_t i = 0; i < 4 && i < pbr.baseColorFactor.size(); ++i)
      (*factor)[i] = float(pbr.baseColorFactor[i]);
    int tex = pbr.baseColorTexture.index;
    if (tex < 0) return -1;
    if (size_t(tex) >= m_.textures.size()) r_.fail("material references missing texture");
    int src = m_.textures[tex].source;
    if (src < 0 || size_t(src) >= m_.images.size()) r_.fail("texture references a missing image");
    auto it = image_to_texture_.find(src);
    if (it != image_to_texture_.end()) return it->second;
    const auto& img = m_.images[src];
    if (img.width <= 0 || img.height <= 0 || img.image.empty())
      r_.fail("image " + std::to_string(src) + " is empty");
    if (img.bits != 8 || img.component < 1 || img.component > 4 ||
        img.image.size() < size_t(img.width) * img.height * img.component)
      r_.fail("image " + std::to_string(src) + " has an unsupported pixel format");
    cv::Mat rgba(img.height, img.width, CV_8UC4);
    for (int y = 0; y < img.height; ++y)
      for (int x = 0; x < img.width; ++x) {
        const unsigned char* p = img.image.data() + (size_t(y) * img.width + x) * img.component;
        cv::Vec4b v(p[0], p[0], p[0], 255);
        if (img.component >= 3) v = cv::Vec4b(p[0], p[1], p[2], img.component == 4 ? p[3] : 255);
        rgba.at<cv::Vec4b>(y, x) = v;
      }
    out_.textures.push_back(rgba);
    int id = int(out_.textures.size()) - 1;
    image_to_texture_[src] = id;
    return id;
  }

  void primitive(const tinygltf::Primitive& prim, const Eigen::Matrix4d& M) {
    const int mode = prim.mode < 0 ? TINYGLTF_MODE_TRIANGLES : prim.mode;
    if (mode != TINYGLTF_MODE_TRIANGLES && mode != TINYGLTF_MODE_TRIANGLE_STRIP &&
        mode != TINYGLTF_MODE_TRIANGLE_FAN)
      return;  // points and lines have no surface
    auto pos_it = prim.attributes.find("POSITION");
    if (pos_it == prim.attributes.end()) r_.fail("a primitive has no POSITION attribute");
    std::vector<float> pos = r_.floats(pos_it->second, 3, "POSITION");
    const size_t n = pos.size() / 3;
    auto get = [&](const char* name, int want, bool norm, float pad) {
      auto it = prim.attributes.find(name);
      if (it == prim.attributes.end()) return std::vector<float>();
      if (r_.count(it->second, name) != n) r_.fail(std::string(name) + " count differs from POSITION count");
      return r_.floats(it->second, want, name, norm, pad);
    };
    std::vector<float> nrm = get("NORMAL", 3, false, 0), col = get("COLOR_0", 4, true, 1),
                       tex = get("TEXCOORD_0", 2, true, 0);
    Eigen::Vector4f factor;
    const int texture = texture_for(prim.material, &factor);

    std::vector<uint32_t> idx;
    if (prim.indices >= 0) {
      idx = r_.indices(prim.indices);
    } else {
      idx.resize(n);
      for (size_t i = 0; i < n; ++i) idx[i] = uint32_t(i);
    }
    for (size_t i = 0; i < idx.size(); ++i)
      if (idx[i] >= n)
        r_.fail("index " + std::to_string(i) + " references vertex " + std::to_string(idx[i]) +
                " but the primitive has only " + std::to_string(n) + " vertices");
    std::vector<uint32_t> tri;
    if (mode == TINYGLTF_MODE_TRIANGLES) {
      tri.assign(idx.begin(), idx.end() - idx.size() % 3);
    } else {
      for (size_t i = 2; i < idx.size(); ++i) {
        if (mode == TINYGLTF_MODE_TRIANGLE_FAN)
          tri.insert(tri.end(), {idx[0], idx[i - 1], idx[i]});
        else if (i % 2 == 0)
          tri.insert(tri.end(), {idx[i - 2], idx[i - 1], idx[i]});
        else
          tri.insert(tri.end(), {idx[i - 1], idx[i - 2], idx[i]});  // keeps strip winding consistent
      }
    }
    if (tri.empty()) return;

    const Eigen::Matrix3d L = M.topLeftCorner<3, 3>();
    const Eigen::Matrix3d N = L.inverse().transpose();  // normals transform with the inverse transpose
    const uint32_t base = uint32_t(out_.positions.size());
    for (size_t i = 0; i < n; ++i) {
      Eigen::Vector4d p(pos[3 * i], pos[3 * i + 1], pos[3 * i + 2], 1.0);
      out_.positions.push_back(((M * p).head<3>() * kMetresToMm).cast<float>());
      if (!nrm.empty()) {
        Eigen::Vector3d nn = N * Eigen::Vector3d(nrm[3 * i], nrm[3 * i + 1], nrm[3 * i + 2]);
        out_.normals.push_back(nn.normalized().cast<float>());
      } else {
        out_.normals.push_back(Eigen::Vector3f::Zero());  // filled below from the faces
      }
      Eigen::Vector3f c = factor.head<3>();
      if (!col.empty()) c = c.cwiseProduct(Eigen::Vector3f(col[4 * i], col[4 * i + 1], col[4 * i + 2]));
      out_.colors.push_back(c);
      out_.texcoords.push_back(tex.empty() ? Eigen::Vector2f::Zero()
                                           : Eigen::Vector2f(tex[2 * i], tex[2 * i + 1]));
    }
    if (nrm.empty()) missing_normals_ = true;
    MeshPart part{uint32_t(out_.indices.size()), uint32_t(tri.size()), tex.empty() ? -1 : texture};
    for (uint32_t t : tri) out_.indices.push_back(base + t);
    out_.parts.push_back(part);
  }

 public:
  bool missing_normals_ = false;

 private:
  const tinygltf::Model& m_;
  Reader r_;  // reads the accessors and names the file in its errors
  Mesh& out_;
  std::map<int, int> image_to_texture_;
};

}  // namespace

Mesh load_gltf(const std::string& path) {
  {
    std::ifstream probe(path, std::ios::binary | std::ios::ate);
    if (!probe) throw ModelError(path, "cannot open the file");
    if (probe.tellg() == 0) throw ModelError(path, "the file is empty");
  }
  tinygltf::TinyGLTF loader;
  tinygltf::Model model;
  loader.SetImageLoader(decode_image, &model);
  std::string err, warn;
  const bool binary =
      path.size() >= 4 && (path.substr(path.size() - 4) == ".glb" || path.substr(path.size() - 4) == ".GLB");
  bool ok = false;
  try {
    ok = binary ? loader.LoadBinaryFromFile(&model, &err, &warn, path)
                : loader.LoadASCIIFromFile(&model, &err, &warn, path);
  } catch (const std::exception& e) {  // nlohmann::json may throw on malformed input
    throw ModelError(path, std::string("glTF parse error: ") + e.what());
  }
  if (!ok) {
    while (!err.empty() && (err.back() == '\n' || err.back() == '\r')) err.pop_back();
    throw ModelError(path,
                     "not a valid glTF 2.0 file: " + (err.empty() ? std::string("unknown error") : err));
  }
  if (model.asset.version.empty() || model.asset.version[0] != '2')
    throw ModelError(path, "glTF version '" + model.asset.version + "' is not supported (glTF 2.0 only)");
  Mesh mesh;
  mesh.name = path.substr(path.find_last_of('/') + 1);
  Builder b(path, model, mesh);
  std::vector<int> roots;
  if (model.defaultScene >= 0 && size_t(model.defaultScene) < model.scenes.size()) {
    roots = model.scenes[model.defaultScene].nodes;
  } else if (!model.scenes.empty()) {
    roots = model.scenes[0].nodes;
  } else {
    // No scene: every node that is nobody's child is a root.
    std::vector<char> is_child(model.nodes.size(), 0);
    for (const auto& n : model.nodes)
      for (int c : n.children)
        if (c >= 0 && size_t(c) < is_child.size()) is_child[c] = 1;
    for (size_t i = 0; i < model.nodes.size(); ++i)
      if (!is_child[i]) roots.push_back(int(i));
  }
  for (int r : roots) b.node(r, Eigen::Matrix4d::Identity(), 0);
  if (mesh.positions.empty() || mesh.indices.empty())
    throw ModelError(path, "the glTF scene contains no triangles");
  bool any_texture = false;
  for (const auto& p : mesh.parts) any_texture = any_texture || p.texture >= 0;
  if (!any_texture) mesh.texcoords.clear();
  mesh.validate(path);
  if (b.missing_normals_) {
    // Recompute all normals from the faces only if some primitive lacked them; keep the file's otherwise.
    std::vector<Eigen::Vector3f> given = mesh.normals;
    mesh.compute_normals();
    for (size_t i = 0; i < given.size(); ++i)
      if (given[i].squaredNorm() > 0.25f) mesh.normals[i] = given[i];
  }
  mesh.update_bounds();
  return mesh;
}

}  // namespace dpod::render
