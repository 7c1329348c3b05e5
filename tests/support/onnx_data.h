// ONNX's protobuf files as the conformance tests read them (the backend node tests of Debian's
// libonnx-testdata): model.onnx and the input_*.pb / output_*.pb tensors parsed by libonnx (onnx::ModelProto,
// onnx::TensorProto), a tensor's values flattened to floats or integers whatever field holds them, and node
// attributes looked up by name. A file that cannot be opened or parsed throws std::runtime_error naming it.
#pragma once
#include <onnx/onnx_pb.h>

#include <bit>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace onnx_data {

struct TensorData {
  std::string name;
  std::vector<int64_t> dims;
  int32_t data_type = 0;      // onnx::TensorProto::DataType
  std::vector<float> floats;  // float and double tensors (double converted)
  std::vector<int64_t> ints;  // integer and bool tensors
  int64_t numel() const {
    int64_t n = 1;
    for (auto d : dims) n *= d;
    return n;
  }
};

namespace detail {

inline std::string slurp(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw std::runtime_error(path + ": cannot open");
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

// raw_data holds the values little-endian, as the hosts dpod runs on store them.
static_assert(std::endian::native == std::endian::little);
template <typename T, typename Out>
void append_raw(const std::string& raw, int64_t n, std::vector<Out>& out, const std::string& what) {
  if (raw.size() != static_cast<size_t>(n) * sizeof(T))
    throw std::runtime_error(what + ": raw_data of " + std::to_string(raw.size()) + " bytes for " +
                             std::to_string(n) + " elements");
  for (int64_t i = 0; i < n; ++i) {
    T v;
    std::memcpy(&v, raw.data() + i * sizeof(T), sizeof(T));
    out.push_back(static_cast<Out>(v));
  }
}

}  // namespace detail

// `what` names the source in error messages.
inline TensorData tensor_data(const onnx::TensorProto& t, const std::string& what) {
  TensorData d;
  d.name = t.name();
  d.dims.assign(t.dims().begin(), t.dims().end());
  d.data_type = t.data_type();
  const std::string& raw = t.raw_data();
  if (raw.empty()) {
    d.floats.assign(t.float_data().begin(), t.float_data().end());
    for (double v : t.double_data()) d.floats.push_back(static_cast<float>(v));
    d.ints.assign(t.int32_data().begin(), t.int32_data().end());  // also 8- and 16-bit integers and bool
    d.ints.insert(d.ints.end(), t.int64_data().begin(), t.int64_data().end());
    for (uint64_t v : t.uint64_data()) d.ints.push_back(static_cast<int64_t>(v));
    return d;
  }
  const int64_t n = d.numel();
  switch (d.data_type) {
    case onnx::TensorProto::FLOAT:
      detail::append_raw<float>(raw, n, d.floats, what);
      break;
    case onnx::TensorProto::DOUBLE:
      detail::append_raw<double>(raw, n, d.floats, what);
      break;
    case onnx::TensorProto::INT64:
      detail::append_raw<int64_t>(raw, n, d.ints, what);
      break;
    case onnx::TensorProto::INT32:
      detail::append_raw<int32_t>(raw, n, d.ints, what);
      break;
    case onnx::TensorProto::UINT8:
    case onnx::TensorProto::BOOL:
      detail::append_raw<uint8_t>(raw, n, d.ints, what);
      break;
    case onnx::TensorProto::INT8:
      detail::append_raw<int8_t>(raw, n, d.ints, what);
      break;
    default:
      throw std::runtime_error(what + ": unsupported tensor data type " + std::to_string(d.data_type));
  }
  return d;
}

inline TensorData read_tensor(const std::string& path) {
  onnx::TensorProto t;
  if (!t.ParseFromString(detail::slurp(path)))
    throw std::runtime_error(path +
                             ": not an ONNX tensor, or a corrupt or truncated one (protobuf parse failed)");
  return tensor_data(t, path);
}

inline onnx::ModelProto read_model(const std::string& path) {
  onnx::ModelProto m;
  if (!m.ParseFromString(detail::slurp(path)))
    throw std::runtime_error(path +
                             ": not an ONNX model, or a corrupt or truncated one (protobuf parse failed)");
  if (!m.has_graph()) throw std::runtime_error(path + ": not an ONNX model (no graph)");
  return m;
}

// The opset version of the default ("" or "ai.onnx") domain; 0 when the model names none.
inline int64_t opset(const onnx::ModelProto& m) {
  int64_t version = 0;
  for (const auto& op : m.opset_import())
    if (op.domain().empty() || op.domain() == "ai.onnx") version = op.version();
  return version;
}

inline const onnx::AttributeProto* attr(const onnx::NodeProto& n, const std::string& name) {
  for (const auto& a : n.attribute())
    if (a.name() == name) return &a;
  return nullptr;
}
inline int64_t attr_int(const onnx::NodeProto& n, const std::string& name, int64_t fallback) {
  auto* a = attr(n, name);
  return a ? a->i() : fallback;
}
inline float attr_float(const onnx::NodeProto& n, const std::string& name, float fallback) {
  auto* a = attr(n, name);
  return a ? a->f() : fallback;
}
inline std::string attr_string(const onnx::NodeProto& n, const std::string& name,
                               const std::string& fallback) {
  auto* a = attr(n, name);
  return a ? a->s() : fallback;
}
inline std::vector<int64_t> attr_ints(const onnx::NodeProto& n, const std::string& name) {
  auto* a = attr(n, name);
  return a ? std::vector<int64_t>(a->ints().begin(), a->ints().end()) : std::vector<int64_t>{};
}

}  // namespace onnx_data
