// Network architectures built in code as Descriptions: ResNet-18 (the benchmark reference and the backbone
// the DPOD networks are derived from). Weights are He-initialised from a seed unless loaded from a file.
#pragma once
#include <array>
#include <cstdint>
#include <string>

#include "runtime/network_file.h"

namespace dpod::net {

// Standard ResNet-18 (torchvision layout): conv 7x7/2, max pool, 4 stages of 2 basic blocks (64, 128, 256,
// 512 channels), global average pooling, fully connected to `classes`. Input N x 3 x H x W.
Description resnet18(int classes = 1000, int height = 224, int width = 224, uint32_t seed = 1);

// DPOD's correspondence network: a ResNet-like encoder (conv 7x7/2, max pool, three stages of basic blocks
// to 1/16 resolution), decoders of bilinear upsampling x2 + 3x3 convolution with skip connections back to
// half resolution, and three per-pixel heads there: ID mask (objects + background), U (256), V (256).
struct DpodNetConfig {
  std::string preset = "small";  // "paper": ResNet-18 widths 64/128/256, one decoder per head;
                                 // "small": quarter width 16/32/64, one decoder shared by the heads
  int objects = 8;               // mask classes = objects + 1
  int height = 240, width = 320; // input size (multiples of 16)
  int width_base = 0;            // 0: the preset's; otherwise the first stage's channels
  int classes_uv = 256;
  // 0: the U and V classifiers read the decoder's features directly. N > 0: each first goes through its own
  // 1x1 convolution to N channels (bias, ReLU; no batch norm, so that training can run it on the selected
  // object pixels only): the small preset's decoder has 16 channels, and 256 logits linear in 16 features
  // can hardly form a single sharp peak.
  int head_width = 0;
  static DpodNetConfig from_preset(const std::string& preset, int objects);
};
// Outputs, in order: "mask" (N x objects+1 x H/2 x W/2 logits), "u" and "v" (N x 256 x H/2 x W/2 logits).
Description dpod_network(const DpodNetConfig& config, uint32_t seed = 1);

// Appends dpod_network's decoders (one, or one per head for the paper preset) and heads over feature maps
// at strides 2, 4, 8 and 16 with `channels` channels; `w0` is the decoders' width (the first at 2 * w0).
void dpod_decoder_heads(Builder& b, const std::array<std::string, 4>& taps, const std::array<int, 4>& channels,
                        const DpodNetConfig& config, int w0, uint32_t& seed);

// Appends one ResNet basic block (conv3x3-bn-relu-conv3x3-bn + shortcut, relu) and returns its output.
std::string basic_block(Builder& b, const std::string& x, int in_ch, int out_ch, int stride, uint32_t& seed,
                        const std::string& prefix);

// He-normal convolution weights (out x in x k x k) and identity-like batch-norm statistics.
std::vector<float> he_weights(int out_ch, int in_ch, int k, uint32_t seed);
std::string conv_bn(Builder& b, const std::string& x, int in_ch, int out_ch, int k, int stride, int pad, bool relu,
                    uint32_t& seed, const std::string& name);

}  // namespace dpod::net
