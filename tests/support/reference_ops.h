// Double-precision CPU reference implementations of the forward layers, written from the ONNX operator
// definitions independently of the shaders, for the layer tests.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

namespace ref {

using Vec = std::vector<double>;

inline std::vector<float> random_floats(size_t n, uint32_t seed, float lo = -1.0f, float hi = 1.0f) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> d(lo, hi);
  std::vector<float> v(n);
  for (auto& x : v) x = d(rng);
  return v;
}

inline Vec to_double(const std::vector<float>& v) { return Vec(v.begin(), v.end()); }

struct ConvSpec {
  int N, C, H, W, K, kh, kw, sh = 1, sw = 1, pt = 0, pl = 0, pb = 0, pr = 0, dh = 1, dw = 1, groups = 1;
  int OH() const { return (H + pt + pb - (dh * (kh - 1) + 1)) / sh + 1; }
  int OW() const { return (W + pl + pr - (dw * (kw - 1) + 1)) / sw + 1; }
};

inline Vec conv2d(const ConvSpec& s, const Vec& x, const Vec& w, const Vec& b, bool relu) {
  const int OH = s.OH(), OW = s.OW(), Cg = s.C / s.groups, Kg = s.K / s.groups;
  Vec y(static_cast<size_t>(s.N) * s.K * OH * OW);
  for (int n = 0; n < s.N; ++n)
    for (int k = 0; k < s.K; ++k) {
      const int g = k / Kg;
      for (int oy = 0; oy < OH; ++oy)
        for (int ox = 0; ox < OW; ++ox) {
          double acc = b.empty() ? 0.0 : b[k];
          for (int c = 0; c < Cg; ++c)
            for (int ky = 0; ky < s.kh; ++ky)
              for (int kx = 0; kx < s.kw; ++kx) {
                int iy = oy * s.sh - s.pt + ky * s.dh, ix = ox * s.sw - s.pl + kx * s.dw;
                if (iy < 0 || iy >= s.H || ix < 0 || ix >= s.W) continue;
                acc += x[((static_cast<size_t>(n) * s.C + g * Cg + c) * s.H + iy) * s.W + ix] *
                       w[((static_cast<size_t>(k) * Cg + c) * s.kh + ky) * s.kw + kx];
              }
          y[((static_cast<size_t>(n) * s.K + k) * OH + oy) * OW + ox] = relu ? std::max(acc, 0.0) : acc;
        }
    }
  return y;
}

inline Vec maxpool(int N, int C, int H, int W, int k, int s, int pad, int OH, int OW, const Vec& x) {
  Vec y(static_cast<size_t>(N) * C * OH * OW);
  for (int nc = 0; nc < N * C; ++nc)
    for (int oy = 0; oy < OH; ++oy)
      for (int ox = 0; ox < OW; ++ox) {
        double m = -INFINITY;
        for (int ky = 0; ky < k; ++ky)
          for (int kx = 0; kx < k; ++kx) {
            int iy = oy * s - pad + ky, ix = ox * s - pad + kx;
            if (iy >= 0 && iy < H && ix >= 0 && ix < W) m = std::max(m, x[(static_cast<size_t>(nc) * H + iy) * W + ix]);
          }
        y[(static_cast<size_t>(nc) * OH + oy) * OW + ox] = m;
      }
  return y;
}

// ONNX Resize linear, half_pixel, edge-clamped.
inline Vec resize_bilinear(int NC, int H, int W, int OH, int OW, double sh, double sw, const Vec& x) {
  Vec y(static_cast<size_t>(NC) * OH * OW);
  auto coord = [](int o, double scale, int n, int& i0, int& i1, double& f) {
    double c = (o + 0.5) / scale - 0.5;
    double fl = std::floor(c);
    f = c - fl;
    i0 = std::clamp(static_cast<int>(fl), 0, n - 1);
    i1 = std::clamp(static_cast<int>(fl) + 1, 0, n - 1);
  };
  for (int nc = 0; nc < NC; ++nc)
    for (int oy = 0; oy < OH; ++oy)
      for (int ox = 0; ox < OW; ++ox) {
        int y0, y1, x0, x1;
        double fy, fx;
        coord(oy, sh, H, y0, y1, fy);
        coord(ox, sw, W, x0, x1, fx);
        auto at = [&](int yy, int xx) { return x[(static_cast<size_t>(nc) * H + yy) * W + xx]; };
        double top = at(y0, x0) * (1 - fx) + at(y0, x1) * fx, bot = at(y1, x0) * (1 - fx) + at(y1, x1) * fx;
        y[(static_cast<size_t>(nc) * OH + oy) * OW + ox] = top * (1 - fy) + bot * fy;
      }
  return y;
}

inline Vec gemm(int M, int N, int K, const Vec& a, bool ta, const Vec& b, bool tb, const Vec* c, int cm, int cn,
                double alpha, double beta) {
  Vec y(static_cast<size_t>(M) * N);
  for (int m = 0; m < M; ++m)
    for (int n = 0; n < N; ++n) {
      double acc = 0;
      for (int k = 0; k < K; ++k) acc += (ta ? a[k * M + m] : a[m * K + k]) * (tb ? b[n * K + k] : b[k * N + n]);
      double r = alpha * acc;
      if (c) r += beta * (*c)[(cm == 1 ? 0 : m) * cn + (cn == 1 ? 0 : n)];
      y[static_cast<size_t>(m) * N + n] = r;
    }
  return y;
}

inline Vec softmax_channels(int N, int C, int HW, const Vec& x) {
  Vec y(x.size());
  for (int n = 0; n < N; ++n)
    for (int p = 0; p < HW; ++p) {
      double m = -INFINITY, s = 0;
      for (int c = 0; c < C; ++c) m = std::max(m, x[(static_cast<size_t>(n) * C + c) * HW + p]);
      for (int c = 0; c < C; ++c) s += std::exp(x[(static_cast<size_t>(n) * C + c) * HW + p] - m);
      for (int c = 0; c < C; ++c) {
        size_t i = (static_cast<size_t>(n) * C + c) * HW + p;
        y[i] = std::exp(x[i] - m) / s;
      }
    }
  return y;
}

// Largest |got - want| / (atol + rtol * |want|): <= 1 means within the bound.
inline double bound_ratio(const std::vector<float>& got, const Vec& want, double rtol, double atol) {
  if (got.size() != want.size()) return INFINITY;
  double worst = 0;
  for (size_t i = 0; i < got.size(); ++i) {
    double e = std::abs(got[i] - want[i]) / (atol + rtol * std::abs(want[i]));
    if (!std::isfinite(got[i])) e = INFINITY;
    worst = std::max(worst, e);
  }
  return worst;
}

}  // namespace ref
