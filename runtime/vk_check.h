// Error handling for every Vulkan call: VK_CHECK throws dpod::vk::Error naming the VkResult, the call and
// file:line. It is active in release builds, since a failed allocation on a user's GPU must not pass silently.
#pragma once
#include <stdexcept>
#include <string>

#include "runtime/vulkan_api.h"

namespace dpod::vk {

const char* result_name(VkResult result);

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
  Error(VkResult result, const char* call, const char* file, int line);
  VkResult result = VK_SUCCESS;
};

}  // namespace dpod::vk

#define VK_CHECK(call)                                                                  \
  do {                                                                                  \
    VkResult dpod_vk_result_ = (call);                                                  \
    if (dpod_vk_result_ != VK_SUCCESS)                                                  \
      throw ::dpod::vk::Error(dpod_vk_result_, #call, __FILE__, __LINE__);              \
  } while (0)
