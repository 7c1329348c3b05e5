// Helpers for the gradient tests: central finite differences in double precision of a scalar function of a
// double vector, the error measure, and double-precision reference forwards of the layers that
// reference_ops.h does not cover in the generality the backward passes support.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <vector>

#include "support/reference_ops.h"

namespace grad {

using ref::Vec;

// d f / d x_i by central differences: (f(x + h e_i) - f(x - h e_i)) / 2h. In double the truncation error
// (h^2 f''' ~ 1e-12) and the rounding error (1e-16 |f| / h ~ 1e-10) are far below fp32 gradient errors.
inline Vec numeric(const std::function<double(const Vec&)>& f, Vec x, double h = 1e-5) {
  Vec g(x.size());
  for (size_t i = 0; i < x.size(); ++i) {
    const double x0 = x[i];
    x[i] = x0 + h;
    const double fp = f(x);
    x[i] = x0 - h;
    const double fm = f(x);
    x[i] = x0;
    g[i] = (fp - fm) / (2 * h);
  }
  return g;
}

// The gradient error: max_i |got_i - want_i| / max_i |want_i|, i.e. relative to the largest gradient entry
// (an entry-wise relative error is meaningless for entries that cancel to ~0).
inline double rel_error(const std::vector<float>& got, const Vec& want) {
  if (got.size() != want.size()) return INFINITY;
  double worst = 0, scale = 0;
  for (size_t i = 0; i < got.size(); ++i) {
    if (!std::isfinite(got[i])) return INFINITY;
    worst = std::max(worst, std::abs(got[i] - want[i]));
    scale = std::max(scale, std::abs(want[i]));
  }
  return scale > 0 ? worst / scale : worst;
}

// L(y) = sum_i r_i y_i: the scalar whose gradient w.r.t. y is the upstream gradient r.
inline double dot(const Vec& r, const Vec& y) {
  double s = 0;
  for (size_t i = 0; i < r.size(); ++i) s += r[i] * y[i];
  return s;
}

// Batch normalization with batch statistics (biased variance), N x C x HW.
inline Vec batchnorm_train(int N, int C, int HW, const Vec& x, const Vec& gamma, const Vec& beta, double eps,
                           Vec* mean_out = nullptr, Vec* var_out = nullptr) {
  Vec y(x.size());
  for (int c = 0; c < C; ++c) {
    double m = 0, v = 0;
    for (int n = 0; n < N; ++n)
      for (int p = 0; p < HW; ++p) m += x[(static_cast<size_t>(n) * C + c) * HW + p];
    m /= static_cast<double>(N) * HW;
    for (int n = 0; n < N; ++n)
      for (int p = 0; p < HW; ++p) {
        double d = x[(static_cast<size_t>(n) * C + c) * HW + p] - m;
        v += d * d;
      }
    v /= static_cast<double>(N) * HW;
    if (mean_out) (*mean_out)[c] = m;
    if (var_out) (*var_out)[c] = v;
    for (int n = 0; n < N; ++n)
      for (int p = 0; p < HW; ++p) {
        size_t i = (static_cast<size_t>(n) * C + c) * HW + p;
        y[i] = (x[i] - m) / std::sqrt(v + eps) * gamma[c] + beta[c];
      }
  }
  return y;
}

struct Pool {
  int kh, kw, sh, sw, pt, pl, dh, dw, OH, OW;
};
inline Vec maxpool(int NC, int H, int W, const Pool& p, const Vec& x) {
  Vec y(static_cast<size_t>(NC) * p.OH * p.OW);
  for (int nc = 0; nc < NC; ++nc)
    for (int oy = 0; oy < p.OH; ++oy)
      for (int ox = 0; ox < p.OW; ++ox) {
        double m = -INFINITY;
        for (int ky = 0; ky < p.kh; ++ky)
          for (int kx = 0; kx < p.kw; ++kx) {
            int iy = oy * p.sh - p.pt + ky * p.dh, ix = ox * p.sw - p.pl + kx * p.dw;
            if (iy >= 0 && iy < H && ix >= 0 && ix < W)
              m = std::max(m, x[(static_cast<size_t>(nc) * H + iy) * W + ix]);
          }
        y[(static_cast<size_t>(nc) * p.OH + oy) * p.OW + ox] = std::isfinite(m) ? m : 0.0;
      }
  return y;
}

// Per-pixel softmax cross-entropy over C of [N, C, P], weighted, with ignore; reduction 0 none (sum of the
// per-pixel losses, the scalar whose gradient record_backward gives), 1 sum, 2 mean.
inline double cross_entropy(int N, int C, int P, const Vec& z, const std::vector<int>& labels, const Vec& w,
                            int ignore, int reduction, Vec* per_pixel = nullptr) {
  double sl = 0, sw = 0;
  for (int n = 0; n < N; ++n)
    for (int p = 0; p < P; ++p) {
      int y = labels[static_cast<size_t>(n) * P + p];
      double m = -INFINITY, s = 0;
      for (int c = 0; c < C; ++c) m = std::max(m, z[(static_cast<size_t>(n) * C + c) * P + p]);
      for (int c = 0; c < C; ++c) s += std::exp(z[(static_cast<size_t>(n) * C + c) * P + p] - m);
      bool counted = y != ignore && y >= 0 && y < C;
      double wy = counted ? (w.empty() ? 1.0 : w[y]) : 0.0;
      double l = counted ? wy * (m + std::log(s) - z[(static_cast<size_t>(n) * C + y) * P + p]) : 0.0;
      if (per_pixel) (*per_pixel)[static_cast<size_t>(n) * P + p] = l;
      sl += l;
      sw += wy;
    }
  return reduction == 2 ? (sw > 0 ? sl / sw : 0.0) : sl;
}

}  // namespace grad
