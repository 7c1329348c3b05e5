// Training the U/V heads on object pixels only. The 256-class heads' logits, their losses and gradients at
// every head pixel were 40% of a 160x128 training step, though only object pixels count in those losses.
// So the trainer selects at most M counted pixels (shaders/select_pixels.comp), gathers the heads' input
// features there into a 1 x C x 1 x M tensor (gather_pixels.comp), runs the 1x1 classifiers and losses on
// it, and scatters the feature gradient back (scatter_pixels.comp).
#pragma once
#include "runtime/ops/op_common.h"

namespace dpod::vk::ops {

// idx, out_u, out_v: M int32 each (Tensors of M elements). labels_u, labels_v: int32 labels of equal size;
// a pixel is selected when its u label counts (not `ignore`, in [0, classes)). With T counted pixels,
// min(T, M) are selected (M - 1 or M when T > M, spread evenly over the ranks), in raster order.
void record_select_pixels(Sequence& seq, const Tensor& labels_u, const Tensor& labels_v, int classes,
                          int32_t ignore, Tensor& idx, Tensor& out_u, Tensor& out_v);
// out (1 x C x 1 x M) = x (N x C x H x W) at the selected pixels; 0 for unused slots (index -1).
void record_gather_pixels(Sequence& seq, const Tensor& x, const Tensor& idx, Tensor& out);
// dx (N x C x H x W) (+)= the gathered gradient g at the selected pixels; with accumulate = false the other
// pixels of dx are zeroed first.
void record_scatter_pixels(Sequence& seq, const Tensor& g, const Tensor& idx, Tensor& dx, bool accumulate);

}  // namespace dpod::vk::ops
