#include "runtime/device.h"

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <sstream>

#include "runtime/buffer.h"
#include "runtime/pipeline.h"
#include "runtime/validation.h"

namespace dpod::vk {
namespace {

const char* type_name(VkPhysicalDeviceType t) {
  switch (t) {
    case VK_PHYSICAL_DEVICE_TYPE_DISCRETE_GPU:
      return "discrete GPU";
    case VK_PHYSICAL_DEVICE_TYPE_INTEGRATED_GPU:
      return "integrated GPU";
    case VK_PHYSICAL_DEVICE_TYPE_VIRTUAL_GPU:
      return "virtual GPU";
    case VK_PHYSICAL_DEVICE_TYPE_CPU:
      return "CPU";
    default:
      return "other";
  }
}

// Preference when no selector is given: real GPUs first, the CPU (lavapipe) last.
int type_rank(VkPhysicalDeviceType t) {
  switch (t) {
    case VK_PHYSICAL_DEVICE_TYPE_DISCRETE_GPU:
      return 0;
    case VK_PHYSICAL_DEVICE_TYPE_INTEGRATED_GPU:
      return 1;
    case VK_PHYSICAL_DEVICE_TYPE_VIRTUAL_GPU:
      return 2;
    case VK_PHYSICAL_DEVICE_TYPE_CPU:
      return 3;
    default:
      return 4;
  }
}

// The instance, with the validation layer and its messenger when DPOD_VALIDATION asks for them (destroyed
// first: declared last).
struct Instance {
  Owned<VkInstance> instance;
  Owned<VkDebugUtilsMessengerEXT> messenger;
};
Instance create_instance() {
  load_loader();
  uint32_t version = VK_API_VERSION_1_0;
  if (vkEnumerateInstanceVersion) vkEnumerateInstanceVersion(&version);
  if (version < VK_API_VERSION_1_1) throw Error("the Vulkan loader supports only Vulkan 1.0; dpod needs 1.1");
  VkApplicationInfo app{VK_STRUCTURE_TYPE_APPLICATION_INFO};
  app.pApplicationName = "dpod";
  app.pEngineName = "dpod";
  app.apiVersion = VK_API_VERSION_1_1;
  ValidationRequest validation;
  prepare_validation(validation);
  VkInstanceCreateInfo ci{VK_STRUCTURE_TYPE_INSTANCE_CREATE_INFO};
  ci.pNext = validation.chain();
  ci.pApplicationInfo = &app;
  ci.enabledLayerCount = static_cast<uint32_t>(validation.layers.size());
  ci.ppEnabledLayerNames = validation.layers.data();
  ci.enabledExtensionCount = static_cast<uint32_t>(validation.extensions.size());
  ci.ppEnabledExtensionNames = validation.extensions.data();
  VkInstance instance = VK_NULL_HANDLE;
  VkResult r = vkCreateInstance(&ci, nullptr, &instance);
  if (r == VK_ERROR_INCOMPATIBLE_DRIVER)
    throw Error(
        "no Vulkan driver found (VK_ERROR_INCOMPATIBLE_DRIVER): install mesa-vulkan-drivers for lavapipe");
  VK_CHECK(r);
  load_instance_functions(instance);
  Instance out;
  out.instance = Owned<VkInstance>(instance, [](VkInstance i) { vkDestroyInstance(i, nullptr); });
  out.messenger = Owned<VkDebugUtilsMessengerEXT>(
      create_messenger(instance), [instance](VkDebugUtilsMessengerEXT m) { destroy_messenger(instance, m); });
  return out;
}

std::vector<VkPhysicalDevice> physical_devices(VkInstance instance) {
  uint32_t n = 0;
  VK_CHECK(vkEnumeratePhysicalDevices(instance, &n, nullptr));
  std::vector<VkPhysicalDevice> devs(n);
  if (n) VK_CHECK(vkEnumeratePhysicalDevices(instance, &n, devs.data()));
  return devs;
}

int compute_queue_family(VkPhysicalDevice pd) {
  uint32_t n = 0;
  vkGetPhysicalDeviceQueueFamilyProperties(pd, &n, nullptr);
  std::vector<VkQueueFamilyProperties> fams(n);
  vkGetPhysicalDeviceQueueFamilyProperties(pd, &n, fams.data());
  // Prefer a family with both graphics and compute: the renderer and the network share one queue.
  for (uint32_t i = 0; i < n; ++i)
    if ((fams[i].queueFlags & VK_QUEUE_GRAPHICS_BIT) && (fams[i].queueFlags & VK_QUEUE_COMPUTE_BIT)) return i;
  for (uint32_t i = 0; i < n; ++i)
    if (fams[i].queueFlags & VK_QUEUE_COMPUTE_BIT) return i;
  return -1;
}

bool has_device_extension(VkPhysicalDevice pd, const char* name) {
  uint32_t n = 0;
  if (vkEnumerateDeviceExtensionProperties(pd, nullptr, &n, nullptr) != VK_SUCCESS) return false;
  std::vector<VkExtensionProperties> ext(n);
  if (n && vkEnumerateDeviceExtensionProperties(pd, nullptr, &n, ext.data()) != VK_SUCCESS) return false;
  for (const auto& e : ext)
    if (std::string(e.extensionName) == name) return true;
  return false;
}

DeviceInfo describe(VkPhysicalDevice pd, uint32_t index) {
  VkPhysicalDeviceSubgroupProperties sub{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_SUBGROUP_PROPERTIES};
  VkPhysicalDeviceSubgroupSizeControlPropertiesEXT size_control{
      VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_SUBGROUP_SIZE_CONTROL_PROPERTIES_EXT};
  VkPhysicalDeviceProperties2 p2{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_PROPERTIES_2};
  p2.pNext = &sub;
  VkPhysicalDeviceProperties props{};
  vkGetPhysicalDeviceProperties(pd, &props);
  // The range of subgroup sizes a compute shader may get: only where the driver can say (1.3 or the
  // extension); elsewhere it stays unknown (0) and the subgroup kernels are not used.
  const bool knows_sizes = props.apiVersion >= VK_API_VERSION_1_3 ||
                           has_device_extension(pd, VK_EXT_SUBGROUP_SIZE_CONTROL_EXTENSION_NAME);
  if (knows_sizes) sub.pNext = &size_control;
  if (props.apiVersion >= VK_API_VERSION_1_1 && vkGetPhysicalDeviceProperties2) {
    vkGetPhysicalDeviceProperties2(pd, &p2);
  }
  DeviceInfo d;
  d.index = index;
  d.name = props.deviceName;
  d.type = type_name(props.deviceType);
  d.api_version = props.apiVersion;
  std::ostringstream dv;
  dv << props.driverVersion;
  d.driver_version = dv.str();
  const auto& l = props.limits;
  d.max_workgroup_invocations = l.maxComputeWorkGroupInvocations;
  for (int i = 0; i < 3; ++i) d.max_workgroup_size[i] = l.maxComputeWorkGroupSize[i];
  d.max_shared_memory = l.maxComputeSharedMemorySize;
  d.max_storage_buffer_range = l.maxStorageBufferRange;
  d.max_uniform_buffer_range = l.maxUniformBufferRange;
  d.max_push_constants = l.maxPushConstantsSize;
  d.subgroup_size = sub.subgroupSize;
  if (knows_sizes)
    d.subgroup_min = size_control.minSubgroupSize, d.subgroup_max = size_control.maxSubgroupSize;
  d.subgroup_shuffle = (sub.supportedStages & VK_SHADER_STAGE_COMPUTE_BIT) &&
                       (sub.supportedOperations & VK_SUBGROUP_FEATURE_SHUFFLE_BIT);
  VkPhysicalDeviceMemoryProperties mem{};
  vkGetPhysicalDeviceMemoryProperties(pd, &mem);
  for (uint32_t i = 0; i < mem.memoryHeapCount; ++i)
    if (mem.memoryHeaps[i].flags & VK_MEMORY_HEAP_DEVICE_LOCAL_BIT)
      d.device_local_bytes += mem.memoryHeaps[i].size;
  d.usable = props.apiVersion >= VK_API_VERSION_1_1 && compute_queue_family(pd) >= 0;
  return d;
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

}  // namespace

std::string DeviceInfo::api_string() const {
  std::ostringstream s;
  s << VK_API_VERSION_MAJOR(api_version) << "." << VK_API_VERSION_MINOR(api_version) << "."
    << VK_API_VERSION_PATCH(api_version);
  return s.str();
}

bool DeviceInfo::fixed_subgroup_kernels() const {
  const uint32_t s = subgroup_size;
  const bool power_of_two = s >= 4 && s <= 64 && (s & (s - 1)) == 0;
  return subgroup_shuffle && power_of_two && subgroup_min == s && subgroup_max == s;
}

std::vector<DeviceInfo> list_devices() {
  const Instance vk = create_instance();
  std::vector<DeviceInfo> out;
  const auto devs = physical_devices(vk.instance.get());
  for (uint32_t i = 0; i < devs.size(); ++i) out.push_back(describe(devs[i], i));
  return out;
}

Device::Device(const std::string& selector_in) {
  std::string selector = selector_in;
  if (selector.empty()) {
    const char* env = std::getenv("DPOD_DEVICE");
    if (env) selector = env;
  }
  Instance vk = create_instance();
  instance_ = std::move(vk.instance);
  messenger_ = std::move(vk.messenger);
  {
    auto devs = physical_devices(instance_.get());
    if (devs.empty())
      throw Error("no Vulkan device found: install mesa-vulkan-drivers (lavapipe) or a GPU driver");
    std::vector<DeviceInfo> infos;
    for (uint32_t i = 0; i < devs.size(); ++i) infos.push_back(describe(devs[i], i));
    int chosen = -1;
    if (!selector.empty()) {
      bool numeric =
          std::all_of(selector.begin(), selector.end(), [](unsigned char c) { return std::isdigit(c); });
      if (numeric) {
        size_t idx = std::stoul(selector);
        if (idx >= devs.size())
          throw Error("--device " + selector + ": there are only " + std::to_string(devs.size()) +
                      " Vulkan devices (dpod devices lists them)");
        chosen = static_cast<int>(idx);
      } else {
        for (const auto& d : infos)
          if (lower(d.name).find(lower(selector)) != std::string::npos) {
            chosen = static_cast<int>(d.index);
            break;
          }
        if (chosen < 0)
          throw Error("--device " + selector + ": no Vulkan device has that name (dpod devices)");
      }
      if (!infos[chosen].usable)
        throw Error("Vulkan device '" + infos[chosen].name + "' lacks Vulkan 1.1 or a compute queue");
    } else {
      int best_rank = 99;
      for (const auto& d : infos) {
        if (!d.usable) continue;
        VkPhysicalDeviceProperties p{};
        vkGetPhysicalDeviceProperties(devs[d.index], &p);
        int r = type_rank(p.deviceType);
        if (r < best_rank) best_rank = r, chosen = static_cast<int>(d.index);
      }
      if (chosen < 0) throw Error("no Vulkan 1.1 device with a compute queue found");
    }
    physical_ = devs[chosen];
    info_ = infos[chosen];
    VkPhysicalDeviceProperties props{};
    vkGetPhysicalDeviceProperties(physical_, &props);
    limits_ = props.limits;
    vkGetPhysicalDeviceMemoryProperties(physical_, &memory_);
    queue_family_ = static_cast<uint32_t>(compute_queue_family(physical_));

    float priority = 1.0f;
    VkDeviceQueueCreateInfo qci{VK_STRUCTURE_TYPE_DEVICE_QUEUE_CREATE_INFO};
    qci.queueFamilyIndex = queue_family_;
    qci.queueCount = 1;
    qci.pQueuePriorities = &priority;
    VkPhysicalDeviceFeatures supported{};
    vkGetPhysicalDeviceFeatures(physical_, &supported);
    VkPhysicalDeviceFeatures features{};
    features.shaderInt64 = supported.shaderInt64;
    features.fragmentStoresAndAtomics = supported.fragmentStoresAndAtomics;
    VkDeviceCreateInfo dci{VK_STRUCTURE_TYPE_DEVICE_CREATE_INFO};
    dci.queueCreateInfoCount = 1;
    dci.pQueueCreateInfos = &qci;
    dci.pEnabledFeatures = &features;
    VkDevice device = VK_NULL_HANDLE;
    VK_CHECK(vkCreateDevice(physical_, &dci, nullptr, &device));
    device_ = Owned<VkDevice>(device, [](VkDevice d) { vkDestroyDevice(d, nullptr); });
    vkGetDeviceQueue(device, queue_family_, 0, &queue_);

    VkCommandPoolCreateInfo pci{VK_STRUCTURE_TYPE_COMMAND_POOL_CREATE_INFO};
    pci.flags = VK_COMMAND_POOL_CREATE_RESET_COMMAND_BUFFER_BIT;
    pci.queueFamilyIndex = queue_family_;
    VkCommandPool pool = VK_NULL_HANDLE;
    VK_CHECK(vkCreateCommandPool(device, &pci, nullptr, &pool));
    command_pool_ =
        Owned<VkCommandPool>(pool, [device](VkCommandPool p) { vkDestroyCommandPool(device, p, nullptr); });
    VkFenceCreateInfo fci{VK_STRUCTURE_TYPE_FENCE_CREATE_INFO};
    VkFence fence = VK_NULL_HANDLE;
    VK_CHECK(vkCreateFence(device, &fci, nullptr, &fence));
    fence_ = Owned<VkFence>(fence, [device](VkFence f) { vkDestroyFence(device, f, nullptr); });
    VkPipelineCacheCreateInfo cci{VK_STRUCTURE_TYPE_PIPELINE_CACHE_CREATE_INFO};
    VkPipelineCache cache = VK_NULL_HANDLE;
    VK_CHECK(vkCreatePipelineCache(device, &cci, nullptr, &cache));
    pipeline_cache_ = Owned<VkPipelineCache>(
        cache, [device](VkPipelineCache c) { vkDestroyPipelineCache(device, c, nullptr); });
  }
}

// The members free themselves (in reverse order of declaration) once the device is idle. After a real fence
// timeout nothing is freed: the device may still be using it (hung()).
Device::~Device() {
  if (hung_) {  // the pipelines and the staging buffer keep their handles themselves (vk_handle.h)
    pipeline_cache_.leak(), fence_.leak(), command_pool_.leak(), device_.leak();
    messenger_.leak(), instance_.leak();
    return;
  }
  if (device_.get()) vkDeviceWaitIdle(device_.get());
}

uint32_t Device::memory_type(uint32_t bits, VkMemoryPropertyFlags required,
                             VkMemoryPropertyFlags preferred) const {
  int fallback = -1;
  for (uint32_t i = 0; i < memory_.memoryTypeCount; ++i) {
    if (!(bits & (1u << i))) continue;
    VkMemoryPropertyFlags f = memory_.memoryTypes[i].propertyFlags;
    if ((f & required) != required) continue;
    if ((f & preferred) == preferred) return i;
    if (fallback < 0) fallback = static_cast<int>(i);
  }
  if (fallback < 0) throw Error("no Vulkan memory type with the required properties");
  return static_cast<uint32_t>(fallback);
}

VkMemoryPropertyFlags Device::memory_flags(uint32_t type) const {
  return memory_.memoryTypes[type].propertyFlags;
}

uint64_t Device::heap_bytes(uint32_t type) const {
  return memory_.memoryHeaps[memory_.memoryTypes[type].heapIndex].size;
}

const ComputePipeline& Device::pipeline(const std::string& shader, uint32_t bindings, uint32_t push_bytes,
                                        const std::vector<uint32_t>& spec) {
  std::string key = shader + "/" + std::to_string(bindings) + "/" + std::to_string(push_bytes);
  for (uint32_t v : spec) key += "/" + std::to_string(v);
  auto it = pipelines_.find(key);
  if (it != pipelines_.end()) return *it->second;
  auto p =
      std::make_unique<ComputePipeline>(*this, pipeline_cache_.get(), shader, bindings, push_bytes, spec);
  auto& ref = *p;
  pipelines_.emplace(key, std::move(p));
  return ref;
}

namespace {

// The wait limit in seconds: 600, or DPOD_FENCE_TIMEOUT_S (a positive number; tests use a short one).
double fence_timeout_s() {
  static const double limit = [] {
    const char* e = std::getenv("DPOD_FENCE_TIMEOUT_S");
    char* end = nullptr;
    const double v = e ? std::strtod(e, &end) : 0.0;
    return e && *e && !*end && v > 0 && v < 1e7 ? v : 600.0;
  }();
  return limit;
}

}  // namespace

// A finite wait, so that a hung GPU gives an error instead of hanging the program forever. It waits in
// slices of a tenth of the limit and counts only the slices that returned about on time: a slice that took
// far longer than asked means the process was stopped or the machine suspended (a training run paused with
// SIGSTOP for 18 minutes used to end with a timeout, and then a crash as its buffers were freed under
// lavapipe's feet).
VkResult Device::wait_counting_only_running_time(VkDevice device, VkFence fence, bool& hung) {
  using clock = std::chrono::steady_clock;
  const double limit = fence_timeout_s(), slice = std::clamp(limit / 10, 1e-3, 10.0);
  double waited = 0;
  for (;;) {
    const auto t0 = clock::now();
    const VkResult r = vkWaitForFences(device, 1, &fence, VK_TRUE, uint64_t(slice * 1e9));
    if (r != VK_TIMEOUT) return r;
    const double took = std::chrono::duration<double>(clock::now() - t0).count();
    if (took < 1.5 * slice + 0.05) waited += took;
    if (waited >= limit) {
      hung = true;
      char seconds[32];
      std::snprintf(seconds, sizeof seconds, "%g", limit);
      throw Error(std::string("the Vulkan device did not finish a submission within ") + seconds +
                  " s (a hung device, or work far too large for it)");
    }
  }
}

void Device::submit_and_wait(VkCommandBuffer cmd) {
  std::lock_guard<std::mutex> lock(submit_mutex_);
  VkSubmitInfo si{VK_STRUCTURE_TYPE_SUBMIT_INFO};
  si.commandBufferCount = 1;
  si.pCommandBuffers = &cmd;
  VkFence fence = fence_.get();
  VK_CHECK(vkResetFences(device_.get(), 1, &fence));
  VK_CHECK(vkQueueSubmit(queue_, 1, &si, fence));
  VK_CHECK(wait_counting_only_running_time(device_.get(), fence, hung_));
  // Test hook: DPOD_FAULT_DEVICE_LOST_AFTER=N makes every submission after the N-th report a lost device
  // (the work itself completed), to test that a run ends with one line and keeps its checkpoint.
  static const long lost_after = [] {
    const char* e = std::getenv("DPOD_FAULT_DEVICE_LOST_AFTER");
    return e ? std::atol(e) : -1L;
  }();
  if (lost_after >= 0 && ++submissions_ > lost_after)
    throw Error(VK_ERROR_DEVICE_LOST, "vkWaitForFences (injected: DPOD_FAULT_DEVICE_LOST_AFTER)", __FILE__,
                __LINE__);
}

void Device::run_now(const std::function<void(VkCommandBuffer)>& record) {
  VkCommandBufferAllocateInfo ai{VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO};
  ai.commandPool = command_pool_.get();
  ai.level = VK_COMMAND_BUFFER_LEVEL_PRIMARY;
  ai.commandBufferCount = 1;
  VkCommandBuffer raw = VK_NULL_HANDLE;
  VK_CHECK(vkAllocateCommandBuffers(device_.get(), &ai, &raw));
  // Freed on the way out, also when recording or the submission throws (not after a real timeout: hung()).
  const Owned<VkCommandBuffer> cmd(raw, [this](VkCommandBuffer c) {
    if (!hung_) vkFreeCommandBuffers(device_.get(), command_pool_.get(), 1, &c);
  });
  VkCommandBufferBeginInfo bi{VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
  bi.flags = VK_COMMAND_BUFFER_USAGE_ONE_TIME_SUBMIT_BIT;
  VK_CHECK(vkBeginCommandBuffer(raw, &bi));
  record(raw);
  VK_CHECK(vkEndCommandBuffer(raw));
  submit_and_wait(raw);
}

Buffer& Device::staging(uint64_t bytes) {
  if (!staging_ || staging_->size() < bytes) {
    uint64_t size = std::max<uint64_t>(bytes, 1 << 20);
    staging_.reset();
    staging_ = std::make_unique<Buffer>(*this, size, BufferKind::Staging);
  }
  return *staging_;
}

}  // namespace dpod::vk
