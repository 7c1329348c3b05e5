// dpod's network and checkpoint files: runtime/network_file.h parse.
#include "fuzz_util.h"
#include "runtime/network_file.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  return dpod::fuzz::refuse_cleanly([&] { dpod::net::parse(bytes, "fuzz.dpod"); });
}
