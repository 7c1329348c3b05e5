#include "runtime/cpu_baseline.h"

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "runtime/layer_params.h"

namespace dpod::net {
namespace {
using RowMat = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

std::pair<int, int> param2(const nlohmann::json& p, const char* key, int fallback) {
  if (!p.contains(key)) return {fallback, fallback};
  const auto& v = p.at(key);
  if (v.is_array()) return {v.at(0).get<int>(), v.at(1).get<int>()};
  return {v.get<int>(), v.get<int>()};
}
}  // namespace

int64_t CpuTensor::numel() const {
  int64_t n = 1;
  for (auto d : dims) n *= d;
  return n;
}

void cpu_gemm(const float* a, const float* b, float* c, int m, int n, int k) {
  Eigen::Map<const RowMat> A(a, m, k), B(b, k, n);
  Eigen::Map<RowMat> C(c, m, n);
  C.noalias() = A * B;
}

void cpu_conv2d(const CpuTensor& x, const std::vector<float>& w, const std::vector<float>& b, int K, int k,
                int stride, int pad, CpuTensor& y, std::vector<float>& col) {
  const int N = static_cast<int>(x.dims[0]), C = static_cast<int>(x.dims[1]), H = static_cast<int>(x.dims[2]),
            W = static_cast<int>(x.dims[3]);
  const int OH = (H + 2 * pad - k) / stride + 1, OW = (W + 2 * pad - k) / stride + 1;
  y.dims = {N, K, OH, OW};
  y.data.resize(static_cast<size_t>(N) * K * OH * OW);
  const int rows = C * k * k, cols = OH * OW;
  const bool pointwise = k == 1 && stride == 1 && pad == 0;
  if (!pointwise) col.resize(static_cast<size_t>(rows) * cols);
  for (int n = 0; n < N; ++n) {
    const float* xn = x.data.data() + static_cast<size_t>(n) * C * H * W;
    const float* src = xn;
    if (!pointwise) {
      for (int c = 0; c < C; ++c)
        for (int ky = 0; ky < k; ++ky)
          for (int kx = 0; kx < k; ++kx) {
            float* dst = col.data() + (static_cast<size_t>(c * k + ky) * k + kx) * cols;
            for (int oy = 0; oy < OH; ++oy) {
              int iy = oy * stride - pad + ky;
              for (int ox = 0; ox < OW; ++ox) {
                int ix = ox * stride - pad + kx;
                dst[oy * OW + ox] = (iy >= 0 && iy < H && ix >= 0 && ix < W) ? xn[(c * H + iy) * W + ix] : 0.0f;
              }
            }
          }
      src = col.data();
    }
    float* yn = y.data.data() + static_cast<size_t>(n) * K * cols;
    cpu_gemm(w.data(), src, yn, K, cols, rows);
    if (!b.empty())
      for (int kk = 0; kk < K; ++kk)
        for (int i = 0; i < cols; ++i) yn[kk * cols + i] += b[kk];
  }
}

// Any convolution of Conv2dParams: im2col per group and Eigen's GEMM; depthwise layers as a direct loop (a
// GEMM of one output row per group would be all overhead).
void cpu_conv2d_general(const CpuTensor& x, const std::vector<float>& w, const std::vector<float>& b,
                        const vk::ops::Conv2dParams& p, CpuTensor& y, std::vector<float>& col) {
  const int64_t N = x.dims[0], C = x.dims[1], H = x.dims[2], W = x.dims[3], K = p.out_channels, G = p.groups;
  const int64_t OH = (H + p.pad_top + p.pad_bottom - (p.dilation_h * (p.kernel_h - 1) + 1)) / p.stride_h + 1;
  const int64_t OW = (W + p.pad_left + p.pad_right - (p.dilation_w * (p.kernel_w - 1) + 1)) / p.stride_w + 1;
  const int64_t Cg = C / G, Kg = K / G, khw = int64_t(p.kernel_h) * p.kernel_w, cols = OH * OW;
  y.dims = {N, K, OH, OW};
  y.data.assign(size_t(N * K * cols), 0.0f);
  auto tap = [&](const float* xc, int64_t oy, int64_t ox, int ky, int kx) {
    const int64_t iy = oy * p.stride_h - p.pad_top + ky * p.dilation_h, ix = ox * p.stride_w - p.pad_left + kx * p.dilation_w;
    return (iy >= 0 && iy < H && ix >= 0 && ix < W) ? xc[iy * W + ix] : 0.0f;
  };
  col.resize(size_t(Cg * khw * cols));
  for (int64_t n = 0; n < N; ++n)
    for (int64_t g = 0; g < G; ++g) {
      float* yg = y.data.data() + (n * K + g * Kg) * cols;
      if (Cg == 1 && Kg == 1) {  // depthwise
        const float* xc = x.data.data() + (n * C + g) * H * W;
        for (int64_t oy = 0; oy < OH; ++oy)
          for (int64_t ox = 0; ox < OW; ++ox) {
            float acc = 0;
            for (int ky = 0; ky < p.kernel_h; ++ky)
              for (int kx = 0; kx < p.kernel_w; ++kx) acc += w[(g * p.kernel_h + ky) * p.kernel_w + kx] * tap(xc, oy, ox, ky, kx);
            yg[oy * OW + ox] = acc;
          }
      } else {
        for (int64_t c = 0; c < Cg; ++c) {
          const float* xc = x.data.data() + (n * C + g * Cg + c) * H * W;
          for (int ky = 0; ky < p.kernel_h; ++ky)
            for (int kx = 0; kx < p.kernel_w; ++kx) {
              float* dst = col.data() + ((c * p.kernel_h + ky) * p.kernel_w + kx) * cols;
              for (int64_t oy = 0; oy < OH; ++oy)
                for (int64_t ox = 0; ox < OW; ++ox) dst[oy * OW + ox] = tap(xc, oy, ox, ky, kx);
            }
        }
        cpu_gemm(w.data() + g * Kg * Cg * khw, col.data(), yg, int(Kg), int(cols), int(Cg * khw));
      }
      for (int64_t k = 0; k < Kg; ++k)
        for (int64_t i = 0; i < cols; ++i) {
          float& v = yg[k * cols + i];
          if (!b.empty()) v += b[g * Kg + k];
          if (p.relu6) v = std::clamp(v, 0.0f, 6.0f);
          else if (p.relu) v = std::max(v, 0.0f);
        }
    }
}

CpuNetwork::CpuNetwork(const Description& d) : d_(d) {}

std::vector<CpuTensor> CpuNetwork::forward(const CpuTensor& input) {
  std::map<std::string, CpuTensor> v;
  for (const auto& l : d_.layers) {
    const auto& p = l.params;
    auto in = [&](size_t i) -> const CpuTensor& { return v.at(l.inputs.at(i)); };
    CpuTensor out;
    if (l.type == "input") {
      out = input;
    } else if (l.type == "conv2d" && (p.value("groups", 1) != 1 || p.contains("dilation") || (p.contains("pad") && p.at("pad").is_array()) ||
                                      (p.contains("stride") && p.at("stride").is_array()) ||
                                      (p.contains("kernel") && p.at("kernel").is_array()))) {
      const auto& bias = l.weights.count("bias") ? l.weights.at("bias") : std::vector<float>{};
      cpu_conv2d_general(in(0), l.weights.at("weight"), bias, conv2d_params(l), out, col_);
    } else if (l.type == "clip") {
      out = in(0);
      const auto [lo, hi] = clip_bounds(l);
      for (auto& x : out.data) x = std::min(std::max(x, lo), hi);
    } else if (l.type == "scale_shift") {
      out = in(0);
      const auto &sc = l.weights.at("scale"), &sh = l.weights.at("shift");
      const int64_t C = out.dims[1], HW = out.numel() / (out.dims[0] * C);
      for (int64_t i = 0; i < out.numel(); ++i) out.data[i] = out.data[i] * sc[(i / HW) % C] + sh[(i / HW) % C];
    } else if (l.type == "flatten") {
      out = in(0);
      out.dims = {out.dims[0], out.numel() / out.dims[0]};
    } else if (l.type == "softmax") {
      out = in(0);
      if (out.dims.size() != 2 || p.value("axis", 1) != 1) throw std::runtime_error("CPU baseline: softmax over N x C only");
      for (int64_t n = 0; n < out.dims[0]; ++n) {
        float* r = out.data.data() + n * out.dims[1];
        const float m = *std::max_element(r, r + out.dims[1]);
        double sum = 0;
        for (int64_t c = 0; c < out.dims[1]; ++c) sum += (r[c] = std::exp(r[c] - m));
        for (int64_t c = 0; c < out.dims[1]; ++c) r[c] = float(r[c] / sum);
      }
    } else if (l.type == "conv2d") {
      auto [k, k2] = param2(p, "kernel", 3);
      auto [s, s2] = param2(p, "stride", 1);
      int pad = p.contains("pad") && !p.at("pad").is_array() ? p.at("pad").get<int>() : 0;
      const auto& bias = l.weights.count("bias") ? l.weights.at("bias") : std::vector<float>{};
      cpu_conv2d(in(0), l.weights.at("weight"), bias, p.at("out").get<int>(), k, s, pad, out, col_);
      if (p.value("relu", false))
        for (auto& x : out.data) x = std::max(x, 0.0f);
    } else if (l.type == "batchnorm") {
      out = in(0);
      const auto &g = l.weights.at("scale"), &bb = l.weights.at("bias"), &mu = l.weights.at("mean"),
                 &var = l.weights.at("var");
      const float eps = p.value("eps", 1e-5f);
      const int64_t C = out.dims[1], HW = out.numel() / (out.dims[0] * C);
      for (int64_t i = 0; i < out.numel(); ++i) {
        int64_t c = (i / HW) % C;
        out.data[i] = (out.data[i] - mu[c]) / std::sqrt(var[c] + eps) * g[c] + bb[c];
      }
    } else if (l.type == "relu") {
      out = in(0);
      for (auto& x : out.data) x = std::max(x, 0.0f);
    } else if (l.type == "add") {
      out = in(0);
      const auto& b = in(1);
      for (int64_t i = 0; i < out.numel(); ++i) out.data[i] += b.data[i];
    } else if (l.type == "maxpool") {
      if ((p.contains("pad") && p.at("pad").is_array()) || p.value("ceil", false) ||
          (p.contains("kernel") && p.at("kernel").is_array()) || (p.contains("stride") && p.at("stride").is_array()))
        throw std::runtime_error("CPU baseline: max pooling with per-side padding, ceil mode or non-square windows");
      auto [k, k2] = param2(p, "kernel", 2);
      auto [s, s2] = param2(p, "stride", 2);
      int pad = p.contains("pad") && !p.at("pad").is_array() ? p.at("pad").get<int>() : 0;
      const auto& x = in(0);
      const int64_t NC = x.dims[0] * x.dims[1], H = x.dims[2], W = x.dims[3];
      const int64_t OH = (H + 2 * pad - k) / s + 1, OW = (W + 2 * pad - k) / s + 1;
      out.dims = {x.dims[0], x.dims[1], OH, OW};
      out.data.assign(NC * OH * OW, -INFINITY);
      for (int64_t nc = 0; nc < NC; ++nc)
        for (int64_t oy = 0; oy < OH; ++oy)
          for (int64_t ox = 0; ox < OW; ++ox) {
            float m = -INFINITY;
            for (int ky = 0; ky < k; ++ky)
              for (int kx = 0; kx < k; ++kx) {
                int64_t iy = oy * s - pad + ky, ix = ox * s - pad + kx;
                if (iy >= 0 && iy < H && ix >= 0 && ix < W) m = std::max(m, x.data[(nc * H + iy) * W + ix]);
              }
            out.data[(nc * OH + oy) * OW + ox] = m;
          }
    } else if (l.type == "global_avgpool") {
      const auto& x = in(0);
      const int64_t NC = x.dims[0] * x.dims[1], HW = x.numel() / NC;
      out.dims = {x.dims[0], x.dims[1], 1, 1};
      out.data.resize(NC);
      for (int64_t i = 0; i < NC; ++i) {
        double s = 0;
        for (int64_t j = 0; j < HW; ++j) s += x.data[i * HW + j];
        out.data[i] = static_cast<float>(s / HW);
      }
    } else if (l.type == "fc") {
      const auto& x = in(0);
      int fin = p.at("in").get<int>(), fout = p.at("out").get<int>();
      int64_t N = x.dims[0];
      out.dims = {N, fout};
      out.data.resize(N * fout);
      Eigen::Map<const RowMat> X(x.data.data(), N, fin), Wm(l.weights.at("weight").data(), fout, fin);
      Eigen::Map<RowMat> Y(out.data.data(), N, fout);
      Y.noalias() = X * Wm.transpose();
      if (l.weights.count("bias"))
        for (int64_t n = 0; n < N; ++n)
          for (int o = 0; o < fout; ++o) out.data[n * fout + o] += l.weights.at("bias")[o];
    } else if (l.type == "upsample") {
      // Bilinear x2, half_pixel, edge-clamped (as ops::ResizeBilinear).
      const auto& x = in(0);
      const int64_t NC = x.dims[0] * x.dims[1], H = x.dims[2], W = x.dims[3], OH = 2 * H, OW = 2 * W;
      out.dims = {x.dims[0], x.dims[1], OH, OW};
      out.data.resize(NC * OH * OW);
      for (int64_t nc = 0; nc < NC; ++nc)
        for (int64_t oy = 0; oy < OH; ++oy) {
          float fy = (oy + 0.5f) / 2 - 0.5f, y0f = std::floor(fy), ay = fy - y0f;
          int64_t y0 = std::clamp<int64_t>(static_cast<int64_t>(y0f), 0, H - 1), y1 = std::min(H - 1, std::max<int64_t>(0, static_cast<int64_t>(y0f) + 1));
          for (int64_t ox = 0; ox < OW; ++ox) {
            float fx = (ox + 0.5f) / 2 - 0.5f, x0f = std::floor(fx), ax = fx - x0f;
            int64_t x0 = std::clamp<int64_t>(static_cast<int64_t>(x0f), 0, W - 1), x1 = std::min(W - 1, std::max<int64_t>(0, static_cast<int64_t>(x0f) + 1));
            const float* r0 = x.data.data() + (nc * H + y0) * W;
            const float* r1 = x.data.data() + (nc * H + y1) * W;
            float top = r0[x0] + (r0[x1] - r0[x0]) * ax, bot = r1[x0] + (r1[x1] - r1[x0]) * ax;
            out.data[(nc * OH + oy) * OW + ox] = top + (bot - top) * ay;
          }
        }
    } else if (l.type == "concat") {
      const auto& a = in(0);
      int64_t N = a.dims[0], HW = a.numel() / (a.dims[0] * a.dims[1]), C = 0;
      for (size_t i = 0; i < l.inputs.size(); ++i) C += in(i).dims[1];
      out.dims = {N, C, a.dims[2], a.dims[3]};
      out.data.clear();
      out.data.reserve(N * C * HW);
      for (int64_t n = 0; n < N; ++n)
        for (size_t i = 0; i < l.inputs.size(); ++i) {
          const auto& t = in(i);
          const float* src = t.data.data() + n * t.dims[1] * HW;
          out.data.insert(out.data.end(), src, src + t.dims[1] * HW);
        }
    } else {
      throw std::runtime_error("CPU baseline: layer type '" + l.type + "' not supported");
    }
    v[l.name] = std::move(out);
  }
  std::vector<CpuTensor> outs;
  for (const auto& o : d_.outputs) outs.push_back(v.at(o));
  return outs;
}

}  // namespace dpod::net
