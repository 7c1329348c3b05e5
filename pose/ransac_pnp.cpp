// RANSAC-PnP. Where the time goes at 2000 correspondences and 150 hypotheses: scoring (150 x 2000 point
// projections) dominates, so it runs on structure-of-arrays floats in one branch-free loop that the
// compiler vectorises, with no division (the inlier test is multiplied through by depth). The minimal
// solver and the refinement are our own because cv::solveP3P / cv::solvePnPRefineLM spend more time
// converting cv::Mat arguments than solving (`dpod bench pnp` prints the component timings).
#include "pose/ransac_pnp.h"

// GCC 12's own avx512fintrin.h trips -Wmaybe-uninitialized once Eigen's AVX-512 reductions are inlined
// here (GCC bug 105593, fixed in GCC 12.3): the warning concerns the compiler's header, not this code.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace dpod::pose {
namespace {

// Real roots of x^3 + a x^2 + b x + c (the trigonometric / Cardano forms of Numerical Recipes).
int solve_cubic_monic(double a, double b, double c, double* r) {
  const double Q = (a * a - 3 * b) / 9, R = (2 * a * a * a - 9 * a * b + 27 * c) / 54;
  const double Q3 = Q * Q * Q;
  if (R * R < Q3) {
    const double th = std::acos(std::clamp(R / std::sqrt(Q3), -1.0, 1.0));
    const double s = -2 * std::sqrt(Q);
    r[0] = s * std::cos(th / 3) - a / 3;
    r[1] = s * std::cos((th + 2 * M_PI) / 3) - a / 3;
    r[2] = s * std::cos((th - 2 * M_PI) / 3) - a / 3;
    return 3;
  }
  const double A = -std::copysign(std::cbrt(std::abs(R) + std::sqrt(R * R - Q3)), R);
  const double B = A == 0 ? 0 : Q / A;
  r[0] = A + B - a / 3;
  return 1;
}

// Real roots of c2 x^2 + c1 x + c0 with c2 possibly zero.
int solve_quadratic(double c2, double c1, double c0, double* r) {
  if (c2 == 0) {
    if (c1 == 0) return 0;
    r[0] = -c0 / c1;
    return 1;
  }
  const double disc = c1 * c1 - 4 * c2 * c0;
  if (disc < 0) return 0;
  // The numerically stable pair: no cancellation between -c1 and sqrt(disc).
  const double q = -0.5 * (c1 + std::copysign(std::sqrt(disc), c1));
  if (q == 0) {
    r[0] = 0;
    return 1;
  }
  r[0] = q / c2;
  r[1] = c0 / q;
  return 2;
}

double eval_poly(const std::array<double, 5>& c, double x) {
  return (((c[4] * x + c[3]) * x + c[2]) * x + c[1]) * x + c[0];
}

// The sampler: splitmix64, fast and with a reproducible sequence for a given seed.
struct Rng {
  uint64_t s;
  uint64_t next() {
    uint64_t z = (s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  uint32_t below(uint32_t n) { return uint32_t(((next() >> 32) * uint64_t(n)) >> 32); }
};

struct Intrinsics {
  double fx, sk, cx, fy, cy;
  explicit Intrinsics(const Eigen::Matrix3d& K)
      : fx(K(0, 0)), sk(K(0, 1)), cx(K(0, 2)), fy(K(1, 1)), cy(K(1, 2)) {}
  Eigen::Vector3d bearing(const Eigen::Vector2f& px) const {
    const double yn = (px.y() - cy) / fy;
    const double xn = (px.x() - cx - sk * yn) / fx;
    return Eigen::Vector3d(xn, yn, 1.0).normalized();
  }
  // Squared pixel error of model point p under pose (R, t); +inf behind the camera.
  double error2(const PoseHypothesis& h, const Eigen::Vector3f& p, const Eigen::Vector2f& px) const {
    const Eigen::Vector3d pc = h.R * p.cast<double>() + h.t;
    if (pc.z() <= 0) return std::numeric_limits<double>::infinity();
    const double x = pc.x() / pc.z(), y = pc.y() / pc.z();
    const double du = fx * x + sk * y + cx - px.x(), dv = fy * y + cy - px.y();
    return du * du + dv * dv;
  }
};

// Scoring data in structure-of-arrays form; pixels relative to the principal point.
struct Soa {
  std::vector<float> x, y, z, pu, pv;
  void fill(const Correspondences& c, const Intrinsics& in) {
    const size_t n = c.size();
    for (auto* v : {&x, &y, &z, &pu, &pv}) v->resize(n);
    for (size_t i = 0; i < n; ++i) {
      x[i] = c.points[i].x();
      y[i] = c.points[i].y();
      z[i] = c.points[i].z();
      pu[i] = float(c.pixels[i].x() - in.cx);
      pv[i] = float(c.pixels[i].y() - in.cy);
    }
  }
};

// Inliers of (R, t): |proj - px| <= thr, written as |fx*xc + sk*yc - pu*zc|^2 + |fy*yc - pv*zc|^2 <=
// thr^2 * zc^2 with zc > 0, which needs no division and vectorises (8 points per AVX2 instruction).
int count_inliers(const Soa& d, const Intrinsics& in, const PoseHypothesis& h, float thr2) {
  const float r00 = float(h.R(0, 0)), r01 = float(h.R(0, 1)), r02 = float(h.R(0, 2));
  const float r10 = float(h.R(1, 0)), r11 = float(h.R(1, 1)), r12 = float(h.R(1, 2));
  const float r20 = float(h.R(2, 0)), r21 = float(h.R(2, 1)), r22 = float(h.R(2, 2));
  const float t0 = float(h.t.x()), t1 = float(h.t.y()), t2 = float(h.t.z());
  const float fx = float(in.fx), sk = float(in.sk), fy = float(in.fy);
  const float* __restrict X = d.x.data();
  const float* __restrict Y = d.y.data();
  const float* __restrict Z = d.z.data();
  const float* __restrict PU = d.pu.data();
  const float* __restrict PV = d.pv.data();
  const int n = int(d.x.size());
  int count = 0;
  for (int i = 0; i < n; ++i) {
    const float xc = r00 * X[i] + r01 * Y[i] + r02 * Z[i] + t0;
    const float yc = r10 * X[i] + r11 * Y[i] + r12 * Z[i] + t1;
    const float zc = r20 * X[i] + r21 * Y[i] + r22 * Z[i] + t2;
    const float ex = fx * xc + sk * yc - PU[i] * zc;
    const float ey = fy * yc - PV[i] * zc;
    count += int((ex * ex + ey * ey <= thr2 * zc * zc) & (zc > 0.f));
  }
  return count;
}

int inlier_mask(const Correspondences& c, const Intrinsics& in, const PoseHypothesis& h, double thr2,
                std::vector<uint8_t>& mask) {
  mask.assign(c.size(), 0);
  int n = 0;
  for (size_t i = 0; i < c.size(); ++i) {
    mask[i] = in.error2(h, c.points[i], c.pixels[i]) <= thr2;
    n += mask[i];
  }
  return n;
}

// Points on (or within 1e-3 of their extent from) a line leave the rotation about that line free: any
// "pose" would be arbitrary. Checked on the final inliers.
bool nearly_collinear(const Correspondences& c, const std::vector<uint8_t>& mask) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  int n = 0;
  for (size_t i = 0; i < c.size(); ++i)
    if (mask[i]) mean += c.points[i].cast<double>(), ++n;
  if (n < 3) return true;
  mean /= n;
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (size_t i = 0; i < c.size(); ++i) {
    if (!mask[i]) continue;
    const Eigen::Vector3d d = c.points[i].cast<double>() - mean;
    cov += d * d.transpose();
  }
  const Eigen::Vector3d ev =
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(cov, Eigen::EigenvaluesOnly).eigenvalues();  // ascending
  return ev(1) <= 1e-6 * ev(2);
}

}  // namespace

int solve_quartic_real(const std::array<double, 5>& c, std::array<double, 4>& roots) {
  double scale = 0;
  for (double v : c) scale = std::max(scale, std::abs(v));
  if (scale == 0) return 0;
  double r[4];
  int n = 0;
  if (std::abs(c[4]) < 1e-12 * scale) {  // degree drops: a cubic or less
    if (std::abs(c[3]) < 1e-12 * scale) {
      n = solve_quadratic(c[2], c[1], c[0], r);
    } else {
      n = solve_cubic_monic(c[2] / c[3], c[1] / c[3], c[0] / c[3], r);
    }
  } else {
    // Ferrari: depress (x = y - a/4) to y^4 + p y^2 + q y + r0, factor with the resolvent cubic's largest
    // root m into two quadratics y^2 -+ sqrt(2m) y + (p/2 + m +- q / (2 sqrt(2m))).
    const double a = c[3] / c[4], b = c[2] / c[4], cc = c[1] / c[4], d = c[0] / c[4];
    const double a2 = a * a;
    const double p = b - 3 * a2 / 8;
    const double q = cc - a * b / 2 + a2 * a / 8;
    const double r0 = d - a * cc / 4 + a2 * b / 16 - 3 * a2 * a2 / 256;
    double m3[3];
    const int k = solve_cubic_monic(p, p * p / 4 - r0, -q * q / 8, m3);
    double m = *std::max_element(m3, m3 + k);
    for (int it = 0; it < 2; ++it) {  // polish m: the factorisation is only as good as m
      const double f = ((m + p) * m + (p * p / 4 - r0)) * m - q * q / 8;
      const double df = (3 * m + 2 * p) * m + (p * p / 4 - r0);
      if (df != 0) m -= f / df;
    }
    double y[4];
    int ny = 0;
    if (m > 1e-14 * (1 + std::abs(p) + std::sqrt(std::abs(r0)))) {
      const double s2m = std::sqrt(2 * m);
      for (double sgn : {1.0, -1.0}) {
        ny += solve_quadratic(1.0, -sgn * s2m, p / 2 + m + sgn * q / (2 * s2m), y + ny);
      }
    } else {  // q ~ 0: biquadratic in y^2
      double z[2];
      const int nz = solve_quadratic(1.0, p, r0, z);
      for (int i = 0; i < nz; ++i)
        if (z[i] >= 0) y[ny++] = std::sqrt(z[i]), y[ny++] = -std::sqrt(z[i]);
    }
    for (int i = 0; i < ny; ++i) r[n++] = y[i] - a / 4;
  }
  // Newton polish on the original polynomial; keeps a step only when it reduces |f|.
  for (int i = 0; i < n; ++i) {
    double x = r[i];
    for (int it = 0; it < 2; ++it) {
      const double f = eval_poly(c, x);
      const double df = ((4 * c[4] * x + 3 * c[3]) * x + 2 * c[2]) * x + c[1];
      if (df == 0) break;
      const double xn = x - f / df;
      if (std::abs(eval_poly(c, xn)) < std::abs(f)) x = xn;
    }
    roots[i] = x;
  }
  return n;
}

int solve_p3p(const std::array<Eigen::Vector3d, 3>& bearings, const std::array<Eigen::Vector3d, 3>& points,
              std::array<PoseHypothesis, 4>& out) {
  const Eigen::Vector3d &j1 = bearings[0], &j2 = bearings[1], &j3 = bearings[2];
  const Eigen::Vector3d &p1 = points[0], &p2 = points[1], &p3 = points[2];
  // Grunert: distances s_i along the rays, u = s2/s1, v = s3/s1, with a, b, c the triangle sides opposite
  // p1, p2, p3 and alpha, beta, gamma the ray angles opposite them.
  const double a2 = (p2 - p3).squaredNorm(), b2 = (p1 - p3).squaredNorm(), c2 = (p1 - p2).squaredNorm();
  const Eigen::Vector3d e12 = p2 - p1, e13 = p3 - p1;
  if (e12.cross(e13).squaredNorm() <= 1e-10 * b2 * c2 || b2 == 0) return 0;  // sin(angle at p1) < 1e-5
  const double ca = j2.dot(j3), cb = j1.dot(j3), cg = j1.dot(j2);
  const double A = (a2 - c2) / b2, C = c2 / b2;
  // Eliminating u^2 between the b/c and a/b distance equations gives u = N(v) / D(v); substituting into
  // u^2 - 2 cos(gamma) u + 1 - C (1 + v^2 - 2 v cos(beta)) = 0 and multiplying by D^2 gives the quartic
  // N^2 - 2 cos(gamma) N D + Q D^2 = 0, whose coefficients are expanded here by polynomial products.
  const double n2 = 1 - A, n1 = 2 * A * cb, n0 = -(1 + A);
  const double d1 = 2 * ca, d0 = -2 * cg;
  const double q2 = -C, q1 = 2 * C * cb, q0 = 1 - C;
  std::array<double, 5> poly;
  poly[4] = n2 * n2 + q2 * d1 * d1;
  poly[3] = 2 * n2 * n1 - 2 * cg * n2 * d1 + 2 * q2 * d1 * d0 + q1 * d1 * d1;
  poly[2] =
      n1 * n1 + 2 * n2 * n0 - 2 * cg * (n2 * d0 + n1 * d1) + q2 * d0 * d0 + 2 * q1 * d1 * d0 + q0 * d1 * d1;
  poly[1] = 2 * n1 * n0 - 2 * cg * (n1 * d0 + n0 * d1) + q1 * d0 * d0 + 2 * q0 * d1 * d0;
  poly[0] = n0 * n0 - 2 * cg * n0 * d0 + q0 * d0 * d0;
  std::array<double, 4> vs;
  const int nv = solve_quartic_real(poly, vs);

  // Model-side frame of the triangle, shared by all solutions: R maps it onto the camera-side frame.
  Eigen::Matrix3d Fm;
  Fm.col(0) = e12.normalized();
  Fm.col(2) = e12.cross(e13).normalized();
  Fm.col(1) = Fm.col(2).cross(Fm.col(0));
  int n = 0;
  for (int i = 0; i < nv; ++i) {
    const double v = vs[i];
    if (!(v > 0)) continue;
    const double D = d1 * v + d0;
    if (std::abs(D) < 1e-12) continue;
    const double u = ((n2 * v + n1) * v + n0) / D;
    if (!(u > 0)) continue;
    const double den = 1 + v * v - 2 * v * cb;  // |j1 - v j3|^2 > 0
    if (!(den > 0)) continue;
    Eigen::Vector3d d(std::sqrt(b2 / den), 0, 0);  // distances s1, s2, s3 along the rays
    d.y() = u * d.x();
    d.z() = v * d.x();
    // A Gauss-Newton step on the three distance equations: where s1 ~ s3 the quartic's root is
    // ill-conditioned (0.5% of random samples came out 1e-3..4e-2 deg off); one step restores ~1e-9 deg.
    {
      const Eigen::Vector3d F(d.x() * d.x() + d.y() * d.y() - 2 * d.x() * d.y() * cg - c2,
                              d.x() * d.x() + d.z() * d.z() - 2 * d.x() * d.z() * cb - b2,
                              d.y() * d.y() + d.z() * d.z() - 2 * d.y() * d.z() * ca - a2);
      Eigen::Matrix3d Jd;
      Jd << 2 * (d.x() - d.y() * cg), 2 * (d.y() - d.x() * cg), 0, 2 * (d.x() - d.z() * cb), 0,
          2 * (d.z() - d.x() * cb), 0, 2 * (d.y() - d.z() * ca), 2 * (d.z() - d.y() * ca);
      const Eigen::Vector3d step = Jd.inverse() * F;  // closed-form 3x3 inverse: cheaper than a pivoted LU
      if (step.allFinite()) d -= step;
    }
    if (!(d.minCoeff() > 0)) continue;
    const Eigen::Vector3d P1 = d.x() * j1, P2 = d.y() * j2, P3 = d.z() * j3;
    const Eigen::Vector3d f12 = P2 - P1, f13 = P3 - P1;
    Eigen::Matrix3d Fc;
    Fc.col(0) = f12.normalized();
    Fc.col(2) = f12.cross(f13).normalized();
    Fc.col(1) = Fc.col(2).cross(Fc.col(0));
    out[n].R = Fc * Fm.transpose();
    out[n].t = (P1 + P2 + P3) / 3 - out[n].R * (p1 + p2 + p3) / 3;
    ++n;
  }
  return n;
}

double refine_pose_lm(const Correspondences& c, const std::vector<uint8_t>& mask, const Eigen::Matrix3d& K,
                      PoseHypothesis& pose, int iterations) {
  const Intrinsics in(K);
  // The selected correspondences as columns of doubles, so that residuals and Jacobian are whole-array
  // expressions and the normal equations 27 dot products: a per-point loop with 6x6 updates was ~5x
  // slower. Buffers are reused across calls (fresh pages are slow here).
  thread_local Eigen::ArrayXd X, Y, Z, U, V;
  thread_local Eigen::MatrixXd J;
  // One evaluation (camera-frame points, in-front flags, residuals) per pose; two of them, so that a
  // rejected candidate does not overwrite the current pose's, which the next Jacobian needs.
  struct Eval {
    Eigen::ArrayXd xc, yc, zc, ok;
    Eigen::VectorXd r;
  };
  thread_local Eval evals[2];
  int cur = 0;
  size_t n = 0;
  for (size_t i = 0; i < c.size(); ++i) n += mask.empty() || mask[i];
  if (n == 0) return 0;
  for (auto* a : {&X, &Y, &Z, &U, &V}) a->resize(Eigen::Index(n));
  for (size_t i = 0, k = 0; i < c.size(); ++i) {
    if (!mask.empty() && !mask[i]) continue;
    X[k] = c.points[i].x(), Y[k] = c.points[i].y(), Z[k] = c.points[i].z();
    U[k] = c.pixels[i].x(), V[k] = c.pixels[i].y();
    ++k;
  }
  const Eigen::Index m = Eigen::Index(n);
  // Residuals of `h` into e.r (u residuals then v residuals); points behind the camera count 1e6 px each.
  auto residuals = [&](const PoseHypothesis& h, Eval& e) {
    const Eigen::Matrix3d& R = h.R;
    auto &xc = e.xc, &yc = e.yc, &zc = e.zc, &ok = e.ok;
    auto& r = e.r;
    xc = R(0, 0) * X + R(0, 1) * Y + R(0, 2) * Z + h.t.x();
    yc = R(1, 0) * X + R(1, 1) * Y + R(1, 2) * Z + h.t.y();
    zc = R(2, 0) * X + R(2, 1) * Y + R(2, 2) * Z + h.t.z();
    ok = (zc > 0).cast<double>();
    r.resize(2 * m);
    r.head(m) = ((in.fx * xc + in.sk * yc) / zc + in.cx - U).matrix();
    r.tail(m) = (in.fy * yc / zc + in.cy - V).matrix();
    // select(), not arithmetic with ok: the division above made those entries inf or NaN.
    r.head(m).array() = (zc > 0).select(r.head(m).array(), 1e6);
    r.tail(m).array() = (zc > 0).select(r.tail(m).array(), 0.0);
    return r.squaredNorm();
  };
  double current = residuals(pose, evals[cur]);
  if (n < 3) return std::sqrt(current / n);  // under-determined: leave the pose alone

  using Mat6 = Eigen::Matrix<double, 6, 6>;
  using Vec6 = Eigen::Matrix<double, 6, 1>;
  Mat6 H;
  Vec6 g;
  bool stale = true;  // H, g belong to an older pose
  double lambda = 1e-4;
  // Every iteration costs one evaluation at a candidate, accepted or not, so `iterations` bounds the work.
  for (int it = 0; it < iterations; ++it) {
    if (stale) {
      // Normal equations for the left perturbation Pc' = exp([w]) Pc + dt, whose Jacobian is
      // dPc/dw = -[Pc]x, dPc/dt = I: for a row a = d(pixel)/dPc, d(pixel)/dw = Pc x a.
      const Eval& e = evals[cur];
      const auto &xc = e.xc, &yc = e.yc, &zc = e.zc;
      J.resize(2 * m, 6);
      const Eigen::ArrayXd iz = e.ok / zc.max(1e-12);
      const Eigen::ArrayXd au0 = in.fx * iz, au1 = in.sk * iz, au2 = -(in.fx * xc + in.sk * yc) * iz * iz;
      const Eigen::ArrayXd av1 = in.fy * iz, av2 = -in.fy * yc * iz * iz;
      J.col(0).head(m) = (yc * au2 - zc * au1).matrix();
      J.col(1).head(m) = (zc * au0 - xc * au2).matrix();
      J.col(2).head(m) = (xc * au1 - yc * au0).matrix();
      J.col(3).head(m) = au0.matrix();
      J.col(4).head(m) = au1.matrix();
      J.col(5).head(m) = au2.matrix();
      J.col(0).tail(m) = (yc * av2 - zc * av1).matrix();
      J.col(1).tail(m) = (-xc * av2).matrix();
      J.col(2).tail(m) = (xc * av1).matrix();
      J.col(3).tail(m).setZero();
      J.col(4).tail(m) = av1.matrix();
      J.col(5).tail(m) = av2.matrix();
      // 21 column dot products: for a 6-column J, Eigen's GEMM spends its time packing, not multiplying.
      for (int a = 0; a < 6; ++a) {
        for (int b = a; b < 6; ++b) H(a, b) = H(b, a) = J.col(a).dot(J.col(b));
        g(a) = J.col(a).dot(e.r);
      }
      stale = false;
    }
    Mat6 Hd = H;
    Hd.diagonal() *= (1 + lambda);
    const Vec6 delta = -Hd.ldlt().solve(g);
    // The decrease the linear model promises; when even that is negligible, we are done.
    const double predicted = -(2 * g.dot(delta) + delta.dot(H * delta));
    if (!(predicted > 1e-10 * current)) break;
    const double angle = delta.head<3>().norm();
    const Eigen::Matrix3d dR = angle > 0
                                   ? Eigen::AngleAxisd(angle, delta.head<3>() / angle).toRotationMatrix()
                                   : Eigen::Matrix3d::Identity();
    const PoseHypothesis cand{dR * pose.R, dR * pose.t + delta.tail<3>()};
    const double cc = residuals(cand, evals[cur ^ 1]);
    if (cc < current) {
      cur ^= 1;
      const double gain = current - cc;
      pose = cand;
      current = cc;
      stale = true;
      lambda = std::max(lambda * 0.1, 1e-12);
      if (gain < 1e-9 * current) break;  // converged
    } else {
      // At the minimum, rounding makes tiny steps fail forever: stop once the possible gain is negligible.
      if (predicted < 1e-6 * current) break;
      lambda *= 10;
    }
  }
  return std::sqrt(current / n);
}

std::optional<PnpResult> ransac_pnp(const Correspondences& c, const Eigen::Matrix3d& K,
                                    const RansacPnpOptions& opt) {
  const int N = int(c.size());
  if (c.points.size() != c.pixels.size())
    throw std::invalid_argument("ransac_pnp: pixels and points differ in length");
  if (N < 4 || opt.iterations <= 0) return std::nullopt;
  const Intrinsics in(K);
  const double thr2 = opt.threshold_px * opt.threshold_px;
  // Reused across calls: fresh pages cost more than the scoring itself on these machines.
  thread_local Soa soa;
  soa.fill(c, in);

  Rng rng{opt.seed};
  PoseHypothesis best{};
  int best_count = 0;
  int max_iter = opt.iterations;
  int it = 0;
  std::array<PoseHypothesis, 4> sols;
  for (; it < max_iter; ++it) {
    int s[4];
    for (int k = 0; k < 4; ++k) {
      bool dup;
      do {
        s[k] = int(rng.below(uint32_t(N)));
        dup = false;
        for (int j = 0; j < k; ++j) dup = dup || s[j] == s[k];
      } while (dup);
    }
    const std::array<Eigen::Vector3d, 3> rays = {in.bearing(c.pixels[s[0]]), in.bearing(c.pixels[s[1]]),
                                                 in.bearing(c.pixels[s[2]])};
    const std::array<Eigen::Vector3d, 3> pts = {c.points[s[0]].cast<double>(), c.points[s[1]].cast<double>(),
                                                c.points[s[2]].cast<double>()};
    const int ns = solve_p3p(rays, pts, sols);
    // The 4th point picks the one solution worth scoring: scoring all four would cost 4x.
    int pick = -1;
    double pick_err = std::numeric_limits<double>::infinity();
    for (int k = 0; k < ns; ++k) {
      const double e = in.error2(sols[k], c.points[s[3]], c.pixels[s[3]]);
      if (e < pick_err) pick_err = e, pick = k;
    }
    if (pick < 0) continue;
    const int count = count_inliers(soa, in, sols[pick], float(thr2));
    if (count > best_count) {
      best_count = count;
      best = sols[pick];
      const double w = double(count) / N;
      const double num = std::log(std::max(1 - opt.confidence, 1e-300));
      const double den = std::log(std::max(1 - w * w * w * w, 1e-300));
      if (opt.confidence < 1 && den < 0 && num / den < max_iter)
        max_iter = std::max(int(std::ceil(num / den)), 1);
    }
  }
  if (best_count < 4) return std::nullopt;

  PnpResult res;
  res.iterations = std::min(it, opt.iterations);
  int count = inlier_mask(c, in, best, thr2, res.inlier_mask);
  if (opt.refine_iterations > 0 && count >= 6) {
    const double f = std::max(opt.refine_threshold_factor, 1.0);
    std::vector<uint8_t> wide, mask;
    int previous_wide = -1;
    for (int round = 0; round < opt.refine_rounds; ++round) {
      const int n_wide = inlier_mask(c, in, best, thr2 * f * f, wide);
      if (n_wide < 6 || n_wide == previous_wide) break;  // nothing new to fit
      previous_wide = n_wide;
      PoseHypothesis refined = best;
      refine_pose_lm(c, wide, K, refined, opt.refine_iterations);
      // A refinement that loses many inliers went astray (a hypothesis fitting only a few points, which
      // the wider set then dominates): keep the RANSAC pose.
      const int n = inlier_mask(c, in, refined, thr2, mask);
      if (n < 0.9 * count) break;
      best = refined;
      count = n;
      res.inlier_mask.swap(mask);
    }
  }
  if (count < std::max(opt.min_inliers, 4) || count < opt.min_inlier_ratio * N) return std::nullopt;
  if (nearly_collinear(c, res.inlier_mask)) return std::nullopt;
  double s = 0;
  for (int i = 0; i < N; ++i)
    if (res.inlier_mask[i]) s += in.error2(best, c.points[i], c.pixels[i]);
  res.rms_px = std::sqrt(s / count);
  res.R = best.R;
  res.t = best.t;
  res.inliers = count;
  res.confidence = double(count) / N;
  return res;
}

}  // namespace dpod::pose
