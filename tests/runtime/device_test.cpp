// The device, buffers, tensors and sequences: selection errors, VK_CHECK's message, bounds checks.
#include <gtest/gtest.h>

#include <cstdlib>
#include <string>

#include "runtime/ops/elementwise.h"
#include "runtime/sequence.h"
#include "runtime/vulkan_api.h"
#include "runtime/tensor.h"
#include "support/test_device.h"

using namespace dpod::vk;

TEST(Device, ListsAtLeastOneUsableDevice) {
  auto devs = list_devices();
  ASSERT_FALSE(devs.empty());
  bool usable = false;
  for (const auto& d : devs) usable = usable || d.usable;
  EXPECT_TRUE(usable);
  EXPECT_GE(test_device().info().api_version, static_cast<uint32_t>(VK_API_VERSION_1_1));
}

// lavapipe's subgroups have one fixed size (8 lanes at 256 bits, 16 at 512), so it runs the subgroup kernels
// that GPUs with fixed subgroups (NVIDIA's 32, AMD's 64) run too; were the size query to fail, CI would
// silently test only the plain kernels. A device that varies its subgroup size must not get them.
// The width dpod asks lavapipe for: 512 bits on an AVX-512 CPU unless the user chose one.
TEST(Device, LavapipeWidthDefaultsTo512BitsOnAvx512UnlessSet) {
  EXPECT_STREQ(lavapipe_width_default(nullptr, true), "512");
  EXPECT_STREQ(lavapipe_width_default("", true), "512");
  EXPECT_STREQ(lavapipe_width_default(nullptr, false), "");
  EXPECT_STREQ(lavapipe_width_default("256", true), "");
  EXPECT_STREQ(lavapipe_width_default("512", false), "");
}

TEST(Device, SubgroupKernelsNeedOneFixedSubgroupSize) {
  const DeviceInfo& info = test_device().info();
  if (info.name.find("llvmpipe") != std::string::npos) {
    EXPECT_TRUE(info.fixed_subgroup_kernels())
        << info.subgroup_size << " lanes, " << info.subgroup_min << "-" << info.subgroup_max;
    // 16 lanes at 512-bit vectors (dpod's default on an AVX-512 CPU, or ctest's 512bit: configuration), 8 at
    // 256 (ctest's 256bit:, or lavapipe's default elsewhere). The device is made, so the width is set.
    const char* width = std::getenv("LP_NATIVE_VECTOR_WIDTH");
    EXPECT_EQ(info.subgroup_size, width && std::string(width) == "512" ? 16u : 8u);
  }
  DeviceInfo d = info;
  d.subgroup_shuffle = true;
  for (uint32_t s : {4u, 8u, 16u, 32u, 64u}) {
    d.subgroup_size = d.subgroup_min = d.subgroup_max = s;
    EXPECT_TRUE(d.fixed_subgroup_kernels()) << s;
  }
  d.subgroup_size = 32, d.subgroup_min = 8,
  d.subgroup_max = 32;  // Intel: 8 to 32 lanes, chosen by the driver
  EXPECT_FALSE(d.fixed_subgroup_kernels());
  d.subgroup_min = d.subgroup_max = 0;  // the driver cannot say
  EXPECT_FALSE(d.fixed_subgroup_kernels());
  d.subgroup_size = d.subgroup_min = d.subgroup_max = 128;
  EXPECT_FALSE(d.fixed_subgroup_kernels());
  d.subgroup_size = d.subgroup_min = d.subgroup_max = 12;
  EXPECT_FALSE(d.fixed_subgroup_kernels());
}

TEST(Device, BadSelectorsGiveClearErrors) {
  try {
    Device d("999");
    FAIL() << "device index 999 was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("only"), std::string::npos) << e.what();
  }
  try {
    Device d("no-such-gpu-name");
    FAIL() << "an unknown device name was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no-such-gpu-name"), std::string::npos) << e.what();
  }
}

TEST(Device, VkCheckNamesResultCallAndLocation) {
  try {
    VK_CHECK(VK_ERROR_OUT_OF_DEVICE_MEMORY);
    FAIL();
  } catch (const Error& e) {
    std::string m = e.what();
    EXPECT_NE(m.find("VK_ERROR_OUT_OF_DEVICE_MEMORY"), std::string::npos) << m;
    EXPECT_NE(m.find("device_test.cpp"), std::string::npos) << m;
    EXPECT_EQ(e.result, VK_ERROR_OUT_OF_DEVICE_MEMORY);
  }
}

