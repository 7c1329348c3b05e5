// Two procedural objects with correspondence models, a tiny untrained DPOD network wrapped as a
// DetectorModel, and a synthetic-data config that draws them at a useful size: shared by the tests of the
// correspondence evaluation and the detector.
#pragma once
#include <string>
#include <vector>

#include "pipeline/corr_eval.h"
#include "pipeline/architectures.h"
#include "support/test_meshes.h"

namespace dpod::render::test {

// An ellipsoid: the icosphere scaled per axis.
inline Mesh ellipsoid(float a, float b, float c) {
  Mesh m = sphere(1.f, 3);
  for (auto& p : m.positions) p = p.cwiseProduct(Eigen::Vector3f(a, b, c));
  m.normals.clear();
  return finish(m, "ellipsoid");
}

struct TwoObjects {
  struct Object {
    Mesh mesh;
    int obj_id;
    std::string name;
    double diameter;
  };
  Renderer renderer{device()};
  std::vector<CorrespondenceModel> cms;
  std::vector<SynthObject> synth;
  DetectorModel model;
  SynthConfig config;
  // Objects get classes 1, 2; the network input is width x height.
  TwoObjects(std::vector<Object> objects, int width, int height) {
    for (size_t i = 0; i < objects.size(); ++i) {
      cms.push_back(make_correspondence_model(objects[i].mesh, Projection::Spherical));
      ModelObject o;
      o.class_id = int(i + 1), o.obj_id = objects[i].obj_id, o.name = objects[i].name;
      o.diameter = objects[i].diameter;
      o.table = cms[i].table;
      model.objects.push_back(o);
      synth.push_back(make_synth_object(renderer, cms[i], uint16_t(o.class_id)));
    }
    auto cfg = net::DpodNetConfig::from_preset("small", int(objects.size()));
    cfg.width = width, cfg.height = height, cfg.width_base = 4;
    model.network = net::dpod_network(cfg, 3);
    model.network.metadata["training"] = {{"size", {width, height}}, {"seed", 1}, {"objects_per_image", 2}};
    config = training_synth_config(model);
    config.min_distance = 250, config.max_distance = 400;  // objects of a useful size at these inputs
  }
};

}  // namespace dpod::render::test
