#include "renderer/bop_scene.h"

#include <cmath>
#include <cstdio>
#include <limits>

namespace dpod::render {

ModelCache::ModelCache(Renderer& renderer, std::string models_dir, std::optional<Projection> projection)
    : renderer_(renderer), dir_(std::move(models_dir)) {
  if (projection) options_ = CorrespondenceOptions{}, options_->projection = *projection;
}

ModelCache::ModelCache(Renderer& renderer, std::string models_dir,
                       const CorrespondenceOptions& correspondence)
    : renderer_(renderer), dir_(std::move(models_dir)), options_(correspondence) {}

std::string ModelCache::path(int obj_id) const {
  char name[32];
  std::snprintf(name, sizeof name, "obj_%06d.ply", obj_id);
  return dir_ + "/" + name;
}

ModelCache::Entry& ModelCache::get(int obj_id) {
  auto it = entries_.find(obj_id);
  if (it != entries_.end()) return it->second;
  Entry e;
  e.mesh = load_ply(path(obj_id));
  if (options_) e.corr = make_correspondence_model(e.mesh, *options_);
  e.gpu = renderer_.upload(e.corr ? e.corr->mesh : e.mesh);
  return entries_.emplace(obj_id, std::move(e)).first->second;
}

const Mesh& ModelCache::mesh(int obj_id) {
  return get(obj_id).mesh;
}
std::shared_ptr<const GpuMesh> ModelCache::gpu(int obj_id) {
  return get(obj_id).gpu;
}
const CorrespondenceModel* ModelCache::correspondence(int obj_id) {
  Entry& e = get(obj_id);
  return e.corr ? &*e.corr : nullptr;
}

namespace {

// [x, y, w, h] with w = x_max - x_min (bop_toolkit misc.calc_2d_bbox, not + 1).
void bbox_of(const cv::Mat& mask, int dx, int dy, int* out) {
  int x0 = std::numeric_limits<int>::max(), y0 = x0, x1 = std::numeric_limits<int>::min(), y1 = x1;
  for (int y = 0; y < mask.rows; ++y) {
    const uint8_t* row = mask.ptr<uint8_t>(y);
    for (int x = 0; x < mask.cols; ++x)
      if (row[x]) x0 = std::min(x0, x), x1 = std::max(x1, x), y0 = std::min(y0, y), y1 = std::max(y1, y);
  }
  if (x1 < x0) {
    out[0] = out[1] = out[2] = out[3] = -1;
    return;
  }
  out[0] = x0 + dx, out[1] = y0 + dy, out[2] = x1 - x0, out[3] = y1 - y0;
}

// Pixel rectangle containing the projected vertices (OpenCV convention), widened by a margin; the renderer's
// silhouette of a mesh never leaves the hull of its projected vertices.
cv::Rect projected_box(const Mesh& mesh, const Camera& cam, const Eigen::Matrix3d& R,
                       const Eigen::Vector3d& t) {
  double x0 = 1e18, y0 = 1e18, x1 = -1e18, y1 = -1e18;
  const Eigen::Matrix3d K = cam.K();
  for (const auto& p : mesh.positions) {
    Eigen::Vector3d q = R * p.cast<double>() + t;
    if (q.z() <= 1e-6) return cv::Rect(-1000000, -1000000, 2000000, 2000000);  // crosses the camera plane
    Eigen::Vector3d u = K * q;
    x0 = std::min(x0, u.x() / u.z()), x1 = std::max(x1, u.x() / u.z());
    y0 = std::min(y0, u.y() / u.z()), y1 = std::max(y1, u.y() / u.z());
  }
  const int m = 2;
  return cv::Rect(cv::Point(int(std::floor(x0)) - m, int(std::floor(y0)) - m),
                  cv::Point(int(std::ceil(x1)) + m + 1, int(std::ceil(y1)) + m + 1));
}

}  // namespace

std::vector<GtInfoEntry> compute_gt_info(Renderer& renderer, ModelCache& models, const Camera& camera_in,
                                         const std::vector<pose::GtPose>& gts, const GtInfoOptions& opt) {
  const Camera camera = opt.bop_pixel_centres ? camera_in.bop_pixel_centres() : camera_in;
  const int W = camera.width, H = camera.height;
  RenderOptions ro;
  ro.rgb = ro.depth = ro.uv = ro.xyz = false;  // only the ids are needed
  ro.shading.unlit = true;

  std::vector<Object> all;
  for (size_t i = 0; i < gts.size(); ++i)
    all.push_back({models.gpu(gts[i].obj_id), gts[i].R, gts[i].t, uint16_t(gts[i].obj_id), uint16_t(i + 1)});
  const cv::Mat together = renderer.render(camera, all, ro).instance_id;

  std::vector<GtInfoEntry> out(gts.size());
  const cv::Rect image(0, 0, W, H), canvas(-W, -H, 3 * W, 3 * H);  // BOP's 3x render canvas
  for (size_t i = 0; i < gts.size(); ++i) {
    GtInfoEntry& e = out[i];
    // Render the object alone on the part of the 3x canvas that its projection can touch (plus the image).
    const cv::Rect box = projected_box(models.mesh(gts[i].obj_id), camera, gts[i].R, gts[i].t);
    const cv::Rect region = (box | image) & canvas;
    Object alone = all[i];
    alone.instance_id = 1;
    const cv::Mat solo =
        renderer.render(camera.crop(region.x, region.y, region.width, region.height), {alone}, ro)
            .instance_id;
    const cv::Mat full = solo != 0;
    e.px_count_all = cv::countNonZero(full);
    bbox_of(full, region.x, region.y, e.bbox_full);
    const cv::Mat in_image = full(cv::Rect(-region.x, -region.y, W, H));
    e.px_count_valid = cv::countNonZero(in_image);
    const cv::Mat visib = (together == int(i + 1)) & in_image;
    e.px_count_visib = cv::countNonZero(visib);
    e.visib_fract = e.px_count_all > 0 ? double(e.px_count_visib) / e.px_count_all : 0.0;
    if (e.px_count_visib > 0) {
      std::copy(e.bbox_full, e.bbox_full + 4, e.bbox_obj);
      bbox_of(visib, 0, 0, e.bbox_visib);
    }
    if (opt.masks) {
      e.mask = in_image.clone();
      e.mask_visib = visib;
    }
  }
  return out;
}

std::vector<InstancePixels> oracle_correspondences(Renderer& renderer, ModelCache& models,
                                                   const Camera& camera,
                                                   const std::vector<pose::GtPose>& gts) {
  std::vector<Object> all;
  for (size_t i = 0; i < gts.size(); ++i)
    all.push_back({models.gpu(gts[i].obj_id), gts[i].R, gts[i].t, uint16_t(gts[i].obj_id), uint16_t(i + 1)});
  RenderOptions ro;
  ro.rgb = ro.depth = false;
  ro.xyz = true;
  ro.shading.unlit = true;
  Frame f = renderer.render(camera, all, ro);
  std::vector<InstancePixels> out(gts.size());
  for (size_t i = 0; i < gts.size(); ++i) out[i].obj_id = gts[i].obj_id;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (int y = 0; y < f.instance_id.rows; ++y)
    for (int x = 0; x < f.instance_id.cols; ++x) {
      const int inst = f.instance_id.at<uint16_t>(y, x);
      if (inst == 0) continue;
      InstancePixels& ip = out[inst - 1];
      const cv::Vec2b uv = f.uv.at<cv::Vec2b>(y, x);
      const cv::Vec3f p = f.xyz.at<cv::Vec3f>(y, x);
      ip.pixels.emplace_back(x, y);
      ip.uv.push_back(uv);
      ip.points.emplace_back(p[0], p[1], p[2]);
      const CorrespondenceModel* cm = models.correspondence(ip.obj_id);
      std::optional<Eigen::Vector3f> d = cm ? cm->decode(uv[0], uv[1], f.w.at<uint8_t>(y, x)) : std::nullopt;
      ip.decoded.push_back(d ? *d : Eigen::Vector3f(nan, nan, nan));
    }
  return out;
}

}  // namespace dpod::render
