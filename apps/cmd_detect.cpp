// dpod detect: the trained detector on images (pipeline/detector.h): network forward on the device, argmax
// of the heads, decoding into instances and RANSAC-PnP. Prints per image and instance the pose (BOP
// convention: model to camera, mm) and the confidence (RANSAC inlier ratio), and the stage times. --json
// writes the same; --out writes per image an overlay (projected 3D boxes: detections blue, ground truth
// green when a BOP scene_gt.json sits beside the image folder) next to the ID mask and the (u, v) maps.
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "cli.h"
#include "detect_video.h"
#include "pipeline/detector.h"
#include "pipeline/refiner.h"
#include "pipeline/zoom.h"
#include "pose/bop_io.h"

using namespace dpod;
namespace fs = std::filesystem;

namespace {

bool is_image_name(const fs::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
  return ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".bmp" || ext == ".tif" || ext == ".tiff";
}

std::vector<fs::path> list_images(const std::string& arg) {
  if (!fs::exists(arg)) throw std::runtime_error("image not found: " + arg);
  if (!fs::is_directory(arg)) {
    if (!is_image_name(arg))
      throw std::runtime_error(arg + ": not an image file (expects .png, .jpg, .bmp or .tif)");
    return {fs::path(arg)};
  }
  std::vector<fs::path> out;
  for (const auto& e : fs::directory_iterator(arg))
    if (e.is_regular_file() && is_image_name(e.path())) out.push_back(e.path());
  if (out.empty()) throw std::runtime_error(arg + ": no images (.png, .jpg, .bmp, .tif) in the folder");
  std::sort(out.begin(), out.end());
  return out;
}

// Any 8- or 16-bit grey, BGR or BGRA image as CV_8UC3.
cv::Mat read_bgr(const fs::path& path) {
  const cv::Mat m = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  if (m.empty())
    throw std::runtime_error("cannot read image " + path.string() + " (corrupt or not an image)");
  cv::Mat m8;
  if (m.depth() == CV_8U)
    m8 = m;
  else if (m.depth() == CV_16U)
    m.convertTo(m8, CV_8U, 1.0 / 257);
  else
    throw std::runtime_error(path.string() +
                             ": unsupported pixel type (expects 8- or 16-bit colour or grey)");
  cv::Mat bgr;
  if (m8.channels() == 3)
    bgr = m8;
  else if (m8.channels() == 1)
    cv::cvtColor(m8, bgr, cv::COLOR_GRAY2BGR);
  else if (m8.channels() == 4)
    cv::cvtColor(m8, bgr, cv::COLOR_BGRA2BGR);
  else
    throw std::runtime_error(path.string() + ": " + std::to_string(m8.channels()) +
                             " channels (expects 1, 3 or 4)");
  return bgr;
}

// BOP ground truth beside the image folder (SCENE/rgb/IM.png -> SCENE/scene_gt.json), by im_id; empty when
// there is none.
std::map<int, std::vector<pose::GtPose>> ground_truth_for(const fs::path& image) {
  const fs::path gt = image.parent_path().parent_path() / "scene_gt.json";
  if (!fs::is_regular_file(gt)) return {};
  try {
    return pose::read_scene_gt(gt.string());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "detect: ignoring %s: %s\n", gt.string().c_str(), e.what());
    return {};
  }
}

int image_id(const fs::path& p) {
  const std::string s = p.stem().string();
  if (s.empty() || !std::all_of(s.begin(), s.end(), ::isdigit)) return -1;
  return std::stoi(s);
}

nlohmann::json pose_json(const pose::Detection& d, const render::ModelObject* o) {
  std::vector<double> R, t;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R.push_back(d.R(r, c));
  for (int r = 0; r < 3; ++r) t.push_back(d.t(r));
  return {{"obj_id", d.obj_id},
          {"class_id", d.class_id},
          {"name", o ? o->name : ""},
          {"cam_R_m2c", R},
          {"cam_t_m2c", t},
          {"confidence", d.confidence},
          {"inliers", d.inliers},
          {"correspondences", d.correspondences},
          {"bbox", {d.bbox.x, d.bbox.y, d.bbox.width, d.bbox.height}},
          {"pnp_ms", d.ms}};
}

// The command's options, checked.
struct DetectSettings {
  std::string model_path, image_arg, video, camera_path, out_dir, json_path;
  std::string zoom_path;  // --zoom MODEL: the zoom stage (pipeline/zoom.h)
  render::DetectorOptions detector;
  bool threshold_given = false;
  int refine = 0;  // refiner iterations (0: none)
  std::string refiner_path, models;
  bool probe = true, rot_refit = true;
  render::TrackOptions track;
  long max_frames = 0;
};

