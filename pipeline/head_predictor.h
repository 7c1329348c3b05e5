// The DPOD network with the argmax of its three heads: the ID mask and the (u, v) class maps per head pixel.
//
// The U and V heads are 256-class classifiers per pixel, but only the pixels the mask head calls an object
// are decoded. When each of them is a per-pixel chain (1x1 convolutions, batch norm and ReLU; the
// classifier and the layers "<head>_*" in front of it, as DpodNetConfig::head_width builds them), the
// predictor runs the network without those chains, takes the argmax of the mask, gathers the chains' input
// features at the object pixels and runs the chains on those pixels only: the same arithmetic per pixel,
// a fraction of the work (the demo's scenes have about 14% object pixels). Background pixels then hold u =
// v = 0. `sparse = false` (or a network whose heads are not per-pixel chains) runs the heads on every pixel.
#pragma once
#include <memory>
#include <opencv2/core.hpp>
#include <vector>

#include "runtime/device.h"
#include "runtime/network_file.h"
#include "runtime/tensor.h"

namespace dpod::render {

// Per-pixel maps at the heads' resolution, all CV_32S: class id (0 = background), u and v classes.
struct HeadMaps {
  cv::Mat cls, u, v;
};

class HeadPredictor {
 public:
  HeadPredictor(vk::Device& device, const net::Description& network, bool sparse = true);
  ~HeadPredictor();
  std::vector<HeadMaps> predict(const vk::Tensor& images);  // N x 3 x H x W, RGB in [0, 1]
  int stride(int width, int height) const;                  // input pixels per head pixel
  // Whether the U and V heads run on the mask's object pixels only (asked for and possible).
  bool sparse() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace dpod::render
