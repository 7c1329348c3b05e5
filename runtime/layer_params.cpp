#include "runtime/layer_params.h"

#include <array>
#include <cmath>
#include <utility>

namespace dpod::net {
namespace {

std::pair<int, int> pair_param(const nlohmann::json& p, const char* key, int fallback) {
  if (!p.contains(key)) return {fallback, fallback};
  const auto& v = p.at(key);
  if (v.is_array()) return {v.at(0).get<int>(), v.at(1).get<int>()};
  return {v.get<int>(), v.get<int>()};
}

std::array<int, 4> pad_param(const nlohmann::json& p) {
  if (!p.contains("pad")) return {0, 0, 0, 0};
  const auto& v = p.at("pad");
  if (v.is_array()) return {v.at(0).get<int>(), v.at(1).get<int>(), v.at(2).get<int>(), v.at(3).get<int>()};
  int k = v.get<int>();
  return {k, k, k, k};
}

}  // namespace

vk::ops::Conv2dParams conv2d_params(const Layer& l) {
  const auto& p = l.params;
  vk::ops::Conv2dParams cp;
  cp.in_channels = p.at("in").get<int>();
  cp.out_channels = p.at("out").get<int>();
  std::tie(cp.kernel_h, cp.kernel_w) = pair_param(p, "kernel", 3);
  std::tie(cp.stride_h, cp.stride_w) = pair_param(p, "stride", 1);
  std::tie(cp.dilation_h, cp.dilation_w) = pair_param(p, "dilation", 1);
  auto pads = pad_param(p);
  cp.pad_top = pads[0], cp.pad_left = pads[1], cp.pad_bottom = pads[2], cp.pad_right = pads[3];
  cp.groups = p.value("groups", 1);
  cp.relu = p.value("relu", false);
  cp.relu6 = p.value("relu6", false);
  return cp;
}

vk::ops::MaxPoolParams maxpool_params(const Layer& l) {
  const auto& p = l.params;
  vk::ops::MaxPoolParams mp;
  std::tie(mp.kernel_h, mp.kernel_w) = pair_param(p, "kernel", 2);
  std::tie(mp.stride_h, mp.stride_w) = pair_param(p, "stride", 2);
  auto pads = pad_param(p);
  mp.pad_top = pads[0], mp.pad_left = pads[1], mp.pad_bottom = pads[2], mp.pad_right = pads[3];
  mp.ceil_mode = p.value("ceil", false);
  return mp;
}

std::pair<float, float> clip_bounds(const Layer& l) {
  auto bound = [&](const char* key, float open) {
    return l.params.contains(key) && !l.params.at(key).is_null() ? l.params.at(key).get<float>() : open;
  };
  return {bound("min", -INFINITY), bound("max", INFINITY)};
}

vk::ops::AvgPoolParams avgpool_params(const Layer& l) {
  vk::ops::AvgPoolParams ap;
  ap.pool = maxpool_params(l);
  ap.count_include_pad = l.params.value("count_include_pad", false);
  return ap;
}

}  // namespace dpod::net
