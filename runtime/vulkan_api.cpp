#include "runtime/vulkan_api.h"

#include <dlfcn.h>

#include <cstdlib>
#include <mutex>

#include "runtime/vk_check.h"

PFN_vkGetInstanceProcAddr vkGetInstanceProcAddr = nullptr;
#define DPOD_VK_GLOBAL(name) PFN_##name name = nullptr;
#define DPOD_VK_FN(name) PFN_##name name = nullptr;
#include "runtime/vk_functions.inc"
#undef DPOD_VK_GLOBAL
#undef DPOD_VK_FN

namespace dpod::vk {

namespace {
bool cpu_has_avx512() {
#if defined(__x86_64__) || defined(__i386__)
  return __builtin_cpu_supports("avx512f");
#else
  return false;
#endif
}
bool width_chosen_by_dpod = false;
}  // namespace

const char* lavapipe_width_default(const char* user_value, bool avx512) {
  if (user_value && *user_value) return "";
  return avx512 ? "512" : "";
}

std::string lavapipe_width_note() {
  const char* w = std::getenv("LP_NATIVE_VECTOR_WIDTH");
  if (width_chosen_by_dpod) return std::string(w) + " bits (dpod's default on this AVX-512 CPU; LP_NATIVE_VECTOR_WIDTH=256 for lavapipe's own)";
  if (w && *w) return std::string(w) + " bits (LP_NATIVE_VECTOR_WIDTH)";
  return "lavapipe's default (no AVX-512 here)";
}

void load_loader() {
  static std::once_flag once;
  static std::string failure;
  std::call_once(once, [] {
    // lavapipe reads the width when the loader opens it, so it must be set before dlopen.
    const char* width = lavapipe_width_default(std::getenv("LP_NATIVE_VECTOR_WIDTH"), cpu_has_avx512());
    if (*width) {
      setenv("LP_NATIVE_VECTOR_WIDTH", width, 0);
      width_chosen_by_dpod = true;
    }
    void* lib = dlopen("libvulkan.so.1", RTLD_NOW | RTLD_LOCAL);
    if (!lib) lib = dlopen("libvulkan.so", RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
      failure =
          "no Vulkan loader (libvulkan.so.1) found: install libvulkan1 and a driver such as mesa-vulkan-drivers";
      return;
    }
    vkGetInstanceProcAddr = reinterpret_cast<PFN_vkGetInstanceProcAddr>(dlsym(lib, "vkGetInstanceProcAddr"));
    if (!vkGetInstanceProcAddr) {
      failure = "the Vulkan loader has no vkGetInstanceProcAddr";
      return;
    }
#define DPOD_VK_GLOBAL(name) name = reinterpret_cast<PFN_##name>(vkGetInstanceProcAddr(nullptr, #name));
#define DPOD_VK_FN(name)
#include "runtime/vk_functions.inc"
#undef DPOD_VK_GLOBAL
#undef DPOD_VK_FN
    if (!vkCreateInstance) failure = "the Vulkan loader has no vkCreateInstance";
  });
  if (!failure.empty()) throw Error(failure);
}

void load_instance_functions(VkInstance instance) {
#define DPOD_VK_GLOBAL(name)
#define DPOD_VK_FN(name) name = reinterpret_cast<PFN_##name>(vkGetInstanceProcAddr(instance, #name));
#include "runtime/vk_functions.inc"
#undef DPOD_VK_GLOBAL
#undef DPOD_VK_FN
}

const char* result_name(VkResult r) {
  switch (r) {
#define CASE(x) \
  case x:       \
    return #x;
    CASE(VK_SUCCESS)
    CASE(VK_NOT_READY)
    CASE(VK_TIMEOUT)
    CASE(VK_EVENT_SET)
    CASE(VK_EVENT_RESET)
    CASE(VK_INCOMPLETE)
    CASE(VK_ERROR_OUT_OF_HOST_MEMORY)
    CASE(VK_ERROR_OUT_OF_DEVICE_MEMORY)
    CASE(VK_ERROR_INITIALIZATION_FAILED)
    CASE(VK_ERROR_DEVICE_LOST)
    CASE(VK_ERROR_MEMORY_MAP_FAILED)
    CASE(VK_ERROR_LAYER_NOT_PRESENT)
    CASE(VK_ERROR_EXTENSION_NOT_PRESENT)
    CASE(VK_ERROR_FEATURE_NOT_PRESENT)
    CASE(VK_ERROR_INCOMPATIBLE_DRIVER)
    CASE(VK_ERROR_TOO_MANY_OBJECTS)
    CASE(VK_ERROR_FORMAT_NOT_SUPPORTED)
    CASE(VK_ERROR_FRAGMENTED_POOL)
    CASE(VK_ERROR_UNKNOWN)
    CASE(VK_ERROR_OUT_OF_POOL_MEMORY)
    CASE(VK_ERROR_INVALID_EXTERNAL_HANDLE)
    CASE(VK_ERROR_FRAGMENTATION)
#undef CASE
    default:
      return "VK_RESULT_UNKNOWN";
  }
}

namespace {
std::string error_message(VkResult r, const char* call, const char* file, int line) {
  const std::string where = std::string(result_name(r)) + " from " + call + " at " + file + ":" + std::to_string(line);
  // What a user can do about a lost device, since every later call on it fails too.
  if (r == VK_ERROR_DEVICE_LOST)
    return "the Vulkan device was lost (" + where +
           "): a driver reset or a GPU fault; run again (a training run continues from its last checkpoint "
           "with --resume)";
  return where;
}
}  // namespace

Error::Error(VkResult r, const char* call, const char* file, int line)
    : std::runtime_error(error_message(r, call, file, line)), result(r) {}

}  // namespace dpod::vk