DetectSettings parse_settings(const cli::Args& a) {
  a.allow_only({"model", "image", "video", "camera", "out", "json", "ransac-iters", "threshold", "min-region",
                "device", "refine", "refiner", "models", "probe", "rot-refit", "track", "track-confidence",
                "max-frames", "zoom"},
               {"track"});
  DetectSettings s;
  s.refine = int(a.integer("refine", 0));
  if (s.refine < 0 || s.refine > 10) throw cli::UsageError("--refine expects 0..10 iterations");
  s.refiner_path = a.str("refiner"), s.models = a.str("models");
  if (s.refine > 0 && s.refiner_path.empty()) throw cli::UsageError("--refine needs --refiner MODEL");
  if (a.has("video") == a.has("image"))
    throw cli::UsageError("give one of --image FILE|DIR and --video FILE|DEVICE");
  s.video = a.has("video") ? a.required("video") : "";
  if (a.has("track") && s.video.empty()) throw cli::UsageError("--track is for --video");
  if (a.has("track") && s.refine == 0) throw cli::UsageError("--track needs --refine N --refiner MODEL");
  s.model_path = a.required("model"), s.image_arg = s.video.empty() ? a.required("image") : "";
  s.camera_path = a.required("camera");
  s.zoom_path = a.str("zoom");
  if (a.has("zoom") && s.zoom_path.empty()) throw cli::UsageError("--zoom expects a zoom model (dpod train --fill)");
  if (a.has("zoom") && !s.video.empty()) throw cli::UsageError("--zoom is for --image");
  s.out_dir = a.str("out"), s.json_path = a.str("json");
  if (a.has("out") && s.out_dir.empty())
    throw cli::UsageError("--out expects a folder (a video file with --video)");
  if (a.has("json") && s.json_path.empty()) throw cli::UsageError("--json expects a file name");
  render::DetectorOptions& opt = s.detector;
  opt.ransac.iterations = int(a.integer("ransac-iters", opt.ransac.iterations));
  opt.ransac.threshold_px = a.number("threshold", opt.ransac.threshold_px);
  s.threshold_given = a.has("threshold");
  if (!s.threshold_given) opt.threshold_head_px = 1;  // one head pixel, in the image's pixels
  opt.min_region_px = int(a.integer("min-region", opt.min_region_px));
  if (opt.ransac.iterations < 1) throw cli::UsageError("--ransac-iters must be >= 1");
  if (!(opt.ransac.threshold_px > 0)) throw cli::UsageError("--threshold must be > 0");
  if (opt.min_region_px < 1) throw cli::UsageError("--min-region must be >= 1");
  s.probe = cli::refiner_probe(a), s.rot_refit = cli::rotation_refit(a);
  s.track.track = a.has("track");
  s.track.iterations = s.refine;
  s.track.min_confidence = a.number("track-confidence", s.track.min_confidence);
  if (!(s.track.min_confidence >= 0 && s.track.min_confidence <= 1))
    throw cli::UsageError("--track-confidence expects 0..1");
  s.max_frames = a.integer("max-frames", 0);
  if (s.max_frames < 0) throw cli::UsageError("--max-frames expects N >= 0");
  return s;
}

// An image of the camera's size, or the reason it is not one.
cv::Mat read_camera_image(const fs::path& path, const pose::CameraInfo& camera,
                          const std::string& camera_path) {
  cv::Mat bgr = read_bgr(path);
  if (bgr.cols != camera.width || bgr.rows != camera.height)
    throw std::runtime_error(path.string() + " is " + std::to_string(bgr.cols) + "x" +
                             std::to_string(bgr.rows) + " but " + camera_path + " describes " +
                             std::to_string(camera.width) + "x" + std::to_string(camera.height) + " images");
  return bgr;
}

