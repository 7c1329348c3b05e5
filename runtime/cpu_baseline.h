// The CPU baseline for `dpod bench`: the same network Description run on the CPU with Eigen (convolution as
// im2col + Eigen's multithreaded GEMM), so that every device timing is quoted against the CPU doing the same
// arithmetic in the same run. Also a plain CPU reference for tests of whole networks.
#pragma once
#include <map>
#include <string>
#include <vector>

#include "runtime/network_file.h"

namespace dpod::net {

struct CpuTensor {
  std::vector<int64_t> dims;  // NCHW, or N x F
  std::vector<float> data;
  int64_t numel() const;
};

class CpuNetwork {
 public:
  explicit CpuNetwork(const Description& d);
  // Runs every layer; returns the outputs in the description's order.
  std::vector<CpuTensor> forward(const CpuTensor& input);

 private:
  const Description& d_;
  std::vector<float> col_;  // im2col scratch, reused between calls
};

// Single layers with Eigen, for the per-layer benchmark rows.
void cpu_conv2d(const CpuTensor& x, const std::vector<float>& w, const std::vector<float>& b, int out_ch, int k,
                int stride, int pad, CpuTensor& y, std::vector<float>& col);
void cpu_gemm(const float* a, const float* b, float* c, int m, int n, int k);  // C = A B, row-major

}  // namespace dpod::net
