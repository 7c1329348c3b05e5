// DPOD's correspondence network on an imported encoder (an ImageNet CNN from ONNX, runtime/onnx_import.h):
// the encoder's feature maps at strides 2, 4, 8 and 16 (its "taps", found by stride or named) feed the same
// decoder and heads as dpod_network's (pipeline/architectures.h). The network's input stays an RGB image in
// [0, 1]; a fixed scale_shift layer applies the encoder's recorded input convention in front of it.
#pragma once
#include <array>
#include <map>
#include <string>
#include <vector>

#include "pipeline/architectures.h"
#include "runtime/network_file.h"

namespace dpod::net {

// N x C x H x W of every layer's output for an input of 1 x 3 x height x width, computed on the host
// (conv2d, batchnorm, relu, clip, scale_shift, maxpool, avgpool, upsample, concat, add, global_avgpool,
// flatten, fc, softmax). Throws naming the layer when a shape does not fit.
std::map<std::string, std::vector<int64_t>> layer_shapes(const Description& d, int height, int width);

// The feature maps at strides 2, 4, 8, 16. Found by stride: of the layers at a stride whose output is the
// only tensor alive at that point of the graph (every later layer reads earlier ones only through it), the
// last one with no more channels than the first such layer at that stride. That is the end of a stage:
// ResNet's last block, MobileNetV2's last bottleneck before the next stride (its expansion layers, wider, are
// not taken). Throws when a stride has no such layer, or (required = false) leaves its entry empty.
std::array<std::string, 4> find_taps(const Description& encoder, int height, int width, bool required = true);

struct EncoderNetConfig {
  DpodNetConfig net;                // objects, input size, head_width, classes; width_base = decoder width
  std::array<std::string, 4> taps;  // empty entries: found by stride
  // The encoder's layers up to and including this one are frozen ("" = none; "auto" = the stride-8 tap: the
  // layers before it run forward only, and keep the ImageNet features the paper freezes for real images).
  // The choice was made for speed (MobileNetV2, decoder width 32: 0.73 images/s frozen through the stride-4
  // tap, 0.78 through the stride-8 one, under the same load); the accuracy of other points is not measured.
  std::string freeze_through = "auto";
};

// The detector network: "image" -> scale_shift "enc_input" -> the encoder's layers the taps need (their ONNX
// names) -> decoder "dec_*" -> heads "mask", "u", "v" (with "u_hidden", "v_hidden" when head_width > 0).
// metadata: architecture "dpod", preset "encoder", the taps and the frozen layer list ("frozen").
Description dpod_network_on_encoder(const Description& encoder, const EncoderNetConfig& config,
                                    uint32_t seed = 1);

// The encoder's layers (after its input) that `outputs` need, in the encoder's order.
std::vector<std::string> layers_needed(const Description& encoder, const std::vector<std::string>& outputs);
// Appends the encoder's input convention as a scale_shift layer "<prefix>enc_input" reading `input` (RGB in
// [0, 1]; a BGR encoder's first convolution gets its input channels reordered) and then the `needed` layers,
// each named prefix + its name (the dpod network uses no prefix; the refiner one per branch).
void append_encoder(Builder& b, const Description& encoder, const std::vector<std::string>& needed,
                    const std::string& input, const std::string& prefix);
// Of `needed` (in order), the layers up to and including `through`: the ones to freeze. Throws when
// `through` is not among them or a batch norm is (the trainers would run it on batch statistics).
std::vector<std::string> frozen_through(const Description& encoder, const std::vector<std::string>& needed,
                                        const std::string& through);

// The layers of `network` that are frozen: metadata["frozen"] (names), empty when it records none.
std::vector<std::string> frozen_layers(const Description& network);

}  // namespace dpod::net
