// Rendering BOP scenes: a cache of the dataset's object models on the device, BOP's scene_gt_info
// (bbox_obj, bbox_visib, px_count_*, visib_fract, masks) computed by rendering, and per-instance oracle
// correspondences (which pixels show a GT instance, their (u, v) classes and model points).
#pragma once
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "pose/bop_io.h"
#include "renderer/correspondence.h"
#include "renderer/renderer.h"

namespace dpod::render {

// Loads models/obj_{id:06d}.ply on first use and keeps the mesh, its correspondence model (when a
// projection is given) and the uploaded GpuMesh (of the correspondence mesh, so the uv output is filled).
class ModelCache {
 public:
  ModelCache(Renderer& renderer, std::string models_dir, std::optional<Projection> projection = std::nullopt);
  ModelCache(Renderer& renderer, std::string models_dir, const CorrespondenceOptions& correspondence);
  const Mesh& mesh(int obj_id);
  std::shared_ptr<const GpuMesh> gpu(int obj_id);
  const CorrespondenceModel* correspondence(int obj_id);  // nullptr without a projection
  std::string path(int obj_id) const;

 private:
  struct Entry {
    Mesh mesh;
    std::optional<CorrespondenceModel> corr;
    std::shared_ptr<const GpuMesh> gpu;
  };
  Entry& get(int obj_id);
  Renderer& renderer_;
  std::string dir_;
  std::optional<CorrespondenceOptions> options_;
  std::map<int, Entry> entries_;
};

// One GT instance's scene_gt_info entry, computed the BOP toolkit way (calc_gt_info.py): the object alone
// on a canvas three times the image (so the silhouette's truncated part counts), px_count_all and bbox_obj
// from that; the visible part with occlusion by the other GT objects of the image (there being no real
// depth here: unmodelled occluders such as LM-O's benchvise are not seen); bboxes [x, y, w, h] with
// w = x_max - x_min as in bop_toolkit's calc_2d_bbox; both bboxes [-1, -1, -1, -1] when nothing is visible.
struct GtInfoEntry {
  int bbox_obj[4] = {-1, -1, -1, -1};
  int bbox_visib[4] = {-1, -1, -1, -1};
  int px_count_all = 0;
  int px_count_valid = 0;  // BOP: pixels with a real depth measurement; here: the silhouette inside the image
  int px_count_visib = 0;
  double visib_fract = 0;
  int bbox_full[4] = {-1, -1, -1, -1};  // bbox of the whole silhouette even when nothing is visible
  cv::Mat mask, mask_visib;             // CV_8U 0/255, image size (when requested)
};

struct GtInfoOptions {
  bool masks = false;
  // BOP's renderers put pixel centres at (i + 0.5, j + 0.5); true reproduces that (the dataset's values).
  bool bop_pixel_centres = true;
};

std::vector<GtInfoEntry> compute_gt_info(Renderer& renderer, ModelCache& models, const Camera& camera,
                                         const std::vector<pose::GtPose>& gts,
                                         const GtInfoOptions& options = {});

// Oracle correspondences for one image: for each GT instance (in scene_gt order), the pixels where it is
// visible (occlusion among the GT objects), the (u, v) classes rendered there, the exact model point there
// and the model point the correspondence table decodes from (u, v) (what a perfect network would yield).
struct InstancePixels {
  int obj_id = 0;
  std::vector<cv::Point> pixels;
  std::vector<cv::Vec2b> uv;
  std::vector<Eigen::Vector3f> points;  // exact (xyz attachment), model frame, mm
  std::vector<Eigen::Vector3f>
      decoded;  // table lookup of uv; NaN where the cell is invalid (never, in practice)
};
std::vector<InstancePixels> oracle_correspondences(Renderer& renderer, ModelCache& models,
                                                   const Camera& camera,
                                                   const std::vector<pose::GtPose>& gts);

}  // namespace dpod::render
