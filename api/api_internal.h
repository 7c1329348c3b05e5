// What the public API's source files share: the device behind dpod::Device, the conversions between the
// header's plain types and the library's (Eigen, OpenCV), and `guarded`, which turns every exception into
// dpod::Error with the same one line the command line prints.
#pragma once
#include <Eigen/Core>
#include <exception>
#include <memory>
#include <opencv2/core.hpp>
#include <utility>

#include "dpod/dpod.h"
#include "runtime/device.h"

namespace dpod {

struct Device::Impl {
  explicit Impl(const std::string& selector) : device(selector) {}
  vk::Device device;
};

namespace api {

template <class F>
auto guarded(F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    throw Error(e.what());
  }
}

inline Eigen::Matrix3d to_eigen(const Matrix3& m) {
  Eigen::Matrix3d out;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out(r, c) = m[size_t(r * 3 + c)];
  return out;
}
inline Eigen::Vector3d to_eigen(const Vector3& v) {
  return {v[0], v[1], v[2]};
}
inline Matrix3 from_eigen(const Eigen::Matrix3d& m) {
  Matrix3 out;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out[size_t(r * 3 + c)] = m(r, c);
  return out;
}
inline Vector3 from_eigen(const Eigen::Vector3d& v) {
  return {v.x(), v.y(), v.z()};
}

// A camera matrix K: finite, positive focal lengths, last row (0, 0, 1).
Eigen::Matrix3d checked_K(const Matrix3& K);
// The caller's image as an 8-bit BGR cv::Mat: a view of its pixels when they are BGR already (valid while
// the call that made it runs), else a converted copy. Throws on a null pointer, a size of 0 or above
// 16384, or a stride shorter than a row.
cv::Mat to_bgr(const ImageView& image);

}  // namespace api
}  // namespace dpod
