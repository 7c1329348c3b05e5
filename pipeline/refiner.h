// The DPOD refiner on the device (render and compare): for each pose estimate, a square crop of the image
// around the estimate's projected centre (shaders/crop_bilinear.comp) and a rendering of the object at the
// estimate with the crop's intrinsics (renderer, straight into a tensor) go through the refiner network
// (pipeline/refiner_net.h), and its outputs correct the pose (pose/refine_pose.h). Training uses the same
// input preparation (pipeline/refiner_train.h), so what the network sees in use is what it learnt on.
//
// The model file: the network file format with metadata "format": "dpod-refiner", the network config,
// the crop scale, the training settings and per object its BOP id, name, source CAD file, diameter,
// symmetry and centre (the point the crop is centred on and the object turns about).
#pragma once
#include <Eigen/Core>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "pipeline/bias_probe.h"
#include "pipeline/refiner_net.h"
#include "pose/ransac_pnp.h"
#include "pose/refine_pose.h"
#include "renderer/renderer.h"

namespace dpod::render {

struct RefinerObject {
  int obj_id = 0;
  std::string name, source;  // file stem and path of the CAD model
  double diameter = 0;       // mm
  bool symmetric = false;
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();  // bounding-box centre, model frame, mm
};

struct RefinerModel {
  net::Description network;
  std::vector<RefinerObject> objects;
  double crop_scale = 1.5;  // crop side / projected diameter
  std::string file;         // where load_refiner_model read it ("" when made in memory): finds the meshes
  net::RefinerNetConfig config() const;
  const RefinerObject* by_obj_id(int obj_id) const;
  int index_of(int obj_id) const;  // -1 when absent
};

net::Description refiner_description(const RefinerModel& m);
RefinerModel refiner_model_from(net::Description d, const std::string& what);
RefinerModel load_refiner_model(const std::string& path);  // names the file on any failure
void save_refiner_model(const RefinerModel& m, const std::string& path);

// The objects of --models (a folder or files, as dpod train; models_info.json gives diameters and
// symmetries) with their meshes.
std::vector<RefinerObject> refiner_objects(const std::string& models, std::vector<Mesh>* meshes = nullptr);

// The meshes of a model's objects, in its order: from `models` (a folder or files as --models; matched by
// obj_id) when given, else each object's source file (a relative path as recorded at training: from the
// working directory, else from the model file's folder or the folder above it, so that a model in the
// repository's assets/ finds assets/objects/ from anywhere), else DATASET/models/obj_ID.ply when `dataset`
// is given.
std::vector<Mesh> load_refiner_meshes(const RefinerModel& m, const std::string& models = "",
                                      const std::string& dataset = "");

// One estimate to refine: an object (index into the model's objects) in image `image` of the bound image
// batch, with the image's intrinsics.
struct RefineItem {
  int object = 0;
  int image = 0;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  ProbeRegion seen;  // where the object was seen, if known: erased in the bias probe (pipeline/bias_probe.h)
  // The detector's 2D-3D correspondences of the object (pixels in this item's image), if known: after each
  // iteration the rotation is re-fitted to them about the refined centre (pose/rotation_refit.h), with
  // `correspondence_px` (their resolution in image pixels: the heads' stride) as the Huber scale. Not owned.
  const pose::Correspondences* correspondences = nullptr;
  double correspondence_px = 1.0;
  // Set by refine(): the iterations applied. 0 when the estimate cannot be refined (not finite, or the
  // object's centre not in front of the camera): such a pose is kept as it came.
  int iterations_done = 0;
};

// Wall time (ms) of the parts of a refinement iteration.
struct RefineTimes {
  double render = 0, crop = 0, network = 0;
  double probe = 0;  // the bias probes: rendering and compositing the crops' parts of the image, upload
  double refit = 0;  // the rotation re-fits to the correspondences (RefineItem::correspondences)
  double total() const { return render + crop + network + probe + refit; }
};

class Refiner {
 public:
  // `meshes` parallel to model.objects (uploaded here). The model (network and objects) must outlive the
  // refiner only for the constructor; training passes its own graph through graph().
  Refiner(vk::Device& device, Renderer& renderer, const RefinerModel& model, const std::vector<Mesh>& meshes,
          vk::ops::AdamParams adam = {});
  ~Refiner();

  // Crops and renders the inputs of `items` from `images` (B x 3 x H x W, RGB in [0, 1]) into the graph,
  // bound to items.size(). Returns the items' frames.
  std::vector<pose::RefineFrame> prepare(const vk::Tensor& images, const std::vector<RefineItem>& items,
                                         RefineTimes* times = nullptr, bool render = true);
  // Runs the network on the prepared inputs; the seven outputs per item.
  std::vector<pose::RefineOutputs> run(bool training, RefineTimes* times = nullptr);

