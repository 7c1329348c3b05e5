// dpod gt-info: recomputes BOP's scene_gt_info.json for one scene by rendering the GT poses (see
// renderer/bop_scene.h for the exact semantics), optionally writes mask/ and mask_visib/ PNGs, and compares
// with the dataset's own scene_gt_info.json when there is one.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <optional>

#include "cli.h"
#include "pipeline/bop_eval.h"
#include "pose/bop_io.h"
#include "renderer/bop_scene.h"
#include "train_loop.h"

namespace fs = std::filesystem;
using namespace dpod;

namespace {

std::string entry_json(const render::GtInfoEntry& e) {
  nlohmann::ordered_json j;
  j["bbox_obj"] = {e.bbox_obj[0], e.bbox_obj[1], e.bbox_obj[2], e.bbox_obj[3]};
  j["bbox_visib"] = {e.bbox_visib[0], e.bbox_visib[1], e.bbox_visib[2], e.bbox_visib[3]};
  j["px_count_all"] = e.px_count_all;
  j["px_count_valid"] = e.px_count_valid;
  j["px_count_visib"] = e.px_count_visib;
  j["visib_fract"] = e.visib_fract;
  return j.dump();
}

struct Case {
  int im_id, gt_idx, obj_id;
  int ours_px, bop_px;
  double px_rel;      // relative px_count_all difference
  int side_px;        // worst bbox side difference
  bool visib_agrees;  // px_count_visib within 2%: informational, BOP used the real depth
  bool fract_agrees;  // visib_fract within 0.1
};

// How entry (ours) compares with BOP's r; nullopt where BOP has no valid bbox.
std::optional<Case> compare(int im_id, int gt_idx, int obj_id, const render::GtInfoEntry& e,
                            const pose::GtInfo& r) {
  if (r.bbox_obj[0] == -1 && r.bbox_obj[1] == -1 && r.bbox_obj[2] == -1 && r.bbox_obj[3] == -1)
    return std::nullopt;
  const int* b = e.bbox_full;
  const int side = std::max({std::abs(b[0] - r.bbox_obj[0]), std::abs(b[1] - r.bbox_obj[1]),
                             std::abs(b[0] + b[2] - r.bbox_obj[0] - r.bbox_obj[2]),
                             std::abs(b[1] + b[3] - r.bbox_obj[1] - r.bbox_obj[3])});
  const double rel = std::abs(e.px_count_all - r.px_count_all) / std::max(1.0, double(r.px_count_all));
  const bool visib = std::abs(e.px_count_visib - r.px_count_visib) <= 0.02 * r.px_count_visib;
  const bool fract = std::abs(e.visib_fract - r.visib_fract) <= 0.1;
  return Case{im_id, gt_idx, obj_id, e.px_count_all, r.px_count_all, rel, side, visib, fract};
}

void print_agreement(std::vector<Case> cases, const fs::path& ref_path, const std::string& centres) {
  size_t agree = 0, px_ok = 0, bbox_ok = 0, visib_ok = 0, fract_ok = 0;
  for (const auto& c : cases) {
    const bool p = c.px_rel <= 0.02, b = c.side_px <= 2;
    px_ok += p, bbox_ok += b, agree += p && b;
    visib_ok += c.visib_agrees, fract_ok += c.fract_agrees;
  }
  const double n = double(cases.size());
  std::printf("agreement with %s (%zu instances with a valid BOP bbox, pixel centres: %s):\n",
              ref_path.string().c_str(), cases.size(), centres.c_str());
  std::printf("  px_count_all within 2%% and every bbox_obj side within 2 px: %.2f%% (%zu)\n",
              100 * agree / n, agree);
  std::printf("  px_count_all within 2%%: %.2f%%   bbox_obj sides within 2 px: %.2f%%\n", 100 * px_ok / n,
              100 * bbox_ok / n);
  std::printf(
      "  px_count_visib within 2%%: %.2f%% (informational: BOP's visibility used the real depth, which also "
      "sees occluders without a model, e.g. LM-O's benchvise, and drops pixels without depth)\n",
      100 * visib_ok / n);
  std::printf("  visib_fract within 0.1: %.2f%% (informational)\n", 100 * fract_ok / n);
  std::vector<double> rels;
  for (const auto& c : cases) rels.push_back(c.px_rel);
  std::sort(rels.begin(), rels.end());
  std::printf("  px_count_all relative difference: median %.3f%%, 95th percentile %.3f%%, max %.3f%%\n",
              100 * rels[rels.size() / 2], 100 * rels[size_t(0.95 * (rels.size() - 1))], 100 * rels.back());
  std::sort(cases.begin(), cases.end(), [](const Case& x, const Case& y) {
    return std::max(x.px_rel / 0.02, x.side_px / 2.0) > std::max(y.px_rel / 0.02, y.side_px / 2.0);
  });
  std::printf("  worst cases:\n");
  for (size_t i = 0; i < std::min<size_t>(5, cases.size()); ++i) {
    const Case& c = cases[i];
    std::printf("    im %d gt %d obj %d: px_count_all %d vs %d (%.2f%%), bbox side off by %d px\n", c.im_id,
                c.gt_idx, c.obj_id, c.ours_px, c.bop_px, 100 * c.px_rel, c.side_px);
  }
}

void write_masks(const fs::path& out_dir, int im_id, size_t i, const render::GtInfoEntry& e) {
  char name[32];
  std::snprintf(name, sizeof name, "%06d_%06zu.png", im_id, i);
  cv::imwrite((out_dir / "mask" / name).string(), e.mask);
  cv::imwrite((out_dir / "mask_visib" / name).string(), e.mask_visib);
}

// The command's options, checked.
struct GtInfoSettings {
  std::string dataset, split;
  int scene = 0;
  std::string centres;  // --pixel-centres bop|opencv
  bool masks = false;   // --masks: mask/ and mask_visib/ PNGs beside --out
  std::string out;      // --out FILE: the scene_gt_info.json written ("": none)
};

GtInfoSettings parse_settings(const cli::Args& a) {
  a.allow_only({"dataset", "split", "scene", "out", "pixel-centres", "device"}, {"masks"});
  GtInfoSettings s;
  s.dataset = a.required("dataset");
  s.split = train_loop::split_option(a);
  s.scene = int(a.integer("scene", -1) >= 0 ? a.integer("scene", -1)
                                            : render::dataset_scenes(s.dataset, s.split).front());
  s.centres = a.str("pixel-centres", "bop");
  if (s.centres != "bop" && s.centres != "opencv")
    throw cli::UsageError("--pixel-centres expects bop or opencv, got '" + s.centres + "'");
  s.masks = a.has("masks");
  s.out = a.str("out");
  if (s.masks && s.out.empty()) throw cli::UsageError("--masks writes next to --out FILE; give --out");
  return s;
}

// The scene's GT poses and cameras, and BOP's scene_gt_info.json when there is one.
struct Scene {
  std::map<int, std::vector<pose::GtPose>> gts;
  std::map<int, pose::SceneCamera> cams;
  pose::CameraInfo cam_info;
  fs::path ref_path;
  std::map<int, std::vector<pose::GtInfo>> reference;
};

Scene read_scene(const GtInfoSettings& s) {
  Scene sc;
  const fs::path scene_dir = render::scene_path(s.dataset, s.split, s.scene);
  sc.gts = pose::read_scene_gt((scene_dir / "scene_gt.json").string());
  sc.cams = pose::read_scene_camera((scene_dir / "scene_camera.json").string());
  sc.cam_info = pose::read_camera((fs::path(s.dataset) / "camera.json").string());
  sc.ref_path = scene_dir / "scene_gt_info.json";
  if (fs::exists(sc.ref_path)) sc.reference = pose::read_scene_gt_info(sc.ref_path.string());
  return sc;
}

// What the rendering gives: the JSON text, the comparisons with BOP's entries and the counts.
struct GtInfoResult {
  std::string text = "{\n";
  std::vector<Case> cases;
  size_t done = 0, instances = 0;
};

// Every image's entries rendered from its GT poses (and its masks written to `out_dir`), with a progress
// line on stderr.
GtInfoResult render_scene(render::Renderer& renderer, render::ModelCache& models, const Scene& sc,
                          const GtInfoSettings& s, const fs::path& out_dir) {
  render::GtInfoOptions opt;
  opt.masks = s.masks;
  opt.bop_pixel_centres = s.centres == "bop";
  GtInfoResult r;
  const auto t0 = std::chrono::steady_clock::now();
  for (const auto& [im_id, list] : sc.gts) {
    auto cit = sc.cams.find(im_id);
    if (cit == sc.cams.end())
      throw std::runtime_error("scene_camera.json has no entry for image " + std::to_string(im_id));
    const render::Camera cam = render::Camera::from_K(cit->second.K, sc.cam_info.width, sc.cam_info.height);
    const auto entries = render::compute_gt_info(renderer, models, cam, list, opt);
    const auto rit = sc.reference.find(im_id);
    r.text += (r.done ? ",\n  \"" : "  \"") + std::to_string(im_id) + "\": [";
    for (size_t i = 0; i < entries.size(); ++i) {
      r.text += (i ? ", " : "") + entry_json(entries[i]);
      if (s.masks) write_masks(out_dir, im_id, i, entries[i]);
      if (rit != sc.reference.end() && i < rit->second.size())
        if (auto c = compare(im_id, int(i), list[i].obj_id, entries[i], rit->second[i]))
          r.cases.push_back(*c);
    }
    r.text += "]";
    ++r.done, r.instances += entries.size();
    const double sec = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::fprintf(stderr, "\rgt-info scene %d: image %zu/%zu, %zu instances, %.1f s", s.scene, r.done,
                 sc.gts.size(), r.instances, sec);
    std::fflush(stderr);
  }
  std::fprintf(stderr, "\n");
  r.text += "\n}\n";
  return r;
}

int run_gt_info(const cli::Args& a) {
  const GtInfoSettings s = parse_settings(a);
  const Scene sc = read_scene(s);
  const fs::path out_dir = s.out.empty() ? fs::path() : fs::path(s.out).parent_path();
  if (!out_dir.empty()) fs::create_directories(out_dir);
  std::ofstream out_file;
  if (!s.out.empty()) {
    out_file.open(s.out);  // opened now, so a bad path fails before the rendering
    if (!out_file) throw std::runtime_error("cannot write " + s.out);
  }
  if (s.masks) fs::create_directories(out_dir / "mask"), fs::create_directories(out_dir / "mask_visib");

  vk::Device dev(a.str("device"));
  render::Renderer renderer(dev);
  render::ModelCache models(renderer, (fs::path(s.dataset) / "models").string());
  const GtInfoResult r = render_scene(renderer, models, sc, s, out_dir);
  if (!s.out.empty()) {
    if (!(out_file << r.text) || !(out_file.flush())) throw std::runtime_error("cannot write " + s.out);
    std::printf("wrote %s (%zu images, %zu instances)%s\n", s.out.c_str(), r.done, r.instances,
                s.masks ? " and mask/, mask_visib/" : "");
  }
  if (r.cases.empty()) {
    std::printf("no reference scene_gt_info.json to compare with\n");
    return 0;
  }
  print_agreement(r.cases, sc.ref_path, s.centres);
  return 0;
}

}  // namespace

DPOD_COMMAND("gt-info",
             "--dataset DIR [--split test] [--scene N] [--out FILE] [--masks] [--pixel-centres bop|opencv] "
             "[--device D]",
             "Render BOP's scene_gt_info.json (and masks) from the GT poses and compare with the dataset's",
             run_gt_info);
