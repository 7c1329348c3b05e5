// One Vulkan device shared by all runtime tests (creating an instance per test is slow on lavapipe).
#pragma once
#include "runtime/device.h"

inline dpod::vk::Device& test_device() {
  static dpod::vk::Device device;
  return device;
}
