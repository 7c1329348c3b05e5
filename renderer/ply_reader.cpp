// PLY reader for BOP/LineMOD models: ASCII, binary little- and big-endian; vertex x, y, z (mm), optional
// nx, ny, nz, red/green/blue(/alpha) (uchar or float), texture u, v; faces as a `vertex_indices` (or
// `vertex_index`) list of any integer types, polygons fan-triangulated. Unknown elements and properties are
// parsed and skipped. The whole file is read into memory first, so truncation is a bounds check, not a
// stream state to remember to test.
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>

#include "renderer/model.h"

namespace dpod::render {
namespace {

// A number as the file wrote it ("7", "2.5", "nan"), without casting what may not fit an integer.
std::string shortest(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.17g", v);
  return b;
}

enum class Type { Int8, UInt8, Int16, UInt16, Int32, UInt32, Float32, Float64 };

bool parse_type(const std::string& s, Type* t) {
  static const std::pair<const char*, Type> names[] = {
      {"char", Type::Int8},      {"int8", Type::Int8},       {"uchar", Type::UInt8},
      {"uint8", Type::UInt8},    {"short", Type::Int16},     {"int16", Type::Int16},
      {"ushort", Type::UInt16},  {"uint16", Type::UInt16},   {"int", Type::Int32},
      {"int32", Type::Int32},    {"uint", Type::UInt32},     {"uint32", Type::UInt32},
      {"float", Type::Float32},  {"float32", Type::Float32}, {"double", Type::Float64},
      {"float64", Type::Float64}};
  for (auto& [n, v] : names)
    if (s == n) return *t = v, true;
  return false;
}

size_t type_size(Type t) {
  switch (t) {
    case Type::Int8:
    case Type::UInt8:
      return 1;
    case Type::Int16:
    case Type::UInt16:
      return 2;
    case Type::Int32:
    case Type::UInt32:
    case Type::Float32:
      return 4;
    case Type::Float64:
      return 8;
  }
  return 0;
}

struct Property {
  std::string name;
  Type type = Type::Float32;
  bool is_list = false;
  Type count_type = Type::UInt8;
};

struct Element {
  std::string name;
  size_t count = 0;
  std::vector<Property> props;
};

enum class Format { Ascii, BinaryLE, BinaryBE };

// Reads values from the body; every read checks the end of the data and names what it was reading.
class Body {
 public:
  Body(const std::string& file, const std::string& data, size_t pos, Format f)
      : file_(file), data_(data), pos_(pos), format_(f) {}

  double read(Type t, const std::string& where) {
    if (format_ == Format::Ascii) return read_ascii(where);
    size_t n = type_size(t);
    if (pos_ + n > data_.size()) throw ModelError(file_, "file is truncated in " + where);
    unsigned char b[8];
    std::memcpy(b, data_.data() + pos_, n);
    pos_ += n;
    if ((format_ == Format::BinaryBE) != (std::endian::native == std::endian::big)) std::reverse(b, b + n);
    switch (t) {
      case Type::Int8:
        return double(int8_t(b[0]));
      case Type::UInt8:
        return double(b[0]);
      case Type::Int16: {
        int16_t v;
        std::memcpy(&v, b, 2);
        return v;
      }
      case Type::UInt16: {
        uint16_t v;
        std::memcpy(&v, b, 2);
        return v;
      }
      case Type::Int32: {
        int32_t v;
        std::memcpy(&v, b, 4);
        return v;
      }
      case Type::UInt32: {
        uint32_t v;
        std::memcpy(&v, b, 4);
        return v;
      }
      case Type::Float32: {
        float v;
        std::memcpy(&v, b, 4);
        return v;
      }
      case Type::Float64: {
        double v;
        std::memcpy(&v, b, 8);
        return v;
      }
    }
    return 0;
  }

