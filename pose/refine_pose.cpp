#include "pose/refine_pose.h"

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <stdexcept>

namespace dpod::pose {
namespace {

// Uniform in [0, 1) from 53 raw bits: std:: distributions are implementation-defined, and the training
// data must be the same on every standard library.
double uniform01(std::mt19937_64& rng) {
  return static_cast<double>(rng() >> 11) * 0x1.0p-53;
}

Eigen::Vector3d unit_vector(std::mt19937_64& rng) {
  const double z = 2 * uniform01(rng) - 1, phi = 2 * M_PI * uniform01(rng), r = std::sqrt(1 - z * z);
  return {r * std::cos(phi), r * std::sin(phi), z};
}

// d R(q) / d q_k for a unit quaternion (w, x, y, z) (the formula of rotation_of without normalisation).
std::array<Eigen::Matrix3d, 4> rotation_derivatives(const Eigen::Vector4d& q) {
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  std::array<Eigen::Matrix3d, 4> d;
  d[0] << 0, -z, y, z, 0, -x, -y, x, 0;
  d[1] << 0, y, z, y, -2 * x, -w, z, w, -2 * x;
  d[2] << -2 * y, x, w, x, 0, z, -w, z, -2 * y;
  d[3] << -2 * z, -w, x, w, -2 * z, y, x, y, 0;
  for (auto& m : d) m *= 2;
  return d;
}

struct Refined {
  Eigen::Vector4d q, qn;  // the quaternion before and after normalisation: q0 + dq, or (1, 0, 0, 0) + dq
  Eigen::Matrix3d R;
  Eigen::Vector3d X, t;
  double Z = 0;
};

Refined refine(const RefineFrame& f, const RefineOutputs& o) {
  Refined r;
  const bool delta = f.rotation == RotationCorrection::kCentreDelta;
  r.q = (delta ? Eigen::Vector4d(1, 0, 0, 0) : f.q0) + Eigen::Vector4d(o[0], o[1], o[2], o[3]);
  if (!(r.q.norm() > 1e-12)) throw std::runtime_error("refiner: degenerate quaternion");
  r.qn = r.q.normalized();
  // The zero outputs must give R0 exactly, not R(q(R0)) within rounding.
  r.R = delta ? Eigen::Matrix3d(rotation_of(r.qn) * f.R0) : rotation_of(r.qn);
  r.Z = f.X0.z() * std::exp(o[4]);
  const Eigen::Vector2d c = f.c0 + f.side * Eigen::Vector2d(o[5], o[6]);
  const Eigen::Vector3d ray = f.K.inverse() * Eigen::Vector3d(c.x(), c.y(), 1.0);
  r.X = r.Z * ray / ray.z();
  r.t = r.X - r.R * f.centre;
  return r;
}

}  // namespace

RotationCorrection rotation_correction_from(const std::string& name) {
  if (name == "delta") return RotationCorrection::kCentreDelta;
  if (name == "absolute") return RotationCorrection::kAbsolute;
  throw std::runtime_error("refiner: unknown rotation correction '" + name + "' (delta or absolute)");
}

const char* rotation_correction_name(RotationCorrection r) {
  return r == RotationCorrection::kCentreDelta ? "delta" : "absolute";
}

Eigen::Vector4d quaternion_of(const Eigen::Matrix3d& R) {
  Eigen::Quaterniond q(R);
  q.normalize();
  Eigen::Vector4d v(q.w(), q.x(), q.y(), q.z());
  return v[0] < 0 ? Eigen::Vector4d(-v) : v;
}

Eigen::Matrix3d rotation_of(const Eigen::Vector4d& qin) {
  const Eigen::Vector4d q = qin.normalized();
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  Eigen::Matrix3d R;
  R << 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),  //
      2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),   //
      2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y);
  return R;
}

RefineFrame refine_frame(const Eigen::Matrix3d& R0, const Eigen::Vector3d& t0, const Eigen::Vector3d& centre,
                         double diameter, const Eigen::Matrix3d& K, double crop_scale, int crop) {
  RefineFrame f;
  f.R0 = R0, f.t0 = t0, f.centre = centre, f.K = K;
  f.q0 = quaternion_of(R0);
  f.X0 = R0 * centre + t0;
  if (!(f.X0.z() > 1e-6)) throw std::runtime_error("refiner: the estimate's centre is behind the camera");
  const Eigen::Vector3d p = K * f.X0;
  f.c0 = p.head<2>() / p.z();
  f.side = crop_scale * 0.5 * (K(0, 0) + K(1, 1)) * diameter / f.X0.z();
  f.step = f.side / crop;
  // Pixel i of the crop covers [c0 - side/2 + i step, c0 - side/2 + (i + 1) step] of the image plane.
  f.x0 = f.c0.x() - 0.5 * f.side + 0.5 * f.step;
  f.y0 = f.c0.y() - 0.5 * f.side + 0.5 * f.step;
  return f;
}

Eigen::Matrix3d crop_K(const RefineFrame& f) {
  // x_crop = (x_image - x0) / step for x_image = K x: a scale and a shift of K's rows.
  Eigen::Matrix3d A;
  A << 1 / f.step, 0, -f.x0 / f.step, 0, 1 / f.step, -f.y0 / f.step, 0, 0, 1;
  return A * f.K;
}

void apply_refinement(const RefineFrame& f, const RefineOutputs& out, Eigen::Matrix3d& R,
                      Eigen::Vector3d& t) {
  const Refined r = refine(f, out);
  R = r.R;
  t = r.t;
}