// One image: detection (and refinement), its lines on stdout, its JSON entry and its overlay.
nlohmann::json detect_image(const DetectSettings& s, const fs::path& path, const cv::Mat& bgr,
                            const pose::CameraInfo& camera, render::Detector& det, render::ZoomStage* zoom,
                            render::LoadedRefiner* refiner, render::StageTimes& sum, size_t& detections) {
  render::DetectionResult r = det.detect(bgr, camera.K);
  std::vector<cv::Mat> crops;  // with --out, each zoom crop's overlay
  if (zoom) zoom->apply(bgr, camera.K, r, s.out_dir.empty() ? nullptr : &crops);
  double refine_ms = 0;
  if (refiner) refine_ms = refiner->refine(bgr, camera.K, r, s.refine);
  const auto& t = r.times;
  sum.upload += t.upload, sum.network += t.network, sum.decode += t.decode, sum.pnp += t.pnp;
  detections += r.instances.size();
  std::printf("%s: %zu detections (%d regions); upload %.1f ms, network %.1f ms, decode %.1f ms, PnP %.1f ms",
              path.string().c_str(), r.instances.size(), r.regions, t.upload, t.network, t.decode, t.pnp);
  if (refiner) std::printf(", refine (%d it.) %.1f ms", s.refine, refine_ms);
  std::printf("\n");
  nlohmann::json ij = {{"image", path.string()},
                       {"im_id", image_id(path)},
                       {"times_ms",
                        {{"upload", t.upload},
                         {"network", t.network},
                         {"decode", t.decode},
                         {"pnp", t.pnp},
                         {"refine", refine_ms}}},
                       {"detections", nlohmann::json::array()}};
  for (const auto& d : r.instances) {
    const pose::Detection& p = d.pose;
    const render::ModelObject* o = det.model().by_class(p.class_id);
    std::printf(
        "  obj %2d %-14.14s conf %.3f (%d/%d)  R [%.4f %.4f %.4f; %.4f %.4f %.4f; %.4f %.4f %.4f]  t [%.1f "
        "%.1f %.1f]\n",
        p.obj_id, o ? o->name.c_str() : "?", p.confidence, p.inliers, p.correspondences, p.R(0, 0), p.R(0, 1),
        p.R(0, 2), p.R(1, 0), p.R(1, 1), p.R(1, 2), p.R(2, 0), p.R(2, 1), p.R(2, 2), p.t(0), p.t(1), p.t(2));
    ij["detections"].push_back(pose_json(p, o));
  }
  if (!s.out_dir.empty()) {
    const auto gt = ground_truth_for(path);
    const auto it = gt.find(image_id(path));
    const cv::Mat vis =
        render::detection_overlay(bgr, r, det.model(), camera.K, it == gt.end() ? nullptr : &it->second);
    const fs::path file = fs::path(s.out_dir) / (path.stem().string() + "_detect.png");
    if (!cv::imwrite(file.string(), vis)) throw std::runtime_error("cannot write " + file.string());
    for (size_t k = 0; k < crops.size(); ++k) {
      const fs::path c = fs::path(s.out_dir) / (path.stem().string() + "_zoom" + std::to_string(k) + ".png");
      if (!cv::imwrite(c.string(), crops[k])) throw std::runtime_error("cannot write " + c.string());
    }
  }
  return ij;
}

// Every image of --image. In a folder, an image that cannot be read or has another size than the camera's is
// skipped with a message (and listed in the JSON) so that one bad file does not lose the rest; the exit
// status is then 1. A single --image FILE fails at once.
int detect_images(const DetectSettings& s, const std::vector<fs::path>& images,
                  const pose::CameraInfo& camera, render::Detector& det, render::ZoomStage* zoom,
                  render::LoadedRefiner* refiner) {
  if (!s.out_dir.empty()) fs::create_directories(s.out_dir);
  nlohmann::json out = {
      {"model", s.model_path}, {"camera", s.camera_path}, {"images", nlohmann::json::array()}};
  nlohmann::json skipped = nlohmann::json::array();
  render::StageTimes sum;
  size_t detections = 0, processed = 0;
  for (const fs::path& path : images) {
    cv::Mat bgr;
    try {
      bgr = read_camera_image(path, camera, s.camera_path);
    } catch (const std::runtime_error& e) {
      if (images.size() == 1) throw;
      std::fprintf(stderr, "dpod detect: skipped: %s\n", e.what());
      skipped.push_back({{"image", path.string()}, {"error", e.what()}});
      continue;
    }
    ++processed;
    out["images"].push_back(detect_image(s, path, bgr, camera, det, zoom, refiner, sum, detections));
  }
  const double n = double(std::max<size_t>(processed, 1));
  std::printf(
      "%zu images, %zu detections; mean per image: upload %.1f ms, network %.1f ms, decode %.1f ms, "
      "PnP %.1f ms, total %.1f ms\n",
      processed, detections, sum.upload / n, sum.network / n, sum.decode / n, sum.pnp / n, sum.total() / n);
  if (!s.out_dir.empty()) std::printf("wrote %zu overlays to %s\n", processed, s.out_dir.c_str());
  if (!s.json_path.empty()) {
    out["mean_times_ms"] = {{"upload", sum.upload / n},
                            {"network", sum.network / n},
                            {"decode", sum.decode / n},
                            {"pnp", sum.pnp / n}};
    out["skipped"] = skipped;
    std::ofstream f(s.json_path);
    if (!(f << out.dump(2) << "\n") || !f.flush()) throw std::runtime_error("cannot write " + s.json_path);
    std::printf("wrote %s\n", s.json_path.c_str());
  }
  if (!skipped.empty()) {
    std::fprintf(stderr, "dpod detect: %zu of %zu images skipped (listed above)\n", skipped.size(),
                 images.size());
    return 1;
  }
  return 0;
}

