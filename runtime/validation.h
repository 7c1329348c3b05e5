// The Khronos validation layer, switched on by the environment: DPOD_VALIDATION=1 enables the layer (with
// synchronization validation) and prints every message it reports on stderr; DPOD_VALIDATION=fatal also
// aborts the process at the first one, so that the test which caused it fails (ctest sets this).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "runtime/vulkan_api.h"

namespace dpod::vk {

enum class ValidationMode { Off, Report, Fatal };

// DPOD_VALIDATION: unset, "" or "0" = Off; "1"/"on"/"report" = Report; "fatal" = Fatal. Anything else
// is refused (Error) rather than silently ignored.
ValidationMode validation_mode();

// What vkCreateInstance needs for the current mode; throws Error when validation is asked for and the
// layer is not installed. The object must outlive vkCreateInstance (it owns the pNext chain).
struct ValidationRequest {
  std::vector<const char*> layers;
  std::vector<const char*> extensions;
  std::vector<VkValidationFeatureEnableEXT> enables;
  VkValidationFeaturesEXT features{VK_STRUCTURE_TYPE_VALIDATION_FEATURES_EXT};
  const void* chain() const { return enables.empty() ? nullptr : &features; }
};
void prepare_validation(ValidationRequest& request);

// The messenger of an instance made with prepare_validation (VK_NULL_HANDLE when validation is off).
VkDebugUtilsMessengerEXT create_messenger(VkInstance instance);
void destroy_messenger(VkInstance instance, VkDebugUtilsMessengerEXT messenger);


// Names a Vulkan object in validation messages (no-op without validation).
void name_object(VkDevice device, VkObjectType type, uint64_t handle, const std::string& name);

}  // namespace dpod::vk
