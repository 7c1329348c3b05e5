// A Vulkan buffer with its own memory (RAII). Device buffers are storage buffers, host-mapped when the
// device's memory allows it (lavapipe, integrated GPUs, resizable BAR); otherwise data moves through the
// device's staging buffer.
#pragma once
#include <cstdint>
#include <cstring>

#include "runtime/device.h"
#include "runtime/vk_handle.h"

namespace dpod::vk {

enum class BufferKind {
  Device,   // storage + transfer; device-local, mapped if that memory is host-visible
  Staging,  // transfer source/destination; host-visible and coherent
  Vertex,   // vertex/index + storage + transfer
};

class Buffer {
 public:
  Buffer(Device& device, uint64_t bytes, BufferKind kind = BufferKind::Device);
  Buffer(Buffer&& other) noexcept;
  Buffer& operator=(Buffer&& other) noexcept;

  VkBuffer handle() const { return buffer_.get(); }
  uint64_t size() const { return size_; }
  Device& device() const { return *device_; }
  // Host pointer when the memory is host-visible, else nullptr.
  void* mapped() const { return mapped_; }

  // Copies host data in/out, through the staging buffer when the memory is not host-visible.
  void write(const void* data, uint64_t bytes, uint64_t offset = 0);
  void read(void* data, uint64_t bytes, uint64_t offset = 0) const;
  void fill_zero();

 private:
  Device* device_ = nullptr;
  UniqueMemory memory_;  // freed after the buffer (declared first); freeing it also unmaps it
  UniqueBuffer buffer_;
  uint64_t size_ = 0;
  void* mapped_ = nullptr;
};

}  // namespace dpod::vk
