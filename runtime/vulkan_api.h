// Vulkan entry points, loaded at run time from libvulkan.so.1 so that a machine without a Vulkan loader gets
// one clear error line instead of a dynamic-linker failure. Include this instead of <vulkan/vulkan.h>.
#pragma once
#ifndef VK_NO_PROTOTYPES
#define VK_NO_PROTOTYPES
#endif
#include <vulkan/vulkan.h>

#include <string>

#define DPOD_VK_GLOBAL(name) extern PFN_##name name;
#define DPOD_VK_FN(name) extern PFN_##name name;
extern PFN_vkGetInstanceProcAddr vkGetInstanceProcAddr;
#include "runtime/vk_functions.inc"
#undef DPOD_VK_GLOBAL
#undef DPOD_VK_FN

namespace dpod::vk {
// Opens the loader and the global entry points; throws dpod::vk::Error with a clear message when absent.
// First sets LP_NATIVE_VECTOR_WIDTH for this process as lavapipe_width_default says.
void load_loader();
// The lavapipe vector width dpod asks for when the user has not (`user_value`: LP_NATIVE_VECTOR_WIDTH, or
// null): "512" on a CPU with AVX-512, where lavapipe's subgroups of 16 ran dpod's convolutions 1.3-1.8x and
// a training step ~5% faster than its default 256 bits (dpod bench ops / bench train); "" to leave it be.
const char* lavapipe_width_default(const char* user_value, bool cpu_has_avx512);
// Why the width is what it is, for `dpod devices`: "512 bits (dpod's default on this AVX-512 CPU)", ...
std::string lavapipe_width_note();
// Loads every other entry point through vkGetInstanceProcAddr(instance).
void load_instance_functions(VkInstance instance);
}  // namespace dpod::vk
