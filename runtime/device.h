// The Vulkan device: instance, physical and logical device, one compute+graphics queue, command pool, and the
// caches that live with the device (compute pipelines keyed by shader and specialization constants, the
// staging buffer). Every other runtime object borrows a Device& and must not outlive it.
#pragma once
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include "runtime/vk_check.h"

namespace dpod::vk {

struct DeviceInfo {
  uint32_t index = 0;
  std::string name;
  std::string type;  // "discrete GPU", "integrated GPU", "virtual GPU", "CPU", "other"
  uint32_t api_version = 0;
  std::string driver_version;
  uint32_t max_workgroup_invocations = 0;
  uint32_t max_workgroup_size[3] = {0, 0, 0};
  uint32_t max_shared_memory = 0;
  uint64_t max_storage_buffer_range = 0;
  uint32_t max_uniform_buffer_range = 0;
  uint32_t max_push_constants = 0;
  uint32_t subgroup_size = 0;
  bool subgroup_shuffle = false;  // compute shaders may use subgroupShuffle (GL_KHR_shader_subgroup_shuffle)
  // The subgroup sizes a compute shader may run with (VK_EXT_subgroup_size_control); 0 where unknown.
  uint32_t subgroup_min = 0, subgroup_max = 0;
  uint64_t device_local_bytes = 0;
  bool usable = false;  // Vulkan 1.1+ with a compute queue
  std::string api_string() const;
  // Whether the subgroup kernels (conv2d_sg, gemm_sg, conv2d_grad_weight_sg) may run: they need shuffles and
  // a subgroup of exactly subgroup_size lanes (a power of two, 4-64) in every dispatch. Devices that vary it
  // (Intel, AMD's wave32/64) get the plain kernels until the pipelines ask for a size.
  bool fixed_subgroup_kernels() const;
};

// Lists every physical device the loader reports (throws Error when there is no loader or no device).
std::vector<DeviceInfo> list_devices();

class Buffer;
struct ComputePipeline;

// One of the Device's own handles (instance, messenger, logical device, and what is made from the device
// alone) with how to destroy it: the Device's members are destroyed in reverse order of declaration, so a
// constructor that throws half-way frees what it made, and the destructor only waits for the device.
template <typename T>
class Owned {
 public:
  Owned() = default;
  Owned(T handle, std::function<void(T)> destroy) : handle_(handle), destroy_(std::move(destroy)) {}
  ~Owned() { reset(); }
  Owned(Owned&& o) noexcept : handle_(std::exchange(o.handle_, T{})), destroy_(std::move(o.destroy_)) {}
  Owned& operator=(Owned&& o) noexcept {
    if (this != &o) {
      reset();
      handle_ = std::exchange(o.handle_, T{});
      destroy_ = std::move(o.destroy_);
    }
    return *this;
  }
  void reset() {
    if (handle_ && destroy_) destroy_(handle_);
    handle_ = T{};
  }
  T get() const { return handle_; }
  void leak() { handle_ = T{}; }  // after a real fence timeout: the device may still use it (Device::hung)

 private:
  T handle_{};
  std::function<void(T)> destroy_;
};

class Device {
 public:
  // selector: "" (then $DPOD_DEVICE, then the first discrete/integrated GPU, then lavapipe), an index
  // ("1"), or a case-insensitive substring of the device name ("llvmpipe", "nvidia").
  explicit Device(const std::string& selector = "");
  ~Device();
  Device(const Device&) = delete;
  Device& operator=(const Device&) = delete;

  const DeviceInfo& info() const { return info_; }
  VkDevice handle() const { return device_.get(); }
  VkPhysicalDevice physical() const { return physical_; }
  VkQueue queue() const { return queue_; }
  uint32_t queue_family() const { return queue_family_; }
  VkCommandPool command_pool() const { return command_pool_.get(); }
  const VkPhysicalDeviceLimits& limits() const { return limits_; }

  // Index of a memory type allowed by type_bits with all `required` flags, preferring `preferred`.
  uint32_t memory_type(uint32_t type_bits, VkMemoryPropertyFlags required,
                       VkMemoryPropertyFlags preferred) const;
  VkMemoryPropertyFlags memory_flags(uint32_t type) const;
  // The size of the heap a memory type allocates from.
  uint64_t heap_bytes(uint32_t type) const;

  // Cached compute pipeline for an embedded shader. Specialization constants 0..2 are the local size
  // (x, y, z); the rest are shader-specific; all are 32-bit.
  const ComputePipeline& pipeline(const std::string& shader, uint32_t bindings, uint32_t push_bytes,
                                  const std::vector<uint32_t>& spec);

  // Records commands with `record`, submits them and waits (used for uploads and one-off work).
  void run_now(const std::function<void(VkCommandBuffer)>& record);
  // Submits a recorded command buffer and waits for it to finish. The wait gives up after 600 s of waiting
  // (DPOD_FENCE_TIMEOUT_S sets another limit, for tests) with an error; time the process spends stopped
  // (SIGSTOP, Ctrl-Z, a suspended machine) does not count.
  void submit_and_wait(VkCommandBuffer cmd);
  // After a submission that did not finish in time: the device may still be using every buffer, pipeline
  // and command buffer, so the RAII wrappers leak their handles instead of destroying them (destroying
  // memory in use crashes the driver; the program is about to report the error and end anyway).
  bool hung() const { return hung_; }
  // A host-visible staging buffer of at least `bytes`, reused across calls (grown, never shrunk).
  Buffer& staging(uint64_t bytes);

 private:
  static VkResult wait_counting_only_running_time(VkDevice device, VkFence fence, bool& hung);

  // Destroyed in reverse order: the pipelines and the staging buffer, the device's objects, the device, the
  // messenger, the instance.
  Owned<VkInstance> instance_;
  Owned<VkDebugUtilsMessengerEXT> messenger_;  // DPOD_VALIDATION only
  VkPhysicalDevice physical_ = VK_NULL_HANDLE;
  Owned<VkDevice> device_;
  VkQueue queue_ = VK_NULL_HANDLE;
  uint32_t queue_family_ = 0;
  Owned<VkCommandPool> command_pool_;
  Owned<VkFence> fence_;
  Owned<VkPipelineCache> pipeline_cache_;
  VkPhysicalDeviceMemoryProperties memory_{};
  VkPhysicalDeviceLimits limits_{};
  DeviceInfo info_;
  std::map<std::string, std::unique_ptr<ComputePipeline>> pipelines_;
  std::unique_ptr<Buffer> staging_;
  std::mutex submit_mutex_;
  long submissions_ = 0;  // for the DPOD_FAULT_DEVICE_LOST_AFTER test hook
  bool hung_ = false;
};

}  // namespace dpod::vk
