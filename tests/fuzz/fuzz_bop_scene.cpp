// A BOP scene's JSON files (scene_gt, scene_gt_info, scene_camera) and test_targets: pose/bop_io.h.
#include "fuzz_util.h"
#include "pose/bop_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = dpod::fuzz::as_file(data, size, ".json");
  dpod::fuzz::refuse_cleanly([&] { dpod::pose::read_scene_gt(path); });
  dpod::fuzz::refuse_cleanly([&] { dpod::pose::read_scene_gt_info(path); });
  dpod::fuzz::refuse_cleanly([&] { dpod::pose::read_scene_camera(path); });
  return dpod::fuzz::refuse_cleanly([&] { dpod::pose::read_test_targets(path); });
}
