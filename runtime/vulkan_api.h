// Vulkan entry points, loaded at run time from libvulkan.so.1 so that a machine without a Vulkan loader gets
// one clear error line instead of a dynamic-linker failure. Include this instead of <vulkan/vulkan.h>.
#pragma once
#ifndef VK_NO_PROTOTYPES
#define VK_NO_PROTOTYPES
#endif
#include <vulkan/vulkan.h>

#define DPOD_VK_GLOBAL(name) extern PFN_##name name;
#define DPOD_VK_FN(name) extern PFN_##name name;
extern PFN_vkGetInstanceProcAddr vkGetInstanceProcAddr;
#include "runtime/vk_functions.inc"
#undef DPOD_VK_GLOBAL
#undef DPOD_VK_FN

namespace dpod::vk {
// Opens the loader and the global entry points; throws dpod::vk::Error with a clear message when absent.
void load_loader();
// Loads every other entry point through vkGetInstanceProcAddr(instance).
void load_instance_functions(VkInstance instance);
}  // namespace dpod::vk
