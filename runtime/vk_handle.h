// RAII for Vulkan objects owned by a Device: DeviceHandle<VkBuffer, vkDestroyBuffer> destroys its handle
// when it goes out of scope, so a constructor that throws half-way frees what it made with no
// catch-and-release, and classes holding several handles get correct moves for free. Members are
// destroyed in reverse order of declaration: declare what others depend on (memory, layouts) first.
// After a real fence timeout (Device::hung) nothing is destroyed: the device may still be using it.
#pragma once

#include <utility>

#include "runtime/device.h"
#include "runtime/vulkan_api.h"

namespace dpod::vk {

// Destroy: the loaded entry point (vulkan_api.h: a function pointer filled at run time), by reference.
template <typename T, auto& Destroy>
class DeviceHandle {
 public:
  DeviceHandle() = default;
  explicit DeviceHandle(Device& device) : device_(&device) {}
  ~DeviceHandle() { reset(); }
  DeviceHandle(DeviceHandle&& o) noexcept
      : device_(o.device_), handle_(std::exchange(o.handle_, VK_NULL_HANDLE)) {}
  DeviceHandle& operator=(DeviceHandle&& o) noexcept {
    if (this != &o) {
      reset();
      device_ = o.device_;
      handle_ = std::exchange(o.handle_, VK_NULL_HANDLE);
    }
    return *this;
  }
  DeviceHandle(const DeviceHandle&) = delete;
  DeviceHandle& operator=(const DeviceHandle&) = delete;

  T get() const { return handle_; }
  operator T() const { return handle_; }  // NOLINT: passes as the raw handle to vk* calls
  // For the vkCreate* call that fills it (destroys what it held), and for arrays of one (pSetLayouts).
  T* out() {
    reset();
    return &handle_;
  }
  const T* ptr() const { return &handle_; }
  void reset() {
    if (handle_ != VK_NULL_HANDLE && device_ && !device_->hung())
      Destroy(device_->handle(), handle_, nullptr);
    handle_ = VK_NULL_HANDLE;
  }

 private:
  Device* device_ = nullptr;
  T handle_ = VK_NULL_HANDLE;
};

using UniqueBuffer = DeviceHandle<VkBuffer, vkDestroyBuffer>;
using UniqueMemory = DeviceHandle<VkDeviceMemory, vkFreeMemory>;
using UniqueImage = DeviceHandle<VkImage, vkDestroyImage>;
using UniqueImageView = DeviceHandle<VkImageView, vkDestroyImageView>;
using UniqueShaderModule = DeviceHandle<VkShaderModule, vkDestroyShaderModule>;
using UniqueSetLayout = DeviceHandle<VkDescriptorSetLayout, vkDestroyDescriptorSetLayout>;
using UniquePipelineLayout = DeviceHandle<VkPipelineLayout, vkDestroyPipelineLayout>;
using UniquePipeline = DeviceHandle<VkPipeline, vkDestroyPipeline>;
using UniqueRenderPass = DeviceHandle<VkRenderPass, vkDestroyRenderPass>;
using UniqueFramebuffer = DeviceHandle<VkFramebuffer, vkDestroyFramebuffer>;
using UniqueSampler = DeviceHandle<VkSampler, vkDestroySampler>;
using UniqueDescriptorPool = DeviceHandle<VkDescriptorPool, vkDestroyDescriptorPool>;
using UniqueQueryPool = DeviceHandle<VkQueryPool, vkDestroyQueryPool>;

}  // namespace dpod::vk