 private:
  double read_ascii(const std::string& where) {
    while (pos_ < data_.size() && std::isspace(static_cast<unsigned char>(data_[pos_]))) ++pos_;
    if (pos_ >= data_.size()) throw ModelError(file_, "file is truncated in " + where);
    const char* begin = data_.data() + pos_;
    char* end = nullptr;
    double v = std::strtod(begin, &end);  // accepts "nan" and "inf": validate() reports them by vertex
    if (end == begin) {
      std::string token(begin, std::min<size_t>(16, data_.size() - pos_));
      token = token.substr(0, token.find_first_of(" \t\r\n"));
      throw ModelError(file_, "expected a number in " + where + ", found '" + token + "'");
    }
    pos_ += size_t(end - begin);
    return v;
  }

  const std::string& file_;
  const std::string& data_;
  size_t pos_;
  Format format_;
};

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw ModelError(path, "cannot open the file");
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

}  // namespace

Mesh load_ply(const std::string& path) {
  const std::string data = read_file(path);
  if (data.empty()) throw ModelError(path, "the file is empty");
  if (data.compare(0, 3, "ply") != 0) throw ModelError(path, "not a PLY file (no 'ply' magic)");

  // Header: line by line up to end_header.
  Format format = Format::Ascii;
  bool have_format = false;
  std::vector<Element> elements;
  size_t pos = 0;
  bool header_done = false;
  while (pos < data.size()) {
    size_t eol = data.find('\n', pos);
    if (eol == std::string::npos) break;
    std::string line = data.substr(pos, eol - pos);
    pos = eol + 1;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::istringstream ls(line);
    std::string key;
    ls >> key;
    if (key == "end_header") {
      header_done = true;
      break;
    } else if (key == "format") {
      std::string f;
      ls >> f;
      if (f == "ascii")
        format = Format::Ascii;
      else if (f == "binary_little_endian")
        format = Format::BinaryLE;
      else if (f == "binary_big_endian")
        format = Format::BinaryBE;
      else
        throw ModelError(path, "unknown PLY format '" + f + "'");
      have_format = true;
    } else if (key == "element") {
      Element e;
      long long count = -1;
      ls >> e.name >> count;
      if (!ls || count < 0) throw ModelError(path, "bad element line '" + line + "'");
      e.count = size_t(count);
      elements.push_back(e);
    } else if (key == "property") {
      if (elements.empty()) throw ModelError(path, "property before any element");
      Property p;
      std::string t;
      ls >> t;
      if (t == "list") {
        std::string ct, vt;
        ls >> ct >> vt >> p.name;
        p.is_list = true;
        if (!parse_type(ct, &p.count_type) || !parse_type(vt, &p.type))
          throw ModelError(path, "bad list property '" + line + "'");
      } else {
        ls >> p.name;
        if (!parse_type(t, &p.type)) throw ModelError(path, "unknown property type in '" + line + "'");
      }
      elements.back().props.push_back(p);
    }
    // comment, obj_info and unknown keywords are ignored.
  }
  if (!header_done) throw ModelError(path, "the header has no end_header line (truncated?)");
  if (!have_format) throw ModelError(path, "the header has no format line");

  Mesh mesh;
  mesh.name = path.substr(path.find_last_of('/') + 1);
  bool have_normals = false, have_colors = false, have_uv = false;
  Body body(path, data, pos, format);
  for (const auto& e : elements) {
    const bool is_vertex = e.name == "vertex", is_face = e.name == "face";
    // A header claiming more elements than the file could hold is corrupt; refuse before allocating.
    if (e.count > data.size()) throw ModelError(path, "element '" + e.name + "' count exceeds the file size");
    int ix = -1, iy = -1, iz = -1, inx = -1, iny = -1, inz = -1, ir = -1, ig = -1, ib = -1, iu = -1, iv = -1;
    int iidx = -1;
    for (int k = 0; k < int(e.props.size()); ++k) {
      const std::string& n = e.props[k].name;
      if (n == "x") ix = k;
      if (n == "y") iy = k;
      if (n == "z") iz = k;
      if (n == "nx") inx = k;
      if (n == "ny") iny = k;
      if (n == "nz") inz = k;
      if (n == "red" || n == "r") ir = k;
      if (n == "green" || n == "g") ig = k;
      if (n == "blue" || n == "b") ib = k;
      if (n == "texture_u" || n == "u" || n == "s") iu = k;
      if (n == "texture_v" || n == "v" || n == "t") iv = k;
      if (n == "vertex_indices" || n == "vertex_index") iidx = k;
    }
    if (is_vertex) {
      if (ix < 0 || iy < 0 || iz < 0) throw ModelError(path, "the vertex element lacks x, y or z");
      have_normals = inx >= 0 && iny >= 0 && inz >= 0;
      have_colors = ir >= 0 && ig >= 0 && ib >= 0;
      have_uv = iu >= 0 && iv >= 0;
      mesh.positions.resize(e.count);
      if (have_normals) mesh.normals.resize(e.count);
      if (have_colors) mesh.colors.resize(e.count);
      if (have_uv) mesh.texcoords.resize(e.count);
    }
    if (is_face && iidx < 0) throw ModelError(path, "the face element has no vertex_indices list");
    std::vector<double> vals(e.props.size());
    std::vector<uint32_t> poly;
    for (size_t i = 0; i < e.count; ++i) {
      for (size_t k = 0; k < e.props.size(); ++k) {
        const Property& p = e.props[k];
        if (!p.is_list) {
          vals[k] = body.read(p.type, e.name + " " + std::to_string(i) + " of " + std::to_string(e.count));
          continue;
        }
        double cnt = body.read(p.count_type, e.name + " " + std::to_string(i));
        // A float count type can hold NaN or a fraction (fuzzing found NaN cast to int here).
        if (!(cnt >= 0 && cnt <= 1e6) || cnt != std::floor(cnt))
          throw ModelError(path, e.name + " " + std::to_string(i) + " has a bad list size");
        poly.clear();
        for (int j = 0; j < int(cnt); ++j) {
          double v = body.read(p.type, e.name + " " + std::to_string(i) + " of " + std::to_string(e.count));
          if (is_face && int(k) == iidx) {
            if (!(v >= 0 && v < double(mesh.positions.size())) || v != std::floor(v))
              throw ModelError(path, "face " + std::to_string(i) + " references vertex " + shortest(v) +
                                         " but there are only " + std::to_string(mesh.positions.size()) +
                                         " vertices");
            poly.push_back(uint32_t(v));
          }
        }
        if (is_face && int(k) == iidx) {
          if (poly.size() < 3) continue;  // points and edges have no area to draw
          for (size_t j = 1; j + 1 < poly.size(); ++j) {
            mesh.indices.push_back(poly[0]);
            mesh.indices.push_back(poly[j]);
            mesh.indices.push_back(poly[j + 1]);
          }
        }
      }
      if (is_vertex) {
        mesh.positions[i] = Eigen::Vector3f(float(vals[ix]), float(vals[iy]), float(vals[iz]));
        if (have_normals)
          mesh.normals[i] = Eigen::Vector3f(float(vals[inx]), float(vals[iny]), float(vals[inz]));
        if (have_colors) {
          // uchar colours are 0..255; float colours are already 0..1.
          float scale =
              e.props[ir].type == Type::Float32 || e.props[ir].type == Type::Float64 ? 1.f : 1.f / 255.f;
          mesh.colors[i] = Eigen::Vector3f(float(vals[ir]), float(vals[ig]), float(vals[ib])) * scale;
        }
        if (have_uv) mesh.texcoords[i] = Eigen::Vector2f(float(vals[iu]), float(vals[iv]));
      }
    }
  }
  if (mesh.positions.empty()) throw ModelError(path, "the model has no vertices");
  if (mesh.indices.empty()) throw ModelError(path, "the model has no faces");
  if (!have_colors) mesh.colors.assign(mesh.positions.size(), Eigen::Vector3f(1, 1, 1));
  mesh.parts.push_back({0, uint32_t(mesh.indices.size()), -1});
  mesh.validate(path);  // non-finite values are reported here, by vertex index
  // Normals in PLY files are sometimes unnormalised or zero; recompute rather than shade with garbage.
  bool bad_normals = !have_normals;
  for (const auto& n : mesh.normals) bad_normals = bad_normals || !(n.norm() > 0.5f);
  if (bad_normals) mesh.compute_normals();
  for (auto& n : mesh.normals) n.normalize();
  mesh.update_bounds();
  return mesh;
}

}  // namespace dpod::render
