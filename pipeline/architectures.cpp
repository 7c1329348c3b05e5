#include "pipeline/architectures.h"

#include <cmath>
#include <random>
#include <stdexcept>

namespace dpod::net {

std::vector<float> he_weights(int out_ch, int in_ch, int k, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> d(0.0f, std::sqrt(2.0f / static_cast<float>(in_ch * k * k)));
  std::vector<float> w(static_cast<size_t>(out_ch) * in_ch * k * k);
  for (auto& v : w) v = d(rng);
  return w;
}

std::string conv_bn(Builder& b, const std::string& x, int in_ch, int out_ch, int k, int stride, int pad, bool relu,
                    uint32_t& seed, const std::string& name) {
  auto c = b.conv(x, in_ch, out_ch, k, stride, pad, false, he_weights(out_ch, in_ch, k, seed++), {}, name);
  auto bn = b.batchnorm(c, std::vector<float>(out_ch, 1.0f), std::vector<float>(out_ch, 0.0f),
                        std::vector<float>(out_ch, 0.0f), std::vector<float>(out_ch, 1.0f), 1e-5f, name + "_bn");
  return relu ? b.relu(bn, name + "_relu") : bn;
}

std::string basic_block(Builder& b, const std::string& x, int in_ch, int out_ch, int stride, uint32_t& seed,
                        const std::string& prefix) {
  auto y = conv_bn(b, x, in_ch, out_ch, 3, stride, 1, true, seed, prefix + "_conv1");
  y = conv_bn(b, y, out_ch, out_ch, 3, 1, 1, false, seed, prefix + "_conv2");
  std::string shortcut = x;
  if (stride != 1 || in_ch != out_ch) shortcut = conv_bn(b, x, in_ch, out_ch, 1, stride, 0, false, seed, prefix + "_down");
  return b.relu(b.add(y, shortcut, prefix + "_add"), prefix + "_relu");
}

Description resnet18(int classes, int height, int width, uint32_t seed) {
  Builder b("resnet18");
  auto x = b.input("image", {-1, 3, height, width});
  x = conv_bn(b, x, 3, 64, 7, 2, 3, true, seed, "conv1");
  x = b.maxpool(x, 3, 2, 1, "pool1");
  const int widths[4] = {64, 128, 256, 512};
  int in = 64;
  for (int s = 0; s < 4; ++s) {
    for (int k = 0; k < 2; ++k) {
      int stride = (s > 0 && k == 0) ? 2 : 1;
      x = basic_block(b, x, in, widths[s], stride, seed, "layer" + std::to_string(s + 1) + "_" + std::to_string(k));
      in = widths[s];
    }
  }
  x = b.global_avgpool(x, "gap");
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> d(-0.04f, 0.04f);
  std::vector<float> w(static_cast<size_t>(classes) * 512), bias(classes, 0.0f);
  for (auto& v : w) v = d(rng);
  b.output(b.fc(x, 512, classes, w, bias, "fc"));
  return b.description();
}

DpodNetConfig DpodNetConfig::from_preset(const std::string& preset, int objects) {
  if (preset != "paper" && preset != "small")
    throw std::runtime_error("unknown network preset '" + preset + "' (paper or small)");
  DpodNetConfig c;
  c.preset = preset;
  c.objects = objects;
  return c;
}

namespace {
// A 1x1 classifier convolution with bias, small random weights (logits start near uniform).
std::string classifier(Builder& b, const std::string& x, int in_ch, int classes, uint32_t& seed,
                       const std::string& name) {
  std::vector<float> w = he_weights(classes, in_ch, 1, seed++);
  for (auto& v : w) v *= 0.1f;
  return b.conv(x, in_ch, classes, 1, 1, 0, true, w, std::vector<float>(classes, 0.0f), name);
}

}  // namespace

void dpod_decoder_heads(Builder& b, const std::array<std::string, 4>& taps, const std::array<int, 4>& ch,
                        const DpodNetConfig& c, int w0, uint32_t& seed) {
  const bool paper = c.preset == "paper";
  const std::string &s2 = taps[0], &s4 = taps[1], &s8 = taps[2], &s16 = taps[3];
  // One decoder: up x2 + concat skip + conv3x3-bn-relu, three times, to half resolution. The heads run at
  // half resolution: the 256-class logits at full resolution would be 4x the memory and time (they dominate
  // training), and a correspondence per 2x2 pixels is still thousands per object for PnP.
  auto decode = [&](const std::string& p) {
    auto d = b.upsample(s16, 2.0f, p + "_up8");
    d = b.concat({d, s8}, p + "_cat8");
    d = conv_bn(b, d, ch[3] + ch[2], 2 * w0, 3, 1, 1, true, seed, p + "_conv8");
    d = b.upsample(d, 2.0f, p + "_up4");
    d = b.concat({d, s4}, p + "_cat4");
    d = conv_bn(b, d, 2 * w0 + ch[1], w0, 3, 1, 1, true, seed, p + "_conv4");
    d = b.upsample(d, 2.0f, p + "_up2");
    d = b.concat({d, s2}, p + "_cat2");
    return conv_bn(b, d, w0 + ch[0], w0, 3, 1, 1, true, seed, p + "_conv2");
  };
  std::string fm, fu, fv;
  if (paper) {
    fm = decode("dec_mask");
    fu = decode("dec_u");
    fv = decode("dec_v");
  } else {
    fm = fu = fv = decode("dec");
  }
  // The U/V heads' own hidden layer (DpodNetConfig::head_width), named "<head>_hidden": the trainer runs a
  // head's chain of "<head>_*" layers on the selected object pixels.
  int uv_in = w0;
  if (c.head_width > 0) {
    auto hidden = [&](const std::string& x, const std::string& name) {
      return b.relu(b.conv(x, w0, c.head_width, 1, 1, 0, true, he_weights(c.head_width, w0, 1, seed++),
                           std::vector<float>(c.head_width, 0.0f), name),
                    name + "_relu");
    };
    fu = hidden(fu, "u_hidden");
    fv = hidden(fv, "v_hidden");
    uv_in = c.head_width;
  }
  b.output(classifier(b, fm, w0, c.objects + 1, seed, "mask"));
  b.output(classifier(b, fu, uv_in, c.classes_uv, seed, "u"));
  b.output(classifier(b, fv, uv_in, c.classes_uv, seed, "v"));
}

Description dpod_network(const DpodNetConfig& c, uint32_t seed) {
  if (c.height % 16 || c.width % 16 || c.height <= 0 || c.width <= 0)
    throw std::runtime_error("DPOD network input " + std::to_string(c.width) + "x" + std::to_string(c.height) +
                             " must be a positive multiple of 16");
  if (c.objects < 1 || c.objects > 254) throw std::runtime_error("DPOD network: 1 to 254 objects");
  const bool paper = c.preset == "paper";
  const int w0 = c.width_base > 0 ? c.width_base : (paper ? 64 : 16);
  Builder b("dpod-" + c.preset);
  b.description().metadata = {{"architecture", "dpod"}, {"preset", c.preset}, {"objects", c.objects},
                              {"height", c.height}, {"width", c.width}, {"width_base", w0}};
  if (c.head_width < 0 || c.head_width > 4096)
    throw std::runtime_error("DPOD network: head width " + std::to_string(c.head_width) + " not in 0..4096");
  if (c.head_width > 0) b.description().metadata["head_width"] = c.head_width;
  auto x = b.input("image", {-1, 3, c.height, c.width});
  auto s2 = conv_bn(b, x, 3, w0, 7, 2, 3, true, seed, "enc_conv1");  // 1/2
  auto s4 = b.maxpool(s2, 3, 2, 1, "enc_pool");                       // 1/4
  s4 = basic_block(b, s4, w0, w0, 1, seed, "enc_l1_0");
  s4 = basic_block(b, s4, w0, w0, 1, seed, "enc_l1_1");
  auto s8 = basic_block(b, s4, w0, 2 * w0, 2, seed, "enc_l2_0");  // 1/8
  s8 = basic_block(b, s8, 2 * w0, 2 * w0, 1, seed, "enc_l2_1");
  auto s16 = basic_block(b, s8, 2 * w0, 4 * w0, 2, seed, "enc_l3_0");  // 1/16
  s16 = basic_block(b, s16, 4 * w0, 4 * w0, 1, seed, "enc_l3_1");

  dpod_decoder_heads(b, {s2, s4, s8, s16}, {w0, w0, 2 * w0, 4 * w0}, c, w0, seed);
  return b.description();
}

}  // namespace dpod::net
