// Linked into every GoogleTest executable. ctest gives each test its settings in one variable,
// DPOD_TEST_ENV="NAME=VALUE,NAME=VALUE" (tests/CMakeLists.txt), because gtest_discover_tests of CMake 3.25
// splits a list-valued ENVIRONMENT property into separate arguments and so cannot set two variables. They are
// set here before main, so before any Vulkan device is made (lavapipe reads LP_NATIVE_VECTOR_WIDTH when the
// loader opens it).
#include <cstdio>
#include <cstdlib>
#include <string>

namespace {

bool apply_test_env() {
  const char* env = std::getenv("DPOD_TEST_ENV");
  if (!env) return false;
  const std::string all = env;
  size_t begin = 0;
  while (begin < all.size()) {
    size_t end = all.find(',', begin);
    if (end == std::string::npos) end = all.size();
    const std::string item = all.substr(begin, end - begin);
    const size_t eq = item.find('=');
    if (eq == std::string::npos || eq == 0) {
      std::fprintf(stderr, "DPOD_TEST_ENV: '%s' is not NAME=VALUE\n", item.c_str());
      std::exit(2);
    }
    setenv(item.substr(0, eq).c_str(), item.substr(eq + 1).c_str(), 1);
    begin = end + 1;
  }
  return true;
}

const bool applied = apply_test_env();

}  // namespace
