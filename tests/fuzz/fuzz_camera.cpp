// A dataset's camera.json and models_info.json: pose/bop_io.h.
#include "fuzz_util.h"
#include "pose/bop_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = dpod::fuzz::as_file(data, size, ".json");
  dpod::fuzz::refuse_cleanly([&] { dpod::pose::read_camera(path); });
  return dpod::fuzz::refuse_cleanly([&] { dpod::pose::read_models_info(path); });
}
