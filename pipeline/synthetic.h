// Online synthetic training data for DPOD (Zakharov et al. 2019, sec. 3.4): objects rendered from random
// viewpoints on the upper hemisphere with random lights, pasted over random backgrounds, then colour
// jitter and noise. Everything a batch consists of stays on the device; the host only samples the scene
// parameters (poses, lights, jitter) from a seeded engine, so a seed fixes a batch bit for bit.
//
// Pipeline per batch (see synthetic.cpp):
//   host   sample objects, poses, lights, jitter per image (std::mt19937_64, raw outputs only, so no
//          implementation-defined std:: distribution enters the sequence)
//   device one render pass per image (all its objects, the depth buffer resolving mutual occlusion)
//   device backgrounds: procedural (shaders/synth_background.comp) or crops of --backgrounds images
//          (decoded and cropped on the host with OpenCV, uploaded)
//   device composite + jitter + Gaussian noise over the whole batch (shaders/synth_composite.comp)
#pragma once
#include <Eigen/Core>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "renderer/correspondence.h"
#include "renderer/renderer.h"
#include "pipeline/synth_augment.h"

namespace dpod::render {

// One object class the generator may draw.
struct SynthObject {
  std::shared_ptr<const GpuMesh> mesh;  // uploaded correspondence mesh (so the renderer fills uv)
  uint16_t class_id = 0;                // mask value: 1..255; 0 = take index in the list + 1
  Eigen::Vector3f centre = Eigen::Vector3f::Zero();  // bbox centre of the model (mm): the look-at point
  float radius = 0;  // mm, bounding sphere about `centre`: keeps the projection inside the image
  // Model-frame transforms that leave the object's look unchanged (BOP's symmetries_discrete, without the
  // identity), for SynthConfig::canonical_symmetries.
  std::vector<Eigen::Matrix4d> symmetries;
};
// From a correspondence model: uploads its mesh and takes centre and radius from its bounding box.
SynthObject make_synth_object(Renderer& renderer, const CorrespondenceModel& model, uint16_t class_id);
// The distractors SynthConfig::max_distractors draws from: `count` procedural shapes
// (build_distractors), uploaded, class 0.
std::vector<SynthObject> make_distractors(Renderer& renderer, int count = 16, uint32_t seed = 0xD157AC7u);

// LineMOD's K (640x480) scaled to a view view_scale times width x height, for the window of width x height
// at the view's centre (SynthConfig::K): objects appear view_scale times larger than with the default K.
Eigen::Matrix3d linemod_window_K(int width, int height, double view_scale);

struct SynthConfig {
  int width = 320, height = 240;
  // Camera intrinsics; nullopt = LineMOD's K (640x480) scaled to width x height, so the field of view and
  // thus the object sizes at a given distance stay those of the real data at this resolution.
  std::optional<Eigen::Matrix3d> K;
  int min_objects = 1, max_objects = 4;           // per image, distinct classes (capped at the class count)
  float min_distance = 450, max_distance = 1100;  // mm, camera to object centre
  float min_inplane_deg = -30, max_inplane_deg = 30;  // rotation about the optical axis
  float min_elevation_deg = 0;                        // 0 = whole upper hemisphere, 90 = top only
  // Clutter without burying objects (the demo's scenes): object centres at least this fraction of the sum
  // of their projected bounding radii apart, by rejection (up to 64 tries each, then the try farthest from
  // the others stands).
  // 0 = independent positions, any occlusion (training).
  float min_separation = 0;
  // Distractors per image, 0..max_distractors (uniform): shapes that are none of the objects
  // (make_distractors), in random orientations at the objects' distances, anywhere in the image, rendered as
  // background (class 0; they occlude objects and are occluded). Procedural backgrounds are flat, so without
  // them the only shaded 3D things in an image are the objects. 0 = none (and no draw from the engine for
  // them).
  int max_distractors = 0;
  std::string backgrounds;     // folders of images (searched recursively), comma-separated; empty = procedural
  int background_shapes = 40;  // procedural: shapes per background (<= 64)
  // Lighting: 1..max_lights point lights at 1-3 m around the scene, colours near white.
  int max_lights = 3;
  float min_ambient = 0.1f, max_ambient = 0.5f;
  // Jitter ranges (uniform per image). brightness: multiply by 1 + U(-b, b); contrast: about 0.5 with factor
  // 1 + U(-c, c); saturation: blend with the pixel's luma, factor 1 + U(-s, s); noise: Gaussian with sigma
  // U(0, noise) in [0, 1] units, independent per pixel and channel. All zero = no jitter.
  float brightness = 0.25f, contrast = 0.25f, saturation = 0.3f, noise = 0.03f;
  // Real occluders (pipeline/synth_augment: OccluderLibrary of this folder, e.g. COCO's images/ and labels/):
  // 0..max_occluders instances per image, each over one of the image's objects (its size 0.5-1.5 times the
  // object's projected diameter, its centre within the object's radius), background in the targets.
  std::string occluders;
  int max_occluders = 0;
  // Whole-image augmentations after the composite, on the host (synth_augment: apply_augment): scale by
  // 1 + U(-s, s) and shift by U(-s/2, s/2) of each side (targets alike); hue rotation by U(-h, h) turns;
  // with probability blur a Gaussian blur of sigma U(0.3, 1.5) px; with probability motion_blur a linear
  // motion blur of 3-9 px at a random angle. All zero (and no occluders) = none, and no draws for them.
  float scale_jitter = 0, hue = 0, blur = 0, motion_blur = 0;
  // Object crops (the zoom stage's training images, pipeline/zoom.h): max_fill > 0 sizes every object by
  // its bounding sphere's diameter, U(min_fill, max_fill) of the image's shorter side, instead of by the
  // distance range (the distance follows from K); the first object sits at the image centre (+- 10% of each
  // side), the others anywhere, cut by the frame as in a crop of a photograph; distractors at 0.7-1.4 times
  // the first object's distance. K is then crop_K(width, height) unless given.
  float min_fill = 0, max_fill = 0;
  // Symmetric objects (SynthObject::symmetries) drawn at canonical_pose() of their sampled pose: a view and
  // its symmetric twin look the same, so without it the same image has two (u, v) targets, and the network
  // learns their blur. Off = the pose as sampled.
  bool canonical_symmetries = false;
};

// Of the poses that look alike (p, and p composed with each model-frame symmetry S: R S, t + R s), the one
// whose rotation is closest to the identity (largest trace; p on a tie): the same pose for every member of
// the class, so every look of a symmetric object has one (u, v) target.
Pose canonical_pose(const Pose& p, const std::vector<Eigen::Matrix4d>& symmetries);

// The intrinsics of an object crop of width x height (SynthConfig::max_fill): square pixels, the principal
// point at the centre, a focal length of 5 widths (an 11-degree field of view, as a crop of ~115 px of a
// 640x480 LineMOD image seen at 128 px).
Eigen::Matrix3d crop_K(int width, int height);

// One placed object of a sampled image (host copy of what was rendered).
struct SynthInstance {
  int object = 0;  // index into the generator's object list
  uint16_t class_id = 0;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();  // model to camera
  Eigen::Vector3d t = Eigen::Vector3d::Zero();      // mm
};

struct SynthImageInfo {
  std::vector<SynthInstance> instances;  // instance_id = index + 1, drawn in this order
  // object: index into the generator's distractors; class 0; instance_id = instances.size() + index + 1.
  std::vector<SynthInstance> distractors;
  Shading shading;                       // lights of this image
  float brightness = 1, contrast = 1, saturation = 1, noise_sigma = 0;
  int background = -1;  // index into the background file list, -1 = procedural
  std::vector<OccluderDraw> occluders;  // pasted in this order
  ImageAugment augment;
};

struct SynthBatch {
  vk::Tensor image;       // Bx3xHxW, RGB in [0, 1], after jitter and noise
  vk::Tensor mask;        // Bx1xHxW, class id as float, 0 = background
  vk::Tensor u, v;        // Bx1xHxW, correspondence classes 0..255 as float; 0 where mask == 0
  vk::Tensor background;  // Bx3xHxW, the background pasted behind the objects (before jitter)
  Camera camera;
  std::vector<SynthImageInfo> info;  // per image
  // Wall time (ms) of the parts of next_batch: host sampling and background crops, the render passes,
  // and the background + composite sequence.
  double sample_ms = 0, render_ms = 0, composite_ms = 0;
};

class SyntheticGenerator {
 public:
  // `objects` must be non-empty, their meshes uploaded by `renderer` (which must use `device`);
  // `distractors` (make_distractors) are needed when config.max_distractors > 0.
  SyntheticGenerator(vk::Device& device, Renderer& renderer, std::vector<SynthObject> objects,
                     SynthConfig config = {}, uint64_t seed = 0, std::vector<SynthObject> distractors = {});

