// PLY models (BOP/LineMOD, ASCII and binary little-endian): renderer/model.h load_ply.
#include "fuzz_util.h"
#include "renderer/model.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = dpod::fuzz::as_file(data, size, ".ply");
  return dpod::fuzz::refuse_cleanly([&] { dpod::render::load_ply(path); });
}
