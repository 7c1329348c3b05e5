// RAII Vulkan images for the renderer: a 2D image with its memory and a view (render targets, textures).
#pragma once
#include <cstdint>

#include "runtime/vk_handle.h"
#include "runtime/device.h"

namespace dpod::render {

class GpuImage {
 public:
  GpuImage(vk::Device& device, uint32_t width, uint32_t height, VkFormat format, VkImageUsageFlags usage,
           VkImageAspectFlags aspect);
  GpuImage(const GpuImage&) = delete;
  GpuImage& operator=(const GpuImage&) = delete;

  VkImage image() const { return image_.get(); }
  VkImageView view() const { return view_.get(); }
  VkFormat format() const { return format_; }
  uint32_t width() const { return width_; }
  uint32_t height() const { return height_; }

  // Uploads tightly packed texels (through the device's staging buffer) and leaves the image in
  // SHADER_READ_ONLY_OPTIMAL layout; for textures.
  void upload(const void* data, uint64_t bytes);

 private:
  vk::Device& device_;
  // Destroyed in reverse order: the view, the image, its memory.
  vk::UniqueMemory memory_;
  vk::UniqueImage image_;
  vk::UniqueImageView view_;
  VkFormat format_;
  uint32_t width_, height_;
  VkImageAspectFlags aspect_;
};

// Records a layout transition with a full barrier (for one-off uploads; not on the per-frame path).
void transition(VkCommandBuffer cmd, VkImage image, VkImageAspectFlags aspect, VkImageLayout from,
                VkImageLayout to);

}  // namespace dpod::render
