#include "pipeline/bop_eval.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <stdexcept>

namespace fs = std::filesystem;

namespace dpod::render {

EvalTargets parse_eval_targets(const std::string& name) {
  if (name == "all") return EvalTargets::All;
  if (name == "bop19") return EvalTargets::Bop19;
  throw std::invalid_argument("targets must be bop19 or all, got '" + name + "'");
}

int EvalImage::evaluated_count() const {
  return int(std::count(evaluated.begin(), evaluated.end(), uint8_t(1)));
}

std::string EvalImage::mask_visib_path(size_t gt) const {
  char name[32];
  std::snprintf(name, sizeof name, "%06d_%06zu.png", im_id, gt);
  return (fs::path(scene_path) / "mask_visib" / name).string();
}

void check_split(const std::string& split) {
  if (split.empty() || split == "." || split == ".." || split.find('/') != std::string::npos ||
      split.find('\\') != std::string::npos)
    throw std::invalid_argument("a split is a folder name of the dataset (test, train_pbr, ...), got '" +
                                split + "'");
}

fs::path scene_path(const std::string& dataset, const std::string& split, int scene_id) {
  check_split(split);
  char sdir[16];
  std::snprintf(sdir, sizeof sdir, "%06d", scene_id);
  return fs::path(dataset) / split / sdir;
}

std::string image_path(const fs::path& scene, int im_id) {
  char name[32];
  for (const char* dir : {"rgb", "gray"})
    for (const char* ext : {".png", ".jpg", ".tif"}) {
      std::snprintf(name, sizeof name, "%06d%s", im_id, ext);
      const fs::path p = scene / dir / name;
      if (fs::exists(p)) return p.string();
    }
  std::snprintf(name, sizeof name, "%06d.png", im_id);
  return (scene / "rgb" / name).string();
}

std::vector<int> dataset_scenes(const std::string& dataset, const std::string& split) {
  check_split(split);
  const fs::path test = fs::path(dataset) / split;
  if (!fs::is_directory(test))
    throw std::runtime_error(dataset + ": no " + split + "/ folder (is this a BOP dataset" +
                             (split == kDefaultSplit ? "?)" : " with that split?)"));
  std::vector<int> ids;
  for (const auto& d : fs::directory_iterator(test)) {
    const std::string name = d.path().filename().string();
    if (d.is_directory() && !name.empty() && std::all_of(name.begin(), name.end(), ::isdigit))
      ids.push_back(std::stoi(name));
  }
  if (ids.empty()) throw std::runtime_error(test.string() + " has no scene folders");
  std::sort(ids.begin(), ids.end());
  return ids;
}

std::vector<EvalImage> load_eval_images(const std::string& dataset, int scene_id, const EvalSelection& sel) {
  const fs::path scene = scene_path(dataset, sel.split, scene_id);
  if (!fs::is_directory(scene)) throw std::runtime_error(scene.string() + ": no such scene");
  if (sel.targets == EvalTargets::Bop19 && sel.split != kDefaultSplit)
    throw std::invalid_argument("the bop19 targets list test images; the " + sel.split +
                                " split has none (use --targets all)");
  const auto gts = pose::read_scene_gt((scene / "scene_gt.json").string());
  const auto infos = pose::read_scene_gt_info((scene / "scene_gt_info.json").string());
  const auto cams = pose::read_scene_camera((scene / "scene_camera.json").string());
  const pose::CameraInfo camera = pose::read_camera((fs::path(dataset) / "camera.json").string());
  std::set<std::pair<int, int>> targets;  // (im_id, obj_id) of this scene
  if (sel.targets == EvalTargets::Bop19)
    for (const auto& t : pose::read_test_targets((fs::path(dataset) / "test_targets_bop19.json").string()))
      if (t.scene_id == scene_id) targets.insert({t.im_id, t.obj_id});

  std::vector<EvalImage> out;
  int skipped = 0;
  for (const auto& [im_id, list] : gts) {
    if (sel.max_images > 0 && int(out.size()) >= sel.max_images) break;
    const auto info = infos.find(im_id);
    if (info == infos.end() || info->second.size() != list.size())
      throw std::runtime_error((scene / "scene_gt_info.json").string() + ": image " + std::to_string(im_id) +
                               " does not match scene_gt.json");
    const auto cam = cams.find(im_id);
    if (cam == cams.end())
      throw std::runtime_error((scene / "scene_camera.json").string() + " has no entry for image " +
                               std::to_string(im_id));
    EvalImage im;
    im.scene_id = scene_id;
    im.im_id = im_id;
    im.K = cam->second.K;
    im.width = camera.width;
    im.height = camera.height;
    im.rgb_path = image_path(scene, im_id);
    im.scene_path = scene.string();
    im.gts = list;
    for (size_t i = 0; i < list.size(); ++i) {
      const double v = info->second[i].visib_fract;
      bool use = v >= sel.min_visib;
      if (sel.targets == EvalTargets::Bop19) use = use && targets.count({im_id, list[i].obj_id});
      im.visib_fract.push_back(v);
      const int* b = info->second[i].bbox_visib;  // -1s when nothing is visible: an empty rect
      im.bbox_visib.push_back(b[2] > 0 && b[3] > 0 ? cv::Rect(b[0], b[1], b[2], b[3]) : cv::Rect());
      im.evaluated.push_back(use);
    }
    if (im.evaluated_count() == 0) continue;
    if (skipped < sel.skip_images)
      ++skipped;
    else
      out.push_back(std::move(im));
  }
  return out;
}

std::map<int, pose::ObjectModel> load_eval_models(const std::string& dataset, const std::set<int>& obj_ids) {
  const auto infos = pose::read_models_info((fs::path(dataset) / "models" / "models_info.json").string());
  fs::path dir = fs::path(dataset) / "models_eval";
  if (!fs::is_directory(dir)) dir = fs::path(dataset) / "models";
  std::map<int, pose::ObjectModel> out;
  for (int id : obj_ids) {
    const auto info = infos.find(id);
    if (info == infos.end()) throw std::runtime_error("models_info.json has no object " + std::to_string(id));
    char name[32];
    std::snprintf(name, sizeof name, "obj_%06d.ply", id);
    out.emplace(id, pose::make_object_model(info->second, load_ply((dir / name).string()).positions));
  }
  return out;
}

CorrespondenceSource oracle_source(Renderer& renderer, ModelCache& models, OraclePoints points) {
  return [&renderer, &models, points](const EvalImage& image) {
    const Camera cam = Camera::from_K(image.K, image.width, image.height);
    const std::vector<InstancePixels> pix = oracle_correspondences(renderer, models, cam, image.gts);
    std::vector<pose::Correspondences> out(pix.size());
    for (size_t i = 0; i < pix.size(); ++i) {
      if (!image.evaluated[i]) continue;
      const InstancePixels& ip = pix[i];
      const std::vector<Eigen::Vector3f>& pts = points == OraclePoints::Decoded ? ip.decoded : ip.points;
      for (size_t k = 0; k < ip.pixels.size(); ++k)
        if (pts[k].allFinite())
          out[i].add(Eigen::Vector2f(float(ip.pixels[k].x), float(ip.pixels[k].y)), pts[k]);
    }
    return out;
  };
}

std::vector<pose::OracleInstance> eval_instances(const EvalImage& image,
                                                 std::vector<pose::Correspondences> correspondences) {
  if (correspondences.size() != image.gts.size())
    throw std::runtime_error("correspondence source returned " + std::to_string(correspondences.size()) +
                             " instances for " + std::to_string(image.gts.size()) +
                             " GT instances of image " + std::to_string(image.im_id));
  std::vector<pose::OracleInstance> out;
  for (size_t i = 0; i < image.gts.size(); ++i) {
    if (!image.evaluated[i]) continue;
    const pose::GtPose& g = image.gts[i];
    out.push_back({image.scene_id, image.im_id, g.obj_id, image.K, g.R, g.t, std::move(correspondences[i])});
  }
  return out;
}

std::vector<EvalImage> load_eval_set(const std::string& dataset, const std::vector<int>& scenes,
                                     const EvalSelection& selection) {
  std::vector<EvalImage> images;
  for (int s : scenes) {
    auto list = load_eval_images(dataset, s, selection);
    images.insert(images.end(), std::make_move_iterator(list.begin()), std::make_move_iterator(list.end()));
  }
  return images;
}

std::set<int> evaluated_objects(const std::vector<EvalImage>& images) {
  std::set<int> ids;
  for (const auto& im : images)
    for (size_t i = 0; i < im.gts.size(); ++i)
      if (im.evaluated[i]) ids.insert(im.gts[i].obj_id);
  return ids;
}

EvalInstances collect_eval_instances(const std::vector<EvalImage>& images, const CorrespondenceSource& source,
                                     const std::function<void(size_t, size_t)>& progress) {
  EvalInstances out;
  for (size_t k = 0; k < images.size(); ++k) {
    auto more = eval_instances(images[k], source(images[k]));
    out.instances.insert(out.instances.end(), std::make_move_iterator(more.begin()),
                         std::make_move_iterator(more.end()));
    out.image_of.resize(out.instances.size(), k);
    if (progress) progress(k + 1, out.instances.size());
  }
  return out;
}

}  // namespace dpod::render
