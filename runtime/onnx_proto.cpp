#include "runtime/onnx_proto.h"

#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace dpod::onnx {
namespace {

// Protobuf wire-format cursor over a byte range.
class Reader {
 public:
  Reader(const char* begin, const char* end, const std::string& what) : p_(begin), end_(end), what_(what) {}
  bool done() const { return p_ >= end_; }
  [[noreturn]] void fail(const std::string& why) const {
    throw std::runtime_error(what_ + ": malformed protobuf (" + why + ")");
  }
  uint64_t varint() {
    uint64_t v = 0;
    for (int shift = 0; shift < 64; shift += 7) {
      if (p_ >= end_) fail("truncated varint");
      uint8_t b = static_cast<uint8_t>(*p_++);
      v |= static_cast<uint64_t>(b & 0x7f) << shift;
      if (!(b & 0x80)) return v;
    }
    fail("varint longer than 10 bytes");
  }
  Reader sub() {
    uint64_t n = varint();
    if (n > static_cast<uint64_t>(end_ - p_)) fail("length past the end of the data");
    Reader r(p_, p_ + n, what_);
    p_ += n;
    return r;
  }
  std::string bytes() {
    Reader r = sub();
    return std::string(r.p_, r.end_);
  }
  uint32_t fixed32() {
    if (end_ - p_ < 4) fail("truncated fixed32");
    uint32_t v;
    std::memcpy(&v, p_, 4);
    p_ += 4;
    return v;
  }
  uint64_t fixed64() {
    if (end_ - p_ < 8) fail("truncated fixed64");
    uint64_t v;
    std::memcpy(&v, p_, 8);
    p_ += 8;
    return v;
  }
  void skip(int wire) {
    switch (wire) {
      case 0:
        varint();
        break;
      case 1:
        fixed64();
        break;
      case 2:
        sub();
        break;
      case 5:
        fixed32();
        break;
      default:
        fail("unsupported wire type " + std::to_string(wire));
    }
  }
  // Repeated scalars arrive packed (wire 2) or one by one.
  template <typename F>
  void repeated(int wire, int scalar_wire, F&& one) {
    if (wire == 2) {
      Reader r = sub();
      while (!r.done()) one(r, scalar_wire);
    } else {
      one(*this, wire);
    }
  }
  const char* p_;
  const char* end_;
  const std::string& what_;
};

float as_float(uint32_t bits) {
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}
double as_double(uint64_t bits) {
  double d;
  std::memcpy(&d, &bits, 8);
  return d;
}

TensorProto tensor(Reader r) {
  TensorProto t;
  std::string raw;
  std::vector<double> doubles;
  while (!r.done()) {
    uint64_t key = r.varint();
    int field = static_cast<int>(key >> 3), wire = static_cast<int>(key & 7);
    switch (field) {
      case 1:
        r.repeated(wire, 0, [&](Reader& q, int) { t.dims.push_back(static_cast<int64_t>(q.varint())); });
        break;
      case 2:
        t.data_type = static_cast<int32_t>(r.varint());
        break;
      case 4:
        r.repeated(wire, 5, [&](Reader& q, int) { t.floats.push_back(as_float(q.fixed32())); });
        break;
      case 5:
      case 7:
      case 11:
        r.repeated(wire, 0, [&](Reader& q, int) { t.ints.push_back(static_cast<int64_t>(q.varint())); });
        break;
      case 8:
        t.name = r.bytes();
        break;
      case 9:
        raw = r.bytes();
        break;
      case 10:
        r.repeated(wire, 1, [&](Reader& q, int) { doubles.push_back(as_double(q.fixed64())); });
        break;
      default:
        r.skip(wire);
    }
  }
  const int64_t n = t.numel();
  if (!raw.empty()) {
    auto need = [&](size_t elem) {
      if (raw.size() != static_cast<size_t>(n) * elem)
        r.fail("raw_data of " + std::to_string(raw.size()) + " bytes for " + std::to_string(n) + " elements");
    };
    switch (t.data_type) {
      case kFloat:
        need(4);
        t.floats.resize(n);
        std::memcpy(t.floats.data(), raw.data(), raw.size());
        break;
      case kDouble:
        need(8);
        for (int64_t i = 0; i < n; ++i) {
          double d;
          std::memcpy(&d, raw.data() + 8 * i, 8);
          t.floats.push_back(static_cast<float>(d));
        }
        break;
      case kInt64:
        need(8);
        t.ints.resize(n);
        std::memcpy(t.ints.data(), raw.data(), raw.size());
        break;
      case kInt32:
        need(4);
        for (int64_t i = 0; i < n; ++i) {
          int32_t v;
          std::memcpy(&v, raw.data() + 4 * i, 4);
          t.ints.push_back(v);
        }
        break;
      case kUint8:
      case kBool:
        need(1);
        for (int64_t i = 0; i < n; ++i) t.ints.push_back(static_cast<uint8_t>(raw[i]));
        break;
      case kInt8:
        need(1);
        for (int64_t i = 0; i < n; ++i) t.ints.push_back(static_cast<int8_t>(raw[i]));
        break;
      default:
        r.fail("unsupported tensor data type " + std::to_string(t.data_type));
    }
  }
  for (double d : doubles) t.floats.push_back(static_cast<float>(d));
  return t;
}

Attribute attribute(Reader r) {
  Attribute a;
  while (!r.done()) {
    uint64_t key = r.varint();
    int field = static_cast<int>(key >> 3), wire = static_cast<int>(key & 7);
    switch (field) {
      case 1:
        a.name = r.bytes();
        break;
      case 2:
        a.f = as_float(r.fixed32());
        break;
      case 3:
        a.i = static_cast<int64_t>(r.varint());
        break;
      case 4:
        a.s = r.bytes();
        break;
      case 5:
        a.tensors.push_back(tensor(r.sub()));
        break;
      case 7:
        r.repeated(wire, 5, [&](Reader& q, int) { a.floats.push_back(as_float(q.fixed32())); });
        break;
      case 8:
        r.repeated(wire, 0, [&](Reader& q, int) { a.ints.push_back(static_cast<int64_t>(q.varint())); });
        break;
      case 20:
        a.type = static_cast<int32_t>(r.varint());
        break;
      default:
        r.skip(wire);
    }
  }
  return a;
}

Node node(Reader r) {
  Node n;
  while (!r.done()) {
    uint64_t key = r.varint();
    int field = static_cast<int>(key >> 3), wire = static_cast<int>(key & 7);
    switch (field) {
      case 1:
        n.inputs.push_back(r.bytes());
        break;
      case 2:
        n.outputs.push_back(r.bytes());
        break;
      case 3:
        n.name = r.bytes();
        break;
      case 4:
        n.op_type = r.bytes();
        break;
      case 5: {
        Attribute a = attribute(r.sub());
        n.attributes[a.name] = a;
        break;
      }
      case 7:
        n.domain = r.bytes();
        break;
      default:
        r.skip(wire);
    }
  }
  return n;
}

std::string value_info_name(Reader r) {
  std::string name;
  while (!r.done()) {
    uint64_t key = r.varint();
    if ((key >> 3) == 1)
      name = r.bytes();
    else
      r.skip(static_cast<int>(key & 7));
  }
  return name;
}

void graph(Reader r, Model& m) {
  while (!r.done()) {
    uint64_t key = r.varint();
    int field = static_cast<int>(key >> 3), wire = static_cast<int>(key & 7);
    switch (field) {
      case 1:
        m.nodes.push_back(node(r.sub()));
        break;
      case 5:
        m.initializers.push_back(tensor(r.sub()));
        break;
      case 11:
        m.inputs.push_back(value_info_name(r.sub()));
        break;
      case 12:
        m.outputs.push_back(value_info_name(r.sub()));
        break;
      default:
        r.skip(wire);
    }
  }
}

std::string slurp(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw std::runtime_error(path + ": cannot open");
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

}  // namespace

int64_t TensorProto::numel() const {
  int64_t n = 1;
  for (auto d : dims) n *= d;
  return n;
}

const Attribute* Node::attr(const std::string& n) const {
  auto it = attributes.find(n);
  return it == attributes.end() ? nullptr : &it->second;
}
int64_t Node::attr_int(const std::string& n, int64_t fallback) const {
  auto* a = attr(n);
  return a ? a->i : fallback;
}
float Node::attr_float(const std::string& n, float fallback) const {
  auto* a = attr(n);
  return a ? a->f : fallback;
}
std::string Node::attr_string(const std::string& n, const std::string& fallback) const {
  auto* a = attr(n);
  return a ? a->s : fallback;
}
std::vector<int64_t> Node::attr_ints(const std::string& n) const {
  auto* a = attr(n);
  return a ? a->ints : std::vector<int64_t>{};
}

Model parse_model(const std::string& bytes, const std::string& what) {
  Model m;
  Reader r(bytes.data(), bytes.data() + bytes.size(), what);
  bool has_graph = false;
  while (!r.done()) {
    uint64_t key = r.varint();
    int field = static_cast<int>(key >> 3), wire = static_cast<int>(key & 7);
    if (field == 7 && wire == 2) {
      graph(r.sub(), m);
      has_graph = true;
    } else if (field == 8 && wire == 2) {
      Reader op = r.sub();
      std::string domain;
      int64_t version = 0;
      while (!op.done()) {
        uint64_t k = op.varint();
        if ((k >> 3) == 1)
          domain = op.bytes();
        else if ((k >> 3) == 2)
          version = static_cast<int64_t>(op.varint());
        else
          op.skip(static_cast<int>(k & 7));
      }
      if (domain.empty() || domain == "ai.onnx") m.opset = version;
    } else {
      r.skip(wire);
    }
  }
  if (!has_graph) throw std::runtime_error(what + ": not an ONNX model (no graph)");
  return m;
}

TensorProto parse_tensor(const std::string& bytes, const std::string& what) {
  return tensor(Reader(bytes.data(), bytes.data() + bytes.size(), what));
}

Model read_model(const std::string& path) { return parse_model(slurp(path), path); }
TensorProto read_tensor(const std::string& path) { return parse_tensor(slurp(path), path); }

}  // namespace dpod::onnx