double refine_loss(const RefineFrame& f, const RefineOutputs& out, const Eigen::Matrix3d& R_gt,
                   const Eigen::Vector3d& t_gt, const std::vector<Eigen::Vector3f>& points, double diameter,
                   RefineOutputs* grad, const KdTree3* tree,
                   const std::vector<Eigen::Vector3f>* tree_points) {
  if (points.empty() || !(diameter > 0)) throw std::invalid_argument("refine_loss: no points or no diameter");
  if (tree && (!tree_points || tree_points->size() != tree->size()))
    throw std::invalid_argument("refine_loss: the tree needs the points it was built over");
  const Refined r = refine(f, out);
  const Eigen::Matrix3d Rgt_T = R_gt.transpose();
  const double scale = 1.0 / (static_cast<double>(points.size()) * diameter);
  double loss = 0;
  Eigen::Matrix3d gR = Eigen::Matrix3d::Zero();  // d loss / d R
  Eigen::Vector3d gX = Eigen::Vector3d::Zero();  // d loss / d X
  for (const auto& pf : points) {
    const Eigen::Vector3d p = pf.cast<double>(), pc = p - f.centre;
    const Eigen::Vector3d P = r.R * pc + r.X;
    Eigen::Vector3d Y;
    if (tree) {
      const Eigen::Vector3d m = Rgt_T * (P - t_gt);
      const auto hit = tree->nearest(m.cast<float>());
      Y = R_gt * (*tree_points)[static_cast<size_t>(hit.index)].cast<double>() + t_gt;
    } else {
      Y = R_gt * p + t_gt;
    }
    const Eigen::Vector3d e = P - Y;
    loss += e.cwiseAbs().sum();
    const Eigen::Vector3d s(e.x() > 0 ? 1 : (e.x() < 0 ? -1 : 0), e.y() > 0 ? 1 : (e.y() < 0 ? -1 : 0),
                            e.z() > 0 ? 1 : (e.z() < 0 ? -1 : 0));
    gR += s * pc.transpose();
    gX += s;
  }
  loss *= scale;
  if (grad) {
    gR *= scale;
    gX *= scale;
    // X depends on the outputs directly; t = X - R centre is the output, but the loss was written with
    // P = R (p - centre) + X, so R's gradient already includes the centre term.
    // With the delta correction R = R(q) R0, so d loss / d R(q) = gR R0^T.
    if (f.rotation == RotationCorrection::kCentreDelta) gR = (gR * f.R0.transpose()).eval();
    const auto dR = rotation_derivatives(r.qn);
    Eigen::Vector4d gqn;
    for (int k = 0; k < 4; ++k) gqn[k] = (gR.array() * dR[k].array()).sum();
    const double n = r.q.norm();
    const Eigen::Vector4d gq = (Eigen::Matrix4d::Identity() - r.qn * r.qn.transpose()) * gqn / n;
    const Eigen::Matrix3d Kinv = f.K.inverse();
    const Eigen::Vector3d c(f.c0.x() + f.side * out[5], f.c0.y() + f.side * out[6], 1.0);
    const Eigen::Vector3d ray = Kinv * c;
    // X = Z ray / ray_z; d/du of ray / ray_z with ray_z = 1 for a pinhole K (last row 0 0 1).
    const Eigen::Vector3d dXdu = r.Z * (Kinv.col(0) - ray * Kinv(2, 0) / ray.z()) / ray.z();
    const Eigen::Vector3d dXdv = r.Z * (Kinv.col(1) - ray * Kinv(2, 1) / ray.z()) / ray.z();
    RefineOutputs& g = *grad;
    for (int k = 0; k < 4; ++k) g[k] = gq[k];
    g[4] = gX.dot(r.X);  // dX/d dz = X
    g[5] = gX.dot(dXdu) * f.side;
    g[6] = gX.dot(dXdv) * f.side;
  }
  return loss;
}

void perturb_pose(const Eigen::Matrix3d& R, const Eigen::Vector3d& t, const Eigen::Vector3d& centre,
                  double rot_deg, double trans_frac, std::mt19937_64& rng, Eigen::Matrix3d& R0,
                  Eigen::Vector3d& t0) {
  const Eigen::Vector3d axis = unit_vector(rng);
  const double angle = rot_deg * M_PI / 180.0 * uniform01(rng);
  const Eigen::Vector3d X = R * centre + t;
  const Eigen::Vector3d dir = unit_vector(rng);
  const double len = trans_frac * X.norm() * uniform01(rng);
  R0 = Eigen::AngleAxisd(angle, axis).toRotationMatrix() * R;
  t0 = X + len * dir - R0 * centre;
}

std::vector<Eigen::Vector3f> sample_points(const std::vector<Eigen::Vector3f>& points, size_t count,
                                           std::mt19937_64& rng) {
  if (points.size() <= count) return points;
  // Partial Fisher-Yates over an index list.
  std::vector<uint32_t> idx(points.size());
  std::iota(idx.begin(), idx.end(), 0u);
  std::vector<Eigen::Vector3f> out;
  out.reserve(count);
  for (size_t i = 0; i < count; ++i) {
    const size_t j = i + static_cast<size_t>(uniform01(rng) * static_cast<double>(idx.size() - i));
    std::swap(idx[i], idx[std::min(j, idx.size() - 1)]);
    out.push_back(points[idx[i]]);
  }
  return out;
}

}  // namespace dpod::pose
