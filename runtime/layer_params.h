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

}  // namespace dpod::net
