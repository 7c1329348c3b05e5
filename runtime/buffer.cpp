#include "runtime/buffer.h"

#include <algorithm>

#include <string>
#include <utility>

namespace dpod::vk {
namespace {
std::string mib(uint64_t bytes) {
  return std::to_string((bytes + (1 << 20) - 1) >> 20) + " MiB";
}

// One line a user can act on, instead of a VkResult from deep inside a layer.
Error out_of_memory(uint64_t bytes, uint64_t heap, const std::string& why) {
  Error e("out of device memory: a buffer of " + mib(bytes) + " " + why + " of " + mib(heap) +
          " (use a smaller --batch or --size)");
  e.result = VK_ERROR_OUT_OF_DEVICE_MEMORY;
  return e;
}
}  // namespace

Buffer::Buffer(Device& device, uint64_t bytes, BufferKind kind) : device_(&device), size_(bytes) {
  // Vulkan forbids empty buffers, and the elementwise shaders read and write whole vec4s
  // (shaders/vec4_elementwise.glsl): allocate whole 16-byte units, keeping size() honest.
  bytes = std::max<uint64_t>(16, (bytes + 15) / 16 * 16);
  VkBufferCreateInfo ci{VK_STRUCTURE_TYPE_BUFFER_CREATE_INFO};
  ci.size = bytes;
  ci.sharingMode = VK_SHARING_MODE_EXCLUSIVE;
  VkMemoryPropertyFlags required = 0, preferred = 0;
  const VkBufferUsageFlags transfer = VK_BUFFER_USAGE_TRANSFER_SRC_BIT | VK_BUFFER_USAGE_TRANSFER_DST_BIT;
  switch (kind) {
    case BufferKind::Device:
      ci.usage = VK_BUFFER_USAGE_STORAGE_BUFFER_BIT | transfer;
      preferred = VK_MEMORY_PROPERTY_DEVICE_LOCAL_BIT;
      break;
    case BufferKind::Vertex:
      ci.usage = VK_BUFFER_USAGE_VERTEX_BUFFER_BIT | VK_BUFFER_USAGE_INDEX_BUFFER_BIT |
                 VK_BUFFER_USAGE_STORAGE_BUFFER_BIT | transfer;
      preferred = VK_MEMORY_PROPERTY_DEVICE_LOCAL_BIT;
      break;
    case BufferKind::Staging:
      ci.usage = transfer;
      required = VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | VK_MEMORY_PROPERTY_HOST_COHERENT_BIT;
      preferred = VK_MEMORY_PROPERTY_HOST_CACHED_BIT;
      break;
  }
  VkDevice dev = device.handle();
  const bool storage = ci.usage & VK_BUFFER_USAGE_STORAGE_BUFFER_BIT;
  if (storage && bytes > device.info().max_storage_buffer_range)
    throw out_of_memory(bytes, device.info().max_storage_buffer_range,
                        "exceeds the device's largest storage buffer");
  buffer_ = UniqueBuffer(device);
  memory_ = UniqueMemory(device);
  const VkResult created = vkCreateBuffer(dev, &ci, nullptr, buffer_.out());
  if (created == VK_ERROR_OUT_OF_DEVICE_MEMORY || created == VK_ERROR_OUT_OF_HOST_MEMORY)
    throw out_of_memory(bytes, device.info().device_local_bytes,
                        std::string("cannot be made (") + result_name(created) + ") with a device memory");
  VK_CHECK(created);
  {  // a throw below frees what was made (vk_handle.h)
    VkMemoryRequirements req{};
    vkGetBufferMemoryRequirements(dev, buffer_, &req);
    uint32_t type = device.memory_type(req.memoryTypeBits, required, preferred);
    VkMemoryAllocateInfo ai{VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
    ai.allocationSize = req.size;
    ai.memoryTypeIndex = type;
    // Larger than the heap is refused here: Vulkan leaves vkAllocateMemory's behaviour then undefined.
    const uint64_t heap = device.heap_bytes(type);
    if (req.size > heap) throw out_of_memory(req.size, heap, "exceeds the device's memory heap");
    const VkResult r = vkAllocateMemory(dev, &ai, nullptr, memory_.out());
    if (r == VK_ERROR_OUT_OF_DEVICE_MEMORY || r == VK_ERROR_OUT_OF_HOST_MEMORY)
      throw out_of_memory(req.size, heap, std::string("does not fit (") + result_name(r) + ")");
    VK_CHECK(r);
    VK_CHECK(vkBindBufferMemory(dev, buffer_, memory_, 0));
    VkMemoryPropertyFlags f = device.memory_flags(type);
    if ((f & VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT) && (f & VK_MEMORY_PROPERTY_HOST_COHERENT_BIT))
      VK_CHECK(vkMapMemory(dev, memory_, 0, VK_WHOLE_SIZE, 0, &mapped_));
  }
}

Buffer::Buffer(Buffer&& o) noexcept
    : device_(o.device_),
      memory_(std::move(o.memory_)),
      buffer_(std::move(o.buffer_)),
      size_(o.size_),
      mapped_(std::exchange(o.mapped_, nullptr)) {}

Buffer& Buffer::operator=(Buffer&& o) noexcept {
  if (this != &o) {
    buffer_ = std::move(o.buffer_);  // the old buffer goes before its memory
    memory_ = std::move(o.memory_);
    device_ = o.device_;
    size_ = o.size_;
    mapped_ = std::exchange(o.mapped_, nullptr);
  }
  return *this;
}

void Buffer::write(const void* data, uint64_t bytes, uint64_t offset) {
  if (offset + bytes > size_) throw Error("Buffer::write past the end of the buffer");
  if (bytes == 0) return;
  if (mapped_) {
    std::memcpy(static_cast<char*>(mapped_) + offset, data, bytes);
    return;
  }
  Buffer& st = device_->staging(bytes);
  std::memcpy(st.mapped(), data, bytes);
  device_->run_now([&](VkCommandBuffer cmd) {
    VkBufferCopy c{0, offset, bytes};
    vkCmdCopyBuffer(cmd, st.handle(), buffer_, 1, &c);
  });
}

void Buffer::read(void* data, uint64_t bytes, uint64_t offset) const {
  if (offset + bytes > size_) throw Error("Buffer::read past the end of the buffer");
  if (bytes == 0) return;
  if (mapped_) {
    std::memcpy(data, static_cast<const char*>(mapped_) + offset, bytes);
    return;
  }
  Buffer& st = device_->staging(bytes);
  device_->run_now([&](VkCommandBuffer cmd) {
    VkBufferCopy c{offset, 0, bytes};
    vkCmdCopyBuffer(cmd, buffer_, st.handle(), 1, &c);
  });
  std::memcpy(data, st.mapped(), bytes);
}

void Buffer::fill_zero() {
  if (mapped_) {
    std::memset(mapped_, 0, size_);
    return;
  }
  device_->run_now([&](VkCommandBuffer cmd) { vkCmdFillBuffer(cmd, buffer_, 0, VK_WHOLE_SIZE, 0); });
}

}  // namespace dpod::vk
