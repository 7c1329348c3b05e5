// Headless Vulkan renderer: draws posed meshes with an OpenCV pinhole camera into one render pass with five
// colour attachments and a depth buffer, then copies the results to the host (cv::Mat) and/or into device
// tensors in the same command buffer.
//
// Conventions (BOP / OpenCV): lengths in mm; a pose (R, t) maps model to camera coordinates; the camera
// looks along +z with x right and y down; pixel (i, j) has its centre at image coordinates (i, j), so a
// vertex is drawn exactly where cv::projectPoints puts it (BOP's renderer puts it half a pixel lower-right:
// Camera::bop_pixel_centres() gives that convention).
//
// Outputs, all H x W, background = 0 everywhere:
//   rgb         CV_8UC3, RGB order: Phong shading of vertex colours x base-colour texture
//   depth       CV_32F, camera z in mm of the visible surface (not the ray length); 0 = background
//   object_id   CV_16U, Object::object_id of the visible surface; 0 = background
//   instance_id CV_16U, Object::instance_id; 0 = background (so give instances ids from 1)
//   uv          CV_8UC2, (u class, v class) of the correspondence model, 0..255. Class (0, 0) is a real
//               class, so the background is told apart by instance_id == 0 (or object_id == 0), never by
//               uv itself. Meshes without a correspondence also give (0, 0).
//   w           CV_8U, third class of the UVW projection (0 otherwise)
//   xyz         CV_32FC3, model-frame point (mm) of the visible surface, exact (interpolated, not decoded)
//   Device tensors (RenderOptions::tensors): rgb 1x3xHxW in [0, 1], depth 1x1xHxW mm, ids 1x2xHxW
//   (object id, instance id), uv 1x2xHxW (class values 0..255 as floats).
#pragma once
#include <Eigen/Core>
#include <map>
#include <memory>
#include <optional>
#include <utility>
#include <vector>

#include "renderer/model.h"
#include "renderer/vk_image.h"
#include "runtime/vk_handle.h"
#include "runtime/buffer.h"
#include "runtime/tensor.h"

namespace dpod::render {

struct Camera {
  double fx = 572.4114, fy = 573.57043, cx = 325.2611, cy = 242.04899, skew = 0;
  int width = 640, height = 480;
  float near_mm = 10.f, far_mm = 10000.f;  // clip planes; geometry outside them is not drawn

  static Camera from_K(const Eigen::Matrix3d& K, int width, int height);
  Eigen::Matrix3d K() const;
  // The same camera looking at the sub-image [x0, x0 + w) x [y0, y0 + h) (may extend past the image).
  Camera crop(int x0, int y0, int w, int h) const;
  // OpenGL-style pixel centres at (i + 0.5, j + 0.5), as the BOP toolkit's renderers use.
  Camera bop_pixel_centres() const;
  // Vulkan clip coordinates from camera coordinates (mm): x_c, y_c, z_c, w_c = z (see renderer.cpp).
  Eigen::Matrix4d clip_from_camera() const;
};

// A model-to-camera pose looking from `eye` at `target` (model frame, mm) with `up` pointing up in the image.
struct Pose {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
};
Pose look_at(const Eigen::Vector3d& eye, const Eigen::Vector3d& target, const Eigen::Vector3d& up);

struct Light {
  Eigen::Vector3f position = Eigen::Vector3f::Zero();  // camera frame, mm
  Eigen::Vector3f color = Eigen::Vector3f::Ones();
};

struct Shading {
  Eigen::Vector3f ambient = Eigen::Vector3f::Constant(0.35f);
  std::vector<Light> lights = {Light{}};  // a head light at the camera centre; at most 8
  float diffuse = 0.65f, specular = 0.15f, shininess = 24.f;
  Eigen::Vector3f background = Eigen::Vector3f::Zero();  // rgb of empty pixels, [0, 1]
  bool unlit = false;                                    // rgb = albedo (vertex colour x texture)
};

class Renderer;

// A mesh on the device: interleaved vertex buffer, index buffer, textures. Created by Renderer::upload.
class GpuMesh {
 public:
  ~GpuMesh();
  GpuMesh(const GpuMesh&) = delete;
  GpuMesh& operator=(const GpuMesh&) = delete;
  size_t triangles() const { return index_count_ / 3; }
  bool has_correspondence() const { return has_corr_; }

 private:
  friend class Renderer;
  explicit GpuMesh(vk::Device& d) : device_(d), pool_(d) {}
  vk::Device& device_;
  std::unique_ptr<vk::Buffer> vertices_, indices_;
  std::vector<std::unique_ptr<GpuImage>> textures_;
  struct Part {
    uint32_t first, count;
    VkDescriptorSet set;
    bool textured;
  };
  std::vector<Part> parts_;
  vk::UniqueDescriptorPool pool_;
  uint32_t index_count_ = 0;
  bool has_corr_ = false, wrap_u_ = false;
};

struct Object {
  std::shared_ptr<const GpuMesh> mesh;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();  // model to camera
  Eigen::Vector3d t = Eigen::Vector3d::Zero();      // mm
  uint16_t object_id = 1;
  uint16_t instance_id = 1;
};

struct RenderOptions {
  Shading shading;
  // Host outputs to read back (the rest stay empty cv::Mat); the pass always renders all attachments.
  bool rgb = true, depth = true, ids = true, uv = true, xyz = false;
  bool tensors = false;  // also fill Frame::device (no host round trip)
};

struct DeviceFrame {
  vk::Tensor rgb, depth, ids, uv;
};

struct Frame {
  cv::Mat rgb, depth, object_id, instance_id, uv, w, xyz;
  std::optional<DeviceFrame> device;  // set when RenderOptions::tensors
  // Timing of this frame (ms): GPU time of the render pass and of the copies (timestamp queries; -1 if the
  // queue has none), and host time to convert the mapped results into cv::Mat.
  double draw_ms = -1, copy_ms = -1, host_ms = 0;
};

class Renderer {
 public:
  explicit Renderer(vk::Device& device);
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  // Uploads a mesh (its `correspondence` coordinates too, when present). The GpuMesh must not outlive the
  // Renderer's device.
  std::shared_ptr<GpuMesh> upload(const Mesh& mesh);

  // Renders all objects in one pass with mutual occlusion and returns the requested outputs.
  Frame render(const Camera& camera, const std::vector<Object>& objects, const RenderOptions& options = {});

  vk::Device& device() const { return device_; }

 private:
  struct Targets;
  Targets& targets(int width, int height);
  void create_pipeline();

  vk::Device& device_;
  VkFormat depth_format_ = VK_FORMAT_D32_SFLOAT;
  // Handles (vk_handle.h) destroyed in reverse order, after the members below them.
  vk::UniqueRenderPass render_pass_;
  vk::UniqueSetLayout frame_layout_, texture_layout_;
  vk::UniquePipelineLayout pipeline_layout_;
  vk::UniquePipeline pipeline_;
  vk::UniqueShaderModule vert_, frag_;
  vk::UniqueSampler sampler_;
  vk::UniqueDescriptorPool frame_pool_;
  VkDescriptorSet frame_set_ = VK_NULL_HANDLE;  // freed with frame_pool_
  vk::UniqueQueryPool queries_;
  double timestamp_ns_ = 0;  // ns per tick; 0 = no timestamps
  std::unique_ptr<vk::Buffer> frame_shading_;
  std::unique_ptr<GpuImage> white_;  // bound for untextured parts
  std::map<std::pair<int, int>, std::unique_ptr<Targets>> targets_;
};

}  // namespace dpod::render
