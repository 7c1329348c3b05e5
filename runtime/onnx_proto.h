// A small reader for the parts of ONNX's protobuf files that dpod uses: ModelProto (graph, nodes, attributes,
// initializers, opset) and TensorProto (input_*.pb / output_*.pb of the ONNX conformance data). It decodes
// the protobuf wire format directly so that dpod needs neither protoc nor onnx.proto; malformed or truncated
// files raise std::runtime_error naming the file and the offset.
#pragma once
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace dpod::onnx {

enum DataType : int32_t { kFloat = 1, kUint8 = 2, kInt8 = 3, kInt32 = 6, kInt64 = 7, kBool = 9, kDouble = 11 };

struct TensorProto {
  std::string name;
  std::vector<int64_t> dims;
  int32_t data_type = 0;
  std::vector<float> floats;   // filled for float and double tensors (double converted)
  std::vector<int64_t> ints;   // filled for integer and bool tensors
  int64_t numel() const;
};

struct Attribute {
  std::string name;
  int32_t type = 0;  // AttributeProto.AttributeType: 1 FLOAT, 2 INT, 3 STRING, 4 TENSOR, 6 FLOATS, 7 INTS
  float f = 0;
  int64_t i = 0;
  std::string s;
  std::vector<float> floats;
  std::vector<int64_t> ints;
  std::vector<TensorProto> tensors;  // at most one (TENSOR)
};

struct Node {
  std::string op_type, name, domain;
  std::vector<std::string> inputs, outputs;
  std::map<std::string, Attribute> attributes;
  const Attribute* attr(const std::string& n) const;
  int64_t attr_int(const std::string& n, int64_t fallback) const;
  float attr_float(const std::string& n, float fallback) const;
  std::string attr_string(const std::string& n, const std::string& fallback) const;
  std::vector<int64_t> attr_ints(const std::string& n) const;
};

struct Model {
  int64_t opset = 0;  // version of the default ("" or "ai.onnx") domain
  std::vector<Node> nodes;
  std::vector<TensorProto> initializers;
  std::vector<std::string> inputs, outputs;  // graph input/output names, in order
};

Model read_model(const std::string& path);
TensorProto read_tensor(const std::string& path);
// Decoding from memory (`what` names the source in error messages).
Model parse_model(const std::string& bytes, const std::string& what);
TensorProto parse_tensor(const std::string& bytes, const std::string& what);

}  // namespace dpod::onnx
