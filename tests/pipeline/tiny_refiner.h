// A refiner small enough for tests (crop 32 by default, 4 channels, 8 hidden units) of one object.
#pragma once
#include <string>
#include <vector>

#include "pipeline/refiner.h"
#include "pipeline/refiner_net.h"

namespace dpod::render::test {

inline RefinerModel tiny_refiner(const Mesh& mesh, const std::string& rotation_input = "spatial",
                                 int obj_id = 1, int crop = 32) {
  net::RefinerNetConfig c;
  c.crop = crop, c.width_base = 4, c.hidden = 8;
  c.rotation_input = rotation_input;
  RefinerModel m;
  m.network = net::refiner_network(c, 9);
  RefinerObject o;
  o.obj_id = obj_id;
  o.name = mesh.name;
  o.diameter = mesh.diameter;
  o.centre = mesh.centre.cast<double>();
  m.objects = {o};
  return m;
}

// sum over the outputs of r[k][i] * output k's value i after a training forward: a scalar whose gradient
// with respect to output k is r[k], for checking the back-propagation against finite differences.
inline double weighted_outputs(train::PoseGraph& g, const std::vector<std::vector<float>>& r) {
  g.forward(true);
  double L = 0;
  for (size_t k = 0; k < r.size(); ++k) {
    const auto o = g.output(k).download();
    for (size_t i = 0; i < o.size(); ++i) L += double(r[k][i]) * o[i];
  }
  return L;
}

// The gradients of weighted_outputs back-propagated, and the optimizer's step.
inline void backward_of_weighted(train::PoseGraph& g, const std::vector<std::vector<float>>& r) {
  for (size_t k = 0; k < r.size(); ++k) g.output_grad(k).upload(r[k]);
  g.backward_update();
}

}  // namespace dpod::render::test
