// A refiner small enough for tests (crop 32 by default, 4 channels, 8 hidden units) of one object.
#pragma once
#include <string>

#include "pipeline/refiner.h"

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

}  // namespace dpod::render::test
