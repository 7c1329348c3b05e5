// BOP results CSV (dpod eval --csv, dpod refine): pose/bop_io.h parse_bop_results.
#include "fuzz_util.h"
#include "pose/bop_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string csv(reinterpret_cast<const char*>(data), size);
  return dpod::fuzz::refuse_cleanly([&] { dpod::pose::parse_bop_results(csv, "fuzz.csv"); });
}
