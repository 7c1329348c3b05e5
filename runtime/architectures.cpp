#include "runtime/architectures.h"

#include <cmath>
#include <random>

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

}  // namespace dpod::net