  // Renders and composites the next B images. Successive calls continue one deterministic stream: the
  // k-th batch of a generator depends only on (seed, config, objects, the sizes of batches 0..k).
  SynthBatch next_batch(int batch_size);

  const Camera& camera() const { return camera_; }
  const SynthConfig& config() const { return config_; }
  const std::vector<SynthObject>& objects() const { return objects_; }
  const std::vector<SynthObject>& distractors() const { return distractors_; }
  const std::vector<std::string>& background_files() const { return background_files_; }

  // The model-to-camera pose of a viewpoint: camera at `centre + distance * dir` (model frame, dir a unit
  // vector with dir.z >= 0) looking at `centre`, rotated by `inplane` (rad) about the optical axis, then
  // turned as a whole about the camera centre so that `centre` projects to `pixel`. Public for tests.
  static Pose viewpoint_pose(const Eigen::Vector3d& centre, const Eigen::Vector3d& dir, double distance,
                             double inplane, const Eigen::Vector2d& pixel, const Eigen::Matrix3d& K);

 private:
  double uniform();  // [0, 1) from 53 raw bits
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  int integer(int lo, int hi);  // [lo, hi]
  SynthImageInfo sample_image();
  void sample_occluders_and_augment(SynthImageInfo& info, const Eigen::Matrix3d& K);
  bool host_augment() const;
  void apply_host_augment(SynthBatch& batch);
  cv::Mat background_crop(int index);

  vk::Device& device_;
  Renderer& renderer_;
  std::vector<SynthObject> objects_;
  std::vector<SynthObject> distractors_;
  SynthConfig config_;
  Camera camera_;
  std::mt19937_64 rng_;
  std::vector<std::string> background_files_;
  std::map<int, cv::Mat> background_cache_;  // decoded RGB backgrounds (bounded, see background_crop)
  OccluderLibrary occluders_;
};

}  // namespace dpod::render