int run_detect(const cli::Args& a) {
  const DetectSettings s = parse_settings(a);
  // A missing image is named before the model loads.
  const std::vector<fs::path> images = s.video.empty() ? list_images(s.image_arg) : std::vector<fs::path>{};
  if (!fs::is_regular_file(s.camera_path))
    throw std::runtime_error("camera file not found: " + s.camera_path);
  const pose::CameraInfo camera = pose::read_camera(s.camera_path);
  const render::DetectorModel model = render::load_model_file(s.model_path);
  vk::Device dev(a.str("device"));
  render::Detector det(dev, model, s.detector);
  std::unique_ptr<render::DetectorModel> zoom_model;
  std::unique_ptr<render::ZoomStage> zoom;
  if (!s.zoom_path.empty()) {
    zoom_model = std::make_unique<render::DetectorModel>(render::load_model_file(s.zoom_path));
    try {
      zoom = std::make_unique<render::ZoomStage>(dev, *zoom_model, s.detector);
    } catch (const std::runtime_error& e) {
      throw std::runtime_error(s.zoom_path + ": " + e.what());
    }
  }
  // The refiner (render and compare) on every detection of an object it knows, --refine iterations.
  std::unique_ptr<render::LoadedRefiner> refiner;
  if (s.refine > 0) {
    refiner = std::make_unique<render::LoadedRefiner>(dev, s.refiner_path, s.models);
    refiner->refiner.set_bias_probe(s.probe);
    refiner->refiner.set_rotation_refit(s.rot_refit);
  }
  if (!s.video.empty()) {
    detect_video::Setup v{s.video,
                          camera,
                          s.camera_path,
                          s.json_path,
                          s.out_dir,
                          det,
                          refiner ? &refiner->refiner : nullptr,
                          refiner ? &refiner->model : nullptr};
    v.track = s.track;
    v.max_frames = s.max_frames;
    return detect_video::run(v);
  }
  const double threshold =
      s.threshold_given ? s.detector.ransac.threshold_px : det.head_pixel_px({camera.width, camera.height});
  std::printf("model %s: %zu objects, input %dx%d, heads %dx%d; RANSAC %d iterations, %.2f px%s\n",
              s.model_path.c_str(), model.objects.size(), det.input_width(), det.input_height(),
              det.input_width() / det.stride(), det.input_height() / det.stride(),
              s.detector.ransac.iterations, threshold, s.threshold_given ? "" : " (one head pixel)");
  if (zoom)
    std::printf("zoom %s: crops %dx%d around each detection, box side x %.2f\n", s.zoom_path.c_str(),
                zoom->detector().input_width(), zoom->detector().input_height(), zoom->context());
  return detect_images(s, images, camera, det, zoom.get(), refiner.get());
}

}  // namespace

DPOD_COMMAND(
    "detect",
    "--model MODEL --image FILE|DIR | --video FILE|DEVICE [--track] [--max-frames N] --camera camera.json "
    "[--out DIR|VIDEO.mp4] [--json FILE] [--ransac-iters N] "
    "[--threshold PX] [--min-region PX] [--zoom ZOOM_MODEL] [--refine N --refiner MODEL [--models DIR] "
    "[--probe on|off] [--rot-refit on|off]] "
    "[--device D]",
    "Poses of the objects in images with a trained DPOD model (BOP convention, confidence = RANSAC "
    "inlier ratio); --out writes overlays with the projected 3D boxes (blue; green: ground truth from "
    "a scene_gt.json beside the image folder) next to the ID mask and the (u, v) maps; --refine N refines "
    "each pose with a trained refiner (N iterations); --threshold (RANSAC inlier reprojection error in "
    "the image's pixels) defaults to one pixel of the network's heads; --video reads frames with OpenCV "
    "(a file, a camera index or /dev/videoN) and writes one JSON line per frame, --out an overlay video, "
    "and --track starts each frame's refiner from the previous frame's pose (confidence >= "
    "--track-confidence, default 0.3); --zoom re-detects each detection in a crop around it with a zoom "
    "model (dpod train --fill) before refinement (--out then also writes each crop's overlay, "
    "NAME_zoomK.png)",
    run_detect);
