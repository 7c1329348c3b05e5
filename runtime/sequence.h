// A command sequence (Kompute's idea): records many dispatches with a memory barrier after each, then submits
// them once. A recorded sequence can be submitted again (a network's forward pass is recorded once per shape).
#pragma once
#include <initializer_list>
#include <string>
#include <utility>
#include <vector>

#include "runtime/buffer.h"
#include "runtime/pipeline.h"

namespace dpod::vk {

class Sequence {
 public:
  explicit Sequence(Device& device);
  ~Sequence();
  Sequence(const Sequence&) = delete;
  Sequence& operator=(const Sequence&) = delete;

  // Records one dispatch of `groups` workgroups over the given buffers (binding i = buffers[i]).
  void dispatch(const ComputePipeline& p, std::initializer_list<const Buffer*> buffers, const void* push,
                uint32_t push_bytes, uint32_t gx, uint32_t gy = 1, uint32_t gz = 1);
  void dispatch(const ComputePipeline& p, const std::vector<const Buffer*>& buffers, const void* push,
                uint32_t push_bytes, uint32_t gx, uint32_t gy = 1, uint32_t gz = 1);
  // A 1-D dispatch of `invocations` threads; folded into (x, y) workgroups when x alone would exceed the
  // device's limit (the shader reads its index with linear_index() from shaders/linear_index.glsl).
  void dispatch_linear(const ComputePipeline& p, std::initializer_list<const Buffer*> buffers, const void* push,
                       uint32_t push_bytes, int64_t invocations);
  void copy(const Buffer& src, const Buffer& dst, uint64_t bytes, uint64_t src_offset = 0, uint64_t dst_offset = 0);
  void fill_zero(const Buffer& dst);
  // Barrier: all earlier shader and transfer writes visible to all later reads and writes.
  void barrier();
  VkCommandBuffer command_buffer();  // for recording other commands (the renderer's passes)

  // Ends recording (once), submits and waits. May be called again to re-run the same commands.
  void submit();
  // Forgets everything recorded; the sequence can record anew.
  void reset();
  size_t dispatch_count() const { return dispatches_; }

  // Profiling: with timestamps on (before recording), every dispatch is timed; after a submit, timings()
  // gives (shader name, ms) per dispatch in recording order. On a GPU the times are device timestamps. On a
  // CPU device (lavapipe) timestamps do not bracket a dispatch's execution (they summed to 6 ms of a 1 s
  // training step), so there each dispatch is recorded into a command buffer of its own, submitted alone
  // and timed on the host clock: submit overhead (~0.05 ms) included, commands between dispatches as
  // "transfer".
  void enable_timestamps(uint32_t max_dispatches = 4096);
  std::vector<std::pair<std::string, double>> timings() const;
  // The same, with the bytes of the buffers each dispatch bound (each buffer counted once, whole; 0 for
  // "transfer"): for an elementwise layer what it reads and writes, for `dpod bench train`'s GB/s.
  struct Timing {
    std::string label;
    double ms;
    uint64_t bytes;
  };
  std::vector<Timing> timing_details() const;
  // Timed dispatches recorded from now on are labelled "scope: shader" (a layer name, say); "" for none.
  void set_scope(std::string scope) { scope_ = std::move(scope); }
  Device& device() const { return device_; }

 private:
  void begin_if_needed();
  VkDescriptorSet allocate_set(VkDescriptorSetLayout layout, uint32_t bindings);

  Device& device_;
  VkCommandBuffer cmd_ = VK_NULL_HANDLE;
  std::vector<VkDescriptorPool> pools_;
  uint32_t sets_in_pool_ = 0;
  VkCommandBuffer allocate_command_buffer() const;
  void end_segment(const std::string& label, uint64_t bytes);  // host timing: closes the command buffer

  VkQueryPool queries_ = VK_NULL_HANDLE;
  bool host_timing_ = false;
  std::vector<VkCommandBuffer> segments_;  // host timing: closed command buffers, one per labels_ entry
  std::vector<double> host_ms_;
  uint32_t max_queries_ = 0;
  std::vector<std::string> labels_;
  std::vector<uint64_t> bytes_;  // per labels_ entry
  std::string scope_;
  bool recording_ = false;
  bool ended_ = false;
  size_t dispatches_ = 0;
};

}  // namespace dpod::vk