// Far past the device's memory: one line that names the sizes (no VkResult from deep inside, no crash, and
// no vkAllocateMemory past the heap, which Vulkan leaves undefined and the validation layer reports); the
// device still works afterwards.
TEST(Buffer, AllocationPastTheDeviceMemoryIsOneClearLine) {
  for (BufferKind kind : {BufferKind::Device, BufferKind::Staging}) {
    try {
      Buffer b(test_device(), 1ull << 46, kind);
      FAIL() << "a 64 TiB buffer was allocated";
    } catch (const Error& e) {
      const std::string m = e.what();
      EXPECT_NE(m.find("out of device memory: a buffer of 67108864 MiB"), std::string::npos) << m;
      EXPECT_EQ(m.find('\n'), std::string::npos) << m;
      EXPECT_EQ(e.result, VK_ERROR_OUT_OF_DEVICE_MEMORY);
    }
  }
  Tensor t(test_device(), Shape{3});
  t.upload({1.f, 2.f, 3.f});
  EXPECT_EQ(t.download(), (std::vector<float>{1.f, 2.f, 3.f}));
}

TEST(Tensor, RoundTripViewsAndBounds) {
  auto& dev = test_device();
  Tensor t(dev, {2, 3, 5, 7});
  std::vector<float> v(t.numel());
  for (size_t i = 0; i < v.size(); ++i) v[i] = static_cast<float>(i) * 0.5f - 3.0f;
  t.upload(v);
  EXPECT_EQ(t.download(), v);
  Tensor flat = t.view({2, 105});
  EXPECT_EQ(flat.download(), v);  // same storage
  EXPECT_THROW(t.view({2, 104}), Error);
  EXPECT_THROW(t.upload(std::vector<float>(10)), Error);
  EXPECT_THROW(t.buffer().write(v.data(), 4, t.buffer().size()), Error);
  EXPECT_THROW(Tensor(dev, {1 << 20, 1 << 20}), Error);  // larger than any storage buffer range
}

TEST(Sequence, RecordsOnceSubmitsMany) {
  auto& dev = test_device();
  Tensor a(dev, {1, 1, 1, 9}), b(dev, {1, 1, 1, 9});
  a.upload(std::vector<float>{-4, -3, -2, -1, 0, 1, 2, 3, 4});
  Sequence s(dev);
  ops::Add add(dev);
  add.record(s, a, a, b);  // b = 2a
  add.record(s, b, a, a);  // a = 3a
  EXPECT_EQ(s.dispatch_count(), 2u);
  s.submit();
  s.submit();  // the same commands again: a = 9 * original
  auto r = a.download();
  EXPECT_FLOAT_EQ(r[0], -36.0f);
  EXPECT_FLOAT_EQ(r[8], 36.0f);
  EXPECT_THROW(add.record(s, a, a, b), Error);  // recording after submit needs reset()
  s.reset();
  add.record(s, a, a, b);
  s.submit();
  EXPECT_FLOAT_EQ(b.download()[8], 72.0f);
}

TEST(Sequence, LinearDispatchesFoldPastTheWorkgroupLimit) {
  auto& dev = test_device();
  // More 64-wide workgroups than maxComputeWorkGroupCount[0] allows along x (65535 on lavapipe).
  const int64_t n = static_cast<int64_t>(dev.limits().maxComputeWorkGroupCount[0]) * 64 + 1000;
  if (n * 4 > static_cast<int64_t>(dev.info().max_storage_buffer_range)) GTEST_SKIP() << "buffer range too small";
  Tensor a(dev, {n}), b(dev, {n});
  std::vector<float> v(n, -1.0f);
  v.back() = 7.0f;
  v[n / 2] = 3.0f;
  a.upload(v);
  Sequence s(dev);
  ops::Relu(dev).record(s, a, b);
  s.submit();
  auto r = b.download();
  EXPECT_EQ(r.back(), 7.0f);
  EXPECT_EQ(r[n / 2], 3.0f);
  EXPECT_EQ(r[0], 0.0f);
}
