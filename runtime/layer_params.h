// Reading layer parameters from a network Description into the layers' parameter structs, shared by the
// inference graph (network.cpp) and the trainer (trainer.cpp) so both read a file the same way.
#pragma once
#include "runtime/network_file.h"
#include "runtime/ops/conv2d.h"
#include "runtime/ops/pooling.h"

namespace dpod::net {

// "kernel", "stride", "dilation": an int or [h, w]; "pad": an int or [top, left, bottom, right]; "groups",
// "relu", "relu6" (conv2d), "ceil" (maxpool, avgpool), "count_include_pad" (avgpool).
vk::ops::Conv2dParams conv2d_params(const Layer& l);
vk::ops::MaxPoolParams maxpool_params(const Layer& l);
// avgpool: the max-pool fields (no dilation) and "count_include_pad".
vk::ops::AvgPoolParams avgpool_params(const Layer& l);
// clip: "min", "max" (absent or null: that side open, -inf / +inf).
std::pair<float, float> clip_bounds(const Layer& l);
inline bool is_relu6(const Layer& clip) { return clip_bounds(clip) == std::pair<float, float>{0.0f, 6.0f}; }

}  // namespace dpod::net
