// Shared helpers for the layer classes in runtime/ops: each layer is one shader plus one small class that
// creates (fetches from the device's cache) its pipeline and records its dispatch into a Sequence.
#pragma once
#include <cstdint>
#include <string>
#include <utility>

#include "runtime/sequence.h"
#include "runtime/tensor.h"

namespace dpod::vk::ops {

constexpr uint32_t kLocal1D = 64;  // 8 lavapipe subgroups of 8; a fine default on GPUs too

inline uint32_t groups_for(int64_t total, uint32_t local = kLocal1D) {
  return static_cast<uint32_t>((total + local - 1) / local);
}

// A workgroup of kLocal1D invocations shaped to a (pixels x channels) grid: x covers the pixels of small
// maps (a power of two up to kLocal1D), y the channels, so that no lanes idle on MobileNet's 20x15 maps.
inline std::pair<uint32_t, uint32_t> map_workgroup(int64_t pixels) {
  uint32_t lx = 1;
  while (lx < kLocal1D && lx < pixels) lx *= 2;
  return {lx, kLocal1D / lx};
}

// Invocations of a vec4 elementwise shader over `total` floats (shaders/vec4_elementwise.glsl).
inline int64_t vec4_invocations(int64_t total) { return (total + 3) / 4; }

inline int32_t to_i32(int64_t v, const char* what) {
  if (v > INT32_MAX || v < INT32_MIN) throw Error(std::string(what) + " exceeds 32-bit indexing");
  return static_cast<int32_t>(v);
}

// Throws an error naming the layer and the shapes when `ok` is false.
inline void check_shape(bool ok, const std::string& layer, const std::string& what) {
  if (!ok) throw Error(layer + ": " + what);
}

inline void check_output(const Tensor& out, const Shape& expected, const std::string& layer) {
  check_shape(out.shape().numel() == expected.numel(), layer,
              "output tensor is " + out.shape().str() + ", expected " + expected.str());
}

}  // namespace dpod::vk::ops
