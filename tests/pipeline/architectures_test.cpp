// DPOD's correspondence network (pipeline/architectures.h): both presets give the three heads at half the
// input resolution, and fine-tuning copies the weights of every layer whose name and shape match.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "pipeline/architectures.h"
#include "runtime/network.h"
#include "support/reference_ops.h"
#include "support/test_device.h"

using namespace dpod;

TEST(Architectures, DpodPresetsGiveTheThreeHeads) {
  auto& dev = test_device();
  for (const auto& [preset, head_width] :
       {std::pair<std::string, int>{"small", 0}, {"paper", 0}, {"small", 24}}) {
    auto cfg = net::DpodNetConfig::from_preset(preset, 3);
    cfg.height = 32, cfg.width = 48, cfg.head_width = head_width;
    const net::Description d = net::dpod_network(cfg);
    const auto hidden = std::find_if(d.layers.begin(), d.layers.end(),
                                     [](const net::Layer& l) { return l.name == "u_hidden"; });
    EXPECT_EQ(hidden != d.layers.end(), head_width > 0) << preset << " head width " << head_width;
    net::Network n(dev, d);
    vk::Tensor x(dev, {2, 3, 32, 48});
    x.upload(ref::random_floats(x.numel(), 41));
    const auto& outs = n.forward(x);
    ASSERT_EQ(outs.size(), 3u);
    EXPECT_EQ(outs[0]->shape(), (vk::Shape{2, 4, 16, 24})) << preset;
    EXPECT_EQ(outs[1]->shape(), (vk::Shape{2, 256, 16, 24})) << preset;
    EXPECT_EQ(outs[2]->shape(), (vk::Shape{2, 256, 16, 24})) << preset;
    for (float v : outs[1]->download()) ASSERT_TRUE(std::isfinite(v));
  }
  EXPECT_THROW(net::DpodNetConfig::from_preset("huge", 3), std::runtime_error);
  auto bad = net::DpodNetConfig::from_preset("small", 3);
  bad.height = 30;
  EXPECT_THROW(net::dpod_network(bad), std::runtime_error);
  bad.height = 32;
  bad.head_width = -1;
  EXPECT_THROW(net::dpod_network(bad), std::runtime_error);
}

// Fine-tuning a detector for other objects: every layer but the mask head's last one comes from the source
// (at another input size too), that one keeps its own weights, and another preset shares nothing.
TEST(Architectures, CopyMatchingWeightsSkipsTheLayersThatDiffer) {
  auto small = [](int objects, int w, int h, uint32_t seed) {
    auto cfg = net::DpodNetConfig::from_preset("small", objects);
    cfg.width = w, cfg.height = h;
    return net::dpod_network(cfg, seed);
  };
  net::Description src = small(4, 160, 128, 1);
  for (auto& l : src.layers)  // fresh batch-norm layers are alike whatever the seed: make the source differ
    for (auto& [key, w] : l.weights)
      for (float& x : w) x += 0.5f;
  const net::Description before = small(8, 320, 240, 2);
  net::Description dst = before;
  const std::vector<std::string> kept = net::copy_matching_weights(dst, src);
  ASSERT_EQ(kept.size(), 1u);
  int copied = 0;
  for (size_t i = 0; i < dst.layers.size(); ++i) {
    const net::Layer& l = dst.layers[i];
    if (l.weights.empty()) continue;
    if (l.name == kept[0]) {
      EXPECT_EQ(l.weights, before.layers[i].weights) << l.name;  // untouched
      EXPECT_NE(l.weights.at("weight").size(), src.find(l.name)->weights.at("weight").size());
      continue;
    }
    EXPECT_EQ(l.weights, src.find(l.name)->weights) << l.name;
    EXPECT_NE(l.weights, before.layers[i].weights) << l.name;
    ++copied;
  }
  EXPECT_GT(copied, 10);

  net::Description paper = net::dpod_network(net::DpodNetConfig::from_preset("paper", 8), 3);
  const size_t with_weights = std::count_if(paper.layers.begin(), paper.layers.end(),
                                            [](const net::Layer& l) { return !l.weights.empty(); });
  EXPECT_EQ(net::copy_matching_weights(paper, src).size(), with_weights);
}
