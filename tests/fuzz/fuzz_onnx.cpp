// ONNX models: runtime/onnx_import.h import_onnx_bytes (libonnx parses, dpod checks and converts).
#include "fuzz_util.h"
#include "runtime/onnx_import.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  return dpod::fuzz::refuse_cleanly([&] { dpod::net::import_onnx_bytes(bytes, "fuzz.onnx"); });
}
