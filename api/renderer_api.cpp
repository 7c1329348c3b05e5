// dpod::Renderer over renderer/ (a model gets the automatic correspondence model that dpod train would give
// it), and dpod::metrics over pose/metrics.
#include <cmath>
#include <cstring>
#include <string>

#include "api_internal.h"
#include "pose/metrics.h"
#include "renderer/correspondence.h"
#include "renderer/renderer.h"

namespace dpod {

using api::guarded;

struct Renderer::Impl {
  explicit Impl(std::shared_ptr<Device::Impl> d) : device(std::move(d)), renderer(device->device) {}
  struct Model {
    std::vector<Point3> points;
    double diameter = 0;
    uint16_t object_id = 0;
    std::shared_ptr<render::GpuMesh> mesh;
  };
  std::shared_ptr<Device::Impl> device;
  render::Renderer renderer;
  std::vector<Model> models;

  const Model& model(int index) const {
    if (index < 0 || size_t(index) >= models.size())
      throw Error("no model " + std::to_string(index) + " (" + std::to_string(models.size()) + " loaded)");
    return models[size_t(index)];
  }
};

Renderer::Renderer(const Device& device)
    : impl_(guarded([&] { return std::make_unique<Impl>(device.impl_); })) {}
Renderer::~Renderer() = default;
Renderer::Renderer(Renderer&&) noexcept = default;
Renderer& Renderer::operator=(Renderer&&) noexcept = default;

int Renderer::load_model(const std::string& path, int object_id) {
  return guarded([&] {
    if (object_id < 0 || object_id > 65535) throw Error("load_model: object_id must be 0..65535");
    const render::Mesh mesh = render::load_model(path);
    const render::CorrespondenceModel cm = render::make_correspondence_model(mesh, render::Projection::Auto);
    Impl::Model m;
    for (const auto& p : mesh.positions) m.points.push_back({p.x(), p.y(), p.z()});
    m.diameter = mesh.diameter;
    m.object_id = uint16_t(object_id ? object_id : int(impl_->models.size()) + 1);
    m.mesh = impl_->renderer.upload(cm.mesh);
    impl_->models.push_back(std::move(m));
    return int(impl_->models.size()) - 1;
  });
}

std::vector<Point3> Renderer::model_points(int model) const {
  return guarded([&] { return impl_->model(model).points; });
}
double Renderer::model_diameter(int model) const {
  return guarded([&] { return impl_->model(model).diameter; });
}

namespace {

template <class T>
std::vector<T> mat_values(const cv::Mat& m) {
  std::vector<T> out(m.total() * size_t(m.channels()));
  if (m.empty()) return out;
  const size_t row = size_t(m.cols) * m.elemSize();
  for (int y = 0; y < m.rows; ++y) std::memcpy(reinterpret_cast<char*>(out.data()) + y * row, m.ptr(y), row);
  return out;
}

}  // namespace

RenderedMaps Renderer::render(const std::vector<RenderItem>& items, const Matrix3& K, int width, int height) {
  return guarded([&] {
    if (width < 1 || height < 1 || width > 8192 || height > 8192)
      throw Error("render: size " + std::to_string(width) + "x" + std::to_string(height) +
                  ": expects 1 to 8192 pixels a side");
    if (items.size() > 65535) throw Error("render: at most 65535 items");
    const render::Camera camera = render::Camera::from_K(api::checked_K(K), width, height);
    std::vector<render::Object> objects;
    for (size_t i = 0; i < items.size(); ++i) {
      const Impl::Model& m = impl_->model(items[i].model);
      objects.push_back({m.mesh, api::to_eigen(items[i].pose.R), api::to_eigen(items[i].pose.t), m.object_id,
                         uint16_t(i + 1)});
    }
    render::RenderOptions options;
    options.xyz = true;
    const render::Frame f = impl_->renderer.render(camera, objects, options);
    RenderedMaps out;
    out.width = width, out.height = height;
    out.rgb = mat_values<std::uint8_t>(f.rgb);
    out.depth = mat_values<float>(f.depth);
    out.object_id = mat_values<std::uint16_t>(f.object_id);
    out.instance_id = mat_values<std::uint16_t>(f.instance_id);
    out.uv = mat_values<std::uint8_t>(f.uv);
    out.xyz = mat_values<float>(f.xyz);
    return out;
  });
}

namespace metrics {

namespace {
std::vector<Eigen::Vector3f> eigen_points(const std::vector<Point3>& points) {
  if (points.empty()) throw Error("metrics: no model points");
  std::vector<Eigen::Vector3f> out;
  out.reserve(points.size());
  for (const auto& p : points) out.emplace_back(p[0], p[1], p[2]);
  return out;
}
}  // namespace

double add(const Pose& e, const Pose& g, const std::vector<Point3>& points) {
  return guarded([&] {
    return pose::add_error(api::to_eigen(e.R), api::to_eigen(e.t), api::to_eigen(g.R), api::to_eigen(g.t),
                           eigen_points(points));
  });
}
double adds(const Pose& e, const Pose& g, const std::vector<Point3>& points) {
  return guarded([&] {
    return pose::adds_error(api::to_eigen(e.R), api::to_eigen(e.t), api::to_eigen(g.R), api::to_eigen(g.t),
                            eigen_points(points));
  });
}
double projection_error_px(const Pose& e, const Pose& g, const Matrix3& K,
                           const std::vector<Point3>& points) {
  return guarded([&] {
    return pose::projection_error_px(api::to_eigen(e.R), api::to_eigen(e.t), api::to_eigen(g.R),
                                     api::to_eigen(g.t), api::checked_K(K), eigen_points(points));
  });
}
double rotation_error_deg(const Matrix3& e, const Matrix3& g) {
  return pose::rotation_error_deg(api::to_eigen(e), api::to_eigen(g));
}
double translation_error_mm(const Vector3& e, const Vector3& g) {
  return pose::translation_error_mm(api::to_eigen(e), api::to_eigen(g));
}

}  // namespace metrics

std::string version() {
  return DPOD_VERSION;
}

}  // namespace dpod
