// glTF 2.0 models, text (.gltf) and binary (.glb, chosen by its magic): renderer/model.h load_gltf.
#include "fuzz_util.h"
#include "renderer/model.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const bool glb = size >= 4 && std::memcmp(data, "glTF", 4) == 0;
  const std::string path = dpod::fuzz::as_file(data, size, glb ? ".glb" : ".gltf");
  return dpod::fuzz::refuse_cleanly([&] { dpod::render::load_gltf(path); });
}