  // `iterations` rounds of prepare + run + apply on one image (BGR, any size); updates the items' poses.
  // Estimates it cannot take are left as they are (RefineItem::iterations_done), never an exception: a
  // detector's pose may be anything. With the bias probe (the default) each round also runs the network on
  // each item's probe and removes the probe's correction (pipeline/bias_probe.h): twice the network's work.
  // Items with correspondences then get their rotation re-fitted to them (set_rotation_refit).
  void refine(const cv::Mat& bgr, std::vector<RefineItem>& items, int iterations,
              RefineTimes* times = nullptr);
  // The same for an image already on the device (1 x 3 x H x W).
  void refine(const vk::Tensor& image, std::vector<RefineItem>& items, int iterations,
              RefineTimes* times = nullptr);

  // Whether refine() uses the bias probe (true by default; training does not use refine()).
  void set_bias_probe(bool on) { probe_ = on; }
  bool uses_bias_probe() const { return probe_; }
  // Whether refine() re-fits the rotation of items with correspondences (true by default).
  void set_rotation_refit(bool on) { refit_ = on; }
  bool uses_rotation_refit() const { return refit_; }

  train::PoseGraph& graph() { return *graph_; }
  vk::Device& device() const { return device_; }
  Renderer& renderer() const { return renderer_; }
  std::shared_ptr<const GpuMesh> mesh(int object) const { return meshes_.at(static_cast<size_t>(object)); }
  const std::vector<RefinerObject>& objects() const { return objects_; }
  double crop_scale() const { return crop_scale_; }
  int crop() const { return crop_; }
  pose::RotationCorrection rotation_correction() const { return rotation_; }

 private:
  vk::Device& device_;
  Renderer& renderer_;
  std::vector<RefinerObject> objects_;
  std::vector<std::shared_ptr<GpuMesh>> meshes_;
  std::unique_ptr<train::PoseGraph> graph_;
  // For batch[0, N): the parts of their images under their crops and the probes of those parts, as one
  // tensor; batch[k] is moved to its part (image and intrinsics) and batch[N + k] becomes it in the probe.
  const vk::Tensor& probe_images(const vk::Tensor& images, const std::vector<float>& host,
                                 std::vector<RefineItem>& batch, RefineTimes* times);
  double crop_scale_;
  int crop_;
  pose::RotationCorrection rotation_;
  bool probe_ = true;
  bool refit_ = true;
  std::unique_ptr<vk::Tensor> crops_;
  std::unique_ptr<vk::Tensor> probes_;  // per item, the part of its image under the crop and its probe
  std::unique_ptr<vk::Tensor> image_;   // the last uploaded image (refine(bgr))
};

// Records the crops of `images` (B x 3 x H x W) described by `crops` (N x 4: image index, x0, y0, step;
// see pose::RefineFrame) into `out` (N x 3 x S x S).
void record_crops(vk::Sequence& seq, const vk::Tensor& images, const vk::Tensor& crops, vk::Tensor& out);

// BGR CV_8UC3 -> 1 x 3 x H x W RGB in [0, 1] on the device.
void upload_bgr(const cv::Mat& bgr, vk::Tensor& out);

// Refines, in place, every detection of `r` whose object the refiner knows (`iterations` render-and-compare
// steps on `bgr`, whose intrinsics are K): what dpod detect, demo and bench do after detection. Returns the
// refinement's wall time in ms and adds the number of detections given to the refiner to *count.
struct DetectionResult;
double refine_detections(Refiner& refiner, const RefinerModel& model, const cv::Mat& bgr,
                         const Eigen::Matrix3d& K, DetectionResult& r, int iterations,
                         size_t* count = nullptr);

// A refiner file in use: its model, a renderer and the refiner on them (meshes as load_refiner_meshes
// finds them from `models`).
struct LoadedRefiner {
  LoadedRefiner(vk::Device& device, const std::string& path, const std::string& models = "")
      : model(load_refiner_model(path)),
        renderer(device),
        refiner(device, renderer, model, load_refiner_meshes(model, models)) {}
  // refine_detections on `r` with this refiner; the wall time in ms.
  double refine(const cv::Mat& bgr, const Eigen::Matrix3d& K, DetectionResult& r, int iterations) {
    return refine_detections(refiner, model, bgr, K, r, iterations);
  }
  RefinerModel model;
  Renderer renderer;
  Refiner refiner;
};

}  // namespace dpod::render
