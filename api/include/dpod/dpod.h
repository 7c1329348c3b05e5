// dpod: 6D object poses from RGB images (DPOD: dense correspondences, RANSAC-PnP, render-and-compare
// refinement), on any Vulkan device. The whole public API is this header:
//
//   dpod::Device device;                                  // a GPU if there is one, else Mesa's lavapipe
//   dpod::Detector detector(device, "assets/demo.dpod");  // a trained model file
//   for (const dpod::Detection& d : detector.detect(image, K)) ...   // object id, R, t, confidence, box
//   dpod::Refiner refiner(device, "assets/demo-refiner.dpod");
//   refiner.refine(image, K, detections, 2);              // render and compare, in place
//   dpod::Renderer renderer(device);                      // rgb, depth, masks, (u, v) and xyz maps
//   dpod::metrics::add(estimate, truth, points);          // pose errors, as bop_toolkit defines them
//
// Conventions (BOP's): lengths in mm; a pose maps model to camera coordinates (x_cam = R x_model + t);
// K is an OpenCV pinhole camera; matrices are row-major arrays; images are 8-bit, 3 channels, interleaved.
// Every failure (a missing or corrupt file, a wrong image size, no Vulkan device, a lost device) throws
// dpod::Error with one line saying what and where. Objects are not thread-safe: use one per thread.
#pragma once
#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace dpod {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

using Matrix3 = std::array<double, 9>;  // row-major
using Vector3 = std::array<double, 3>;
using Point3 = std::array<float, 3>;

struct Pose {
  Matrix3 R = {1, 0, 0, 0, 1, 0, 0, 0, 1};  // model to camera
  Vector3 t = {0, 0, 0};                    // mm
};

enum class ChannelOrder { RGB, BGR };

// A view of an image the caller owns: height rows of width x 3 bytes, `stride` bytes apart.
struct ImageView {
  const std::uint8_t* data = nullptr;
  int width = 0, height = 0;
  std::size_t stride = 0;  // bytes from one row to the next; 0: width * 3
  ChannelOrder order = ChannelOrder::RGB;
};

struct Box {
  int x = 0, y = 0, width = 0, height = 0;  // pixels
};

struct Detection {
  int object_id = 0;  // the object's id in the model (BOP obj_id)
  std::string name;   // its CAD file's stem
  Pose pose;
  double confidence = 0;  // RANSAC inlier ratio, in [0, 1]
  Box box;                // the instance's mask region
  int inliers = 0;
  // The 2D-3D correspondences the pose was estimated from: image pixels and model points (mm), and how far
  // apart the pixels lie (the network's output stride in image pixels). The refiner re-fits the rotation to
  // them; a pose of your own may leave them empty.
  std::vector<std::array<float, 2>> image_points;
  std::vector<Point3> model_points;
  double point_spacing_px = 1;
};

struct ObjectInfo {
  int object_id = 0;
  std::string name;
  double diameter_mm = 0;
  bool symmetric = false;
};

// Wall time of the stages of the last call, in ms.
struct StageTimes {
  double upload = 0, network = 0, decode = 0, pnp = 0, refine = 0;
  double total() const { return upload + network + decode + pnp + refine; }
};

// The Vulkan device everything runs on. Detectors, refiners and renderers share it and keep it alive.
class Device {
 public:
  // selector: "" ($DPOD_DEVICE, else the first GPU, else lavapipe), an index ("1") or a case-insensitive
  // part of the device's name ("llvmpipe", "nvidia").
  explicit Device(const std::string& selector = "");
  ~Device();
  std::string name() const;
  // The names of the devices the Vulkan loader reports, by index.
  static std::vector<std::string> list();

  struct Impl;

 private:
  std::shared_ptr<Impl> impl_;
  friend class Detector;
  friend class Refiner;
  friend class Renderer;
};

