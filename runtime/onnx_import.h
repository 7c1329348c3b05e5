// Importing a plain ONNX CNN (e.g. an ImageNet encoder exported from PyTorch or converted from TensorFlow)
// into dpod's network Description, read with ONNX's own C++ library (libonnx-dev) and its shape inference.
// Supported operators: Conv (groups, depthwise, asymmetric pads, auto_pad), BatchNormalization, Relu, Clip,
// Add (of two layers), MaxPool, AveragePool, GlobalAveragePool, Flatten, Reshape to N x -1, Gemm, Concat,
// Resize (bilinear, half-pixel, integer spatial scale), Softmax, and Identity / Dropout (pass-through).
// Anything else, a shape it cannot resolve, or a corrupt or truncated file throws one line that names the
// file and the node.
#pragma once
#include <array>
#include <string>

#include "runtime/network_file.h"

namespace dpod::net {

// How an image's pixels (0..255) become the network's input: value = (pixel - mean[c]) / std[c] for the
// channels in `channels` order ("RGB" or "BGR"). Stored in the Description's metadata["input"].
struct InputConvention {
  std::array<float, 3> mean{0.485f * 255, 0.456f * 255, 0.406f * 255};  // torchvision's ImageNet default
  std::array<float, 3> std{0.229f * 255, 0.224f * 255, 0.225f * 255};
  std::string channels = "RGB";
  nlohmann::json to_json() const;
  static InputConvention from_json(const nlohmann::json& j);  // missing keys keep the defaults
  // The description's convention, or the defaults when it records none.
  static InputConvention of(const Description& d);
};

struct OnnxImportOptions {
  // Where the ONNX does not say (metadata_props "mean", "std", "channels": three numbers / RGB|BGR), this is
  // recorded; `convention_given` = the caller set it explicitly (it then wins over the file's metadata).
  InputConvention convention;
  bool convention_given = false;
  int height = 0, width = 0;  // 0: the ONNX input's own spatial size
};

Description import_onnx(const std::string& path, const OnnxImportOptions& options = {});
// The same from bytes in memory (`what` names the source in errors), for tests and fuzzing.
Description import_onnx_bytes(const std::string& bytes, const std::string& what,
                              const OnnxImportOptions& options = {});

}  // namespace dpod::net
