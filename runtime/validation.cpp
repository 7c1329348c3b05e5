#include "runtime/validation.h"

#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "runtime/vk_check.h"

namespace dpod::vk {
namespace {

constexpr const char* kLayer = "VK_LAYER_KHRONOS_validation";

VKAPI_ATTR VkBool32 VKAPI_CALL on_message(VkDebugUtilsMessageSeverityFlagBitsEXT severity,
                                          VkDebugUtilsMessageTypeFlagsEXT,
                                          const VkDebugUtilsMessengerCallbackDataEXT* data, void*) {
  const bool error = severity & VK_DEBUG_UTILS_MESSAGE_SEVERITY_ERROR_BIT_EXT;
  std::fprintf(stderr, "dpod: Vulkan validation %s: %s\n", error ? "error" : "warning",
               data && data->pMessage ? data->pMessage : "(no message)");
  std::fflush(stderr);
  // Abort rather than throw: the callback runs inside the driver's call, where no exception may pass.
  if (validation_mode() == ValidationMode::Fatal) std::abort();
  return VK_FALSE;
}

bool layer_installed() {
  uint32_t n = 0;
  if (vkEnumerateInstanceLayerProperties(&n, nullptr) != VK_SUCCESS) return false;
  std::vector<VkLayerProperties> layers(n);
  if (n && vkEnumerateInstanceLayerProperties(&n, layers.data()) != VK_SUCCESS) return false;
  for (const auto& l : layers)
    if (std::strcmp(l.layerName, kLayer) == 0) return true;
  return false;
}

}  // namespace

ValidationMode validation_mode() {
  const char* env = std::getenv("DPOD_VALIDATION");
  if (!env || !*env || std::strcmp(env, "0") == 0 || std::strcmp(env, "off") == 0) return ValidationMode::Off;
  if (std::strcmp(env, "fatal") == 0) return ValidationMode::Fatal;
  if (std::strcmp(env, "1") == 0 || std::strcmp(env, "on") == 0 || std::strcmp(env, "report") == 0)
    return ValidationMode::Report;
  throw Error(std::string("DPOD_VALIDATION='") + env + "': expected 0, 1 or fatal");
}

void prepare_validation(ValidationRequest& r) {
  if (validation_mode() == ValidationMode::Off) return;
  if (!layer_installed())
    throw Error(std::string("DPOD_VALIDATION is set but the Vulkan loader has no ") + kLayer +
                " (apt install vulkan-validationlayers)");
  r.layers = {kLayer};
  r.extensions = {VK_EXT_DEBUG_UTILS_EXTENSION_NAME, VK_EXT_VALIDATION_FEATURES_EXTENSION_NAME};
  r.enables = {VK_VALIDATION_FEATURE_ENABLE_SYNCHRONIZATION_VALIDATION_EXT};
  r.features.enabledValidationFeatureCount = static_cast<uint32_t>(r.enables.size());
  r.features.pEnabledValidationFeatures = r.enables.data();
}

VkDebugUtilsMessengerEXT create_messenger(VkInstance instance) {
  if (validation_mode() == ValidationMode::Off || !vkCreateDebugUtilsMessengerEXT) return VK_NULL_HANDLE;
  VkDebugUtilsMessengerCreateInfoEXT ci{VK_STRUCTURE_TYPE_DEBUG_UTILS_MESSENGER_CREATE_INFO_EXT};
  ci.messageSeverity =
      VK_DEBUG_UTILS_MESSAGE_SEVERITY_WARNING_BIT_EXT | VK_DEBUG_UTILS_MESSAGE_SEVERITY_ERROR_BIT_EXT;
  ci.messageType = VK_DEBUG_UTILS_MESSAGE_TYPE_GENERAL_BIT_EXT |
                   VK_DEBUG_UTILS_MESSAGE_TYPE_VALIDATION_BIT_EXT |
                   VK_DEBUG_UTILS_MESSAGE_TYPE_PERFORMANCE_BIT_EXT;
  ci.pfnUserCallback = on_message;
  VkDebugUtilsMessengerEXT m = VK_NULL_HANDLE;
  VK_CHECK(vkCreateDebugUtilsMessengerEXT(instance, &ci, nullptr, &m));
  return m;
}

void destroy_messenger(VkInstance instance, VkDebugUtilsMessengerEXT messenger) {
  if (messenger && vkDestroyDebugUtilsMessengerEXT)
    vkDestroyDebugUtilsMessengerEXT(instance, messenger, nullptr);
}

void name_object(VkDevice device, VkObjectType type, uint64_t handle, const std::string& name) {
  if (!vkSetDebugUtilsObjectNameEXT || !handle) return;
  VkDebugUtilsObjectNameInfoEXT ni{VK_STRUCTURE_TYPE_DEBUG_UTILS_OBJECT_NAME_INFO_EXT};
  ni.objectType = type;
  ni.objectHandle = handle;
  ni.pObjectName = name.c_str();
  vkSetDebugUtilsObjectNameEXT(device, &ni);
}

}  // namespace dpod::vk
