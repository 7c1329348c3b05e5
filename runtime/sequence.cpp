#include "runtime/sequence.h"

#include <algorithm>
#include <chrono>

namespace dpod::vk {
namespace {
constexpr uint32_t kSetsPerPool = 256;
constexpr uint32_t kDescriptorsPerPool = kSetsPerPool * 8;
}  // namespace

VkCommandBuffer Sequence::allocate_command_buffer() const {
  VkCommandBufferAllocateInfo ai{VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO};
  ai.commandPool = device_.command_pool();
  ai.level = VK_COMMAND_BUFFER_LEVEL_PRIMARY;
  ai.commandBufferCount = 1;
  VkCommandBuffer cmd = VK_NULL_HANDLE;
  VK_CHECK(vkAllocateCommandBuffers(device_.handle(), &ai, &cmd));
  return cmd;
}

Sequence::Sequence(Device& device) : device_(device) { cmd_ = allocate_command_buffer(); }

Sequence::~Sequence() {
  if (device_.hung()) return;  // the device may still be reading the command buffers
  if (!segments_.empty())
    vkFreeCommandBuffers(device_.handle(), device_.command_pool(), uint32_t(segments_.size()), segments_.data());
  if (queries_) vkDestroyQueryPool(device_.handle(), queries_, nullptr);
  for (auto p : pools_) vkDestroyDescriptorPool(device_.handle(), p, nullptr);
  vkFreeCommandBuffers(device_.handle(), device_.command_pool(), 1, &cmd_);
}

void Sequence::begin_if_needed() {
  if (ended_) throw Error("Sequence: recording after submit; call reset() first");
  if (recording_) return;
  VkCommandBufferBeginInfo bi{VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
  VK_CHECK(vkBeginCommandBuffer(cmd_, &bi));
  if (queries_) vkCmdResetQueryPool(cmd_, queries_, 0, max_queries_);
  recording_ = true;
}

void Sequence::enable_timestamps(uint32_t max_dispatches) {
  if (recording_ || ended_) throw Error("Sequence::enable_timestamps must come before recording");
  if (device_.info().type == "CPU") {
    host_timing_ = true;
    max_queries_ = 2 * max_dispatches;
    return;
  }
  if (!device_.limits().timestampComputeAndGraphics) throw Error("this Vulkan device has no timestamps");
  if (queries_) vkDestroyQueryPool(device_.handle(), queries_, nullptr);
  VkQueryPoolCreateInfo ci{VK_STRUCTURE_TYPE_QUERY_POOL_CREATE_INFO};
  ci.queryType = VK_QUERY_TYPE_TIMESTAMP;
  ci.queryCount = 2 * max_dispatches;
  VK_CHECK(vkCreateQueryPool(device_.handle(), &ci, nullptr, &queries_));
  max_queries_ = ci.queryCount;
}

std::vector<std::pair<std::string, double>> Sequence::timings() const {
  std::vector<std::pair<std::string, double>> out;
  for (auto& t : timing_details()) out.emplace_back(std::move(t.label), t.ms);
  return out;
}

std::vector<Sequence::Timing> Sequence::timing_details() const {
  std::vector<Timing> out;
  if (host_timing_) {
    for (size_t i = 0; i < labels_.size() && i < host_ms_.size(); ++i)
      out.push_back({labels_[i], host_ms_[i], bytes_[i]});
    return out;
  }
  if (!queries_ || labels_.empty()) return out;
  std::vector<uint64_t> t(2 * labels_.size());
  VK_CHECK(vkGetQueryPoolResults(device_.handle(), queries_, 0, static_cast<uint32_t>(t.size()), t.size() * 8,
                                 t.data(), 8, VK_QUERY_RESULT_64_BIT | VK_QUERY_RESULT_WAIT_BIT));
  const double period_ms = device_.limits().timestampPeriod * 1e-6;
  for (size_t i = 0; i < labels_.size(); ++i)
    out.push_back({labels_[i], (t[2 * i + 1] - t[2 * i]) * period_ms, bytes_[i]});
  return out;
}

void Sequence::end_segment(const std::string& label, uint64_t bytes) {
  if (!recording_) return;
  VK_CHECK(vkEndCommandBuffer(cmd_));
  segments_.push_back(cmd_);
  labels_.push_back(label);
  bytes_.push_back(bytes);
  recording_ = false;
  cmd_ = allocate_command_buffer();
}

VkCommandBuffer Sequence::command_buffer() {
  begin_if_needed();
  return cmd_;
}

VkDescriptorSet Sequence::allocate_set(VkDescriptorSetLayout layout, uint32_t bindings) {
  if (pools_.empty() || sets_in_pool_ >= kSetsPerPool || bindings > 8) {
    VkDescriptorPoolSize size{VK_DESCRIPTOR_TYPE_STORAGE_BUFFER, std::max(kDescriptorsPerPool, bindings)};
    VkDescriptorPoolCreateInfo ci{VK_STRUCTURE_TYPE_DESCRIPTOR_POOL_CREATE_INFO};
    ci.maxSets = kSetsPerPool;
    ci.poolSizeCount = 1;
    ci.pPoolSizes = &size;
    VkDescriptorPool pool = VK_NULL_HANDLE;
    VK_CHECK(vkCreateDescriptorPool(device_.handle(), &ci, nullptr, &pool));
    pools_.push_back(pool);
    sets_in_pool_ = 0;
  }
  VkDescriptorSetAllocateInfo ai{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_ALLOCATE_INFO};
  ai.descriptorPool = pools_.back();
  ai.descriptorSetCount = 1;
  ai.pSetLayouts = &layout;
  VkDescriptorSet set = VK_NULL_HANDLE;
  VkResult r = vkAllocateDescriptorSets(device_.handle(), &ai, &set);
  if (r == VK_ERROR_OUT_OF_POOL_MEMORY || r == VK_ERROR_FRAGMENTED_POOL) {
    sets_in_pool_ = kSetsPerPool;  // force a new pool and retry once
    return allocate_set(layout, bindings);
  }
  VK_CHECK(r);
  ++sets_in_pool_;
  return set;
}

void Sequence::dispatch(const ComputePipeline& p, std::initializer_list<const Buffer*> buffers, const void* push,
                        uint32_t push_bytes, uint32_t gx, uint32_t gy, uint32_t gz) {
  dispatch(p, std::vector<const Buffer*>(buffers), push, push_bytes, gx, gy, gz);
}

void Sequence::dispatch(const ComputePipeline& p, const std::vector<const Buffer*>& buffers, const void* push,
                        uint32_t push_bytes, uint32_t gx, uint32_t gy, uint32_t gz) {
  if (buffers.size() != p.bindings)
    throw Error(p.name + ": " + std::to_string(buffers.size()) + " buffers bound, the shader has " +
                std::to_string(p.bindings));
  if (push_bytes != p.push_bytes) throw Error(p.name + ": push-constant size mismatch");
  if (gx == 0 || gy == 0 || gz == 0) return;  // empty tensors: nothing to do
  const auto& lim = device_.limits();
  if (gx > lim.maxComputeWorkGroupCount[0] || gy > lim.maxComputeWorkGroupCount[1] ||
      gz > lim.maxComputeWorkGroupCount[2])
    throw Error(p.name + ": dispatch of " + std::to_string(gx) + "x" + std::to_string(gy) + "x" +
                std::to_string(gz) + " workgroups exceeds the device limit");
  const bool host_timed = host_timing_ && labels_.size() < max_queries_ / 2;
  const std::string label = scope_.empty() ? p.name : scope_ + ": " + p.name;
  if (host_timed) end_segment("transfer", 0);  // whatever was recorded since the last dispatch
  uint64_t bound = 0;
  for (size_t i = 0; i < buffers.size(); ++i)
    if (buffers[i] && std::find(buffers.begin(), buffers.begin() + i, buffers[i]) == buffers.begin() + i)
      bound += buffers[i]->size();
  begin_if_needed();
  const bool timed = queries_ && labels_.size() < max_queries_ / 2;
  if (timed) vkCmdWriteTimestamp(cmd_, VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT, queries_, 2 * labels_.size());
  VkDescriptorSet set = allocate_set(p.set_layout, p.bindings);
  std::vector<VkDescriptorBufferInfo> infos(buffers.size());
  std::vector<VkWriteDescriptorSet> writes(buffers.size());
  for (size_t i = 0; i < buffers.size(); ++i) {
    if (!buffers[i]) throw Error(p.name + ": null buffer at binding " + std::to_string(i));
    infos[i] = {buffers[i]->handle(), 0, VK_WHOLE_SIZE};
    writes[i] = {VK_STRUCTURE_TYPE_WRITE_DESCRIPTOR_SET};
    writes[i].dstSet = set;
    writes[i].dstBinding = static_cast<uint32_t>(i);
    writes[i].descriptorCount = 1;
    writes[i].descriptorType = VK_DESCRIPTOR_TYPE_STORAGE_BUFFER;
    writes[i].pBufferInfo = &infos[i];
  }
  vkUpdateDescriptorSets(device_.handle(), static_cast<uint32_t>(writes.size()), writes.data(), 0, nullptr);
  vkCmdBindPipeline(cmd_, VK_PIPELINE_BIND_POINT_COMPUTE, p.pipeline);
  vkCmdBindDescriptorSets(cmd_, VK_PIPELINE_BIND_POINT_COMPUTE, p.layout, 0, 1, &set, 0, nullptr);
  if (push_bytes) vkCmdPushConstants(cmd_, p.layout, VK_SHADER_STAGE_COMPUTE_BIT, 0, push_bytes, push);
  vkCmdDispatch(cmd_, gx, gy, gz);
  if (timed) {
    vkCmdWriteTimestamp(cmd_, VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT, queries_, 2 * labels_.size() + 1);
    labels_.push_back(label);
    bytes_.push_back(bound);
  }
  barrier();
  ++dispatches_;
  if (host_timed) end_segment(label, bound);
}

void Sequence::dispatch_linear(const ComputePipeline& p, std::initializer_list<const Buffer*> buffers,
                               const void* push, uint32_t push_bytes, int64_t invocations) {
  const int64_t groups = (invocations + p.local_size[0] - 1) / p.local_size[0];
  const int64_t max_x = device_.limits().maxComputeWorkGroupCount[0];
  const int64_t gy = (groups + max_x - 1) / max_x;
  const int64_t gx = gy > 1 ? (groups + gy - 1) / gy : groups;
  dispatch(p, buffers, push, push_bytes, static_cast<uint32_t>(gx), static_cast<uint32_t>(std::max<int64_t>(gy, 1)), 1);
}

void Sequence::barrier() {
  begin_if_needed();
  VkMemoryBarrier mb{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
  mb.srcAccessMask = VK_ACCESS_SHADER_WRITE_BIT | VK_ACCESS_TRANSFER_WRITE_BIT | VK_ACCESS_COLOR_ATTACHMENT_WRITE_BIT;
  mb.dstAccessMask = VK_ACCESS_SHADER_READ_BIT | VK_ACCESS_SHADER_WRITE_BIT | VK_ACCESS_TRANSFER_READ_BIT |
                     VK_ACCESS_TRANSFER_WRITE_BIT | VK_ACCESS_HOST_READ_BIT | VK_ACCESS_VERTEX_ATTRIBUTE_READ_BIT |
                     VK_ACCESS_INDEX_READ_BIT;
  vkCmdPipelineBarrier(cmd_, VK_PIPELINE_STAGE_ALL_COMMANDS_BIT, VK_PIPELINE_STAGE_ALL_COMMANDS_BIT, 0, 1, &mb, 0,
                       nullptr, 0, nullptr);
}

void Sequence::copy(const Buffer& src, const Buffer& dst, uint64_t bytes, uint64_t so, uint64_t doff) {
  if (so + bytes > src.size() || doff + bytes > dst.size()) throw Error("Sequence::copy out of range");
  begin_if_needed();
  VkBufferCopy c{so, doff, bytes};
  if (bytes) vkCmdCopyBuffer(cmd_, src.handle(), dst.handle(), 1, &c);
  barrier();
}

void Sequence::fill_zero(const Buffer& dst) {
  begin_if_needed();
  vkCmdFillBuffer(cmd_, dst.handle(), 0, VK_WHOLE_SIZE, 0);
  barrier();
}

void Sequence::submit() {
  if (host_timing_ && !ended_) end_segment("transfer", 0);
  if (host_timing_) {
    ended_ = true;
    host_ms_.assign(segments_.size(), 0.0);
    for (size_t i = 0; i < segments_.size(); ++i) {
      const auto t0 = std::chrono::steady_clock::now();
      device_.submit_and_wait(segments_[i]);
      host_ms_[i] = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    }
    return;
  }
  if (!recording_ && !ended_) return;  // nothing recorded
  if (!ended_) {
    VK_CHECK(vkEndCommandBuffer(cmd_));
    ended_ = true;
    recording_ = false;
  }
  device_.submit_and_wait(cmd_);
}

void Sequence::reset() {
  VK_CHECK(vkResetCommandBuffer(cmd_, 0));
  if (!segments_.empty())
    vkFreeCommandBuffers(device_.handle(), device_.command_pool(), uint32_t(segments_.size()), segments_.data());
  segments_.clear();
  host_ms_.clear();
  for (auto p : pools_) vkDestroyDescriptorPool(device_.handle(), p, nullptr);
  pools_.clear();
  sets_in_pool_ = 0;
  recording_ = false;
  ended_ = false;
  dispatches_ = 0;
  labels_.clear();
  bytes_.clear();
}

}  // namespace dpod::vk