struct DetectorSettings {
  int ransac_iterations = 150;
  double threshold_px = 0;  // RANSAC inlier threshold in image pixels; 0: one network output pixel
  int min_region_px = 50;   // smaller mask regions (in network output pixels) are noise
  // A zoom model (dpod train --fill): each detection is re-detected in a crop around it, at the crop
  // network's input size. Empty: none.
  std::string zoom_model;
};

// A trained correspondence network and its objects' correspondence tables (a .dpod model file).
class Detector {
 public:
  Detector(const Device& device, const std::string& model_path, const DetectorSettings& settings = {});
  ~Detector();
  Detector(Detector&&) noexcept;
  Detector& operator=(Detector&&) noexcept;

  // Any image size (it is resized to the network's input, K alike); K: the image's intrinsics.
  // Detections by object id, then decreasing confidence.
  std::vector<Detection> detect(const ImageView& image, const Matrix3& K);
  std::vector<ObjectInfo> objects() const;
  int input_width() const;
  int input_height() const;
  StageTimes last_times() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The render-and-compare refiner (a .dpod refiner file). The objects' CAD models are found where training
// recorded them, or in `models` (a folder or files, as dpod train --models).
class Refiner {
 public:
  Refiner(const Device& device, const std::string& model_path, const std::string& models = "");
  ~Refiner();
  Refiner(Refiner&&) noexcept;
  Refiner& operator=(Refiner&&) noexcept;

  // Refines, in place, the poses of the detections whose object the refiner knows (the others are left as
  // they are); returns how many it refined.
  int refine(const ImageView& image, const Matrix3& K, std::vector<Detection>& detections,
             int iterations = 2);
  std::vector<ObjectInfo> objects() const;
  StageTimes last_times() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// What Renderer::render returns, each height x width, row-major, background 0.
struct RenderedMaps {
  int width = 0, height = 0;
  std::vector<std::uint8_t> rgb;           // x 3, RGB, Phong-shaded
  std::vector<float> depth;                // camera z, mm
  std::vector<std::uint16_t> object_id;    // the object id given to the model
  std::vector<std::uint16_t> instance_id;  // index into the items + 1
  std::vector<std::uint8_t> uv;            // x 2, the (u, v) classes of the correspondence model (0..255)
  std::vector<float> xyz;                  // x 3, the model point seen (mm)
};

struct RenderItem {
  int model = 0;  // what Renderer::load_model returned
  Pose pose;
};

// The headless renderer: CAD models with automatic (u, v) correspondence models.
class Renderer {
 public:
  explicit Renderer(const Device& device);
  ~Renderer();
  Renderer(Renderer&&) noexcept;
  Renderer& operator=(Renderer&&) noexcept;

  // A glTF 2.0 or PLY model in mm. object_id (1..65535) is what its pixels get in RenderedMaps::object_id;
  // 0: the model's index + 1. Returns the model's index for RenderItem::model.
  int load_model(const std::string& path, int object_id = 0);
  // The model's vertices (mm), for the metrics.
  std::vector<Point3> model_points(int model) const;
  double model_diameter(int model) const;
  RenderedMaps render(const std::vector<RenderItem>& items, const Matrix3& K, int width, int height);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Pose errors as bop_toolkit's pose_error.py defines them; points in the model frame (mm).
namespace metrics {
double add(const Pose& estimate, const Pose& truth, const std::vector<Point3>& points);
double adds(const Pose& estimate, const Pose& truth, const std::vector<Point3>& points);
double projection_error_px(const Pose& estimate, const Pose& truth, const Matrix3& K,
                           const std::vector<Point3>& points);
double rotation_error_deg(const Matrix3& estimate, const Matrix3& truth);
double translation_error_mm(const Vector3& estimate, const Vector3& truth);
// The LineMOD criterion: the ADD (ADD-S for symmetric objects) error below `fraction` of the diameter.
inline bool correct(double error_mm, double diameter_mm, double fraction = 0.1) {
  return error_mm < fraction * diameter_mm;
}
}  // namespace metrics

std::string version();

}  // namespace dpod
