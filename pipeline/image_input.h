// Preprocessing a photograph for a network with a recorded input convention (an imported ONNX encoder or
// classifier): centre crop to a fraction of each side, bilinear resize to the network's input (OpenCV
// INTER_LINEAR), then (pixel - mean) / std per channel in the convention's channel order.
#pragma once
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "runtime/onnx_import.h"

namespace dpod::render {

// `bgr`: an 8-bit 3-channel image as cv::imread returns it. `crop` in (0, 1]. Appends 3 x H x W floats
// (one NCHW sample) to `out`.
void network_input(const cv::Mat& bgr, const net::InputConvention& convention, int W, int H, double crop,
                   std::vector<float>& out);

// The indices of the k largest values, largest first (ties: lower index first).
std::vector<int> top_k(const float* values, int count, int k);

}  // namespace dpod::render
