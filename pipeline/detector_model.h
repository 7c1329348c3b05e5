// The DPOD model file: the correspondence network (a net::Description) plus everything needed to use it,
// so that a model is self-describing: the objects (BOP id, name, diameter, symmetry, projection) with their
// 256x256 correspondence tables, the architecture, and the training settings. Stored in the network file
// format (versioned, CRC-checked, written atomically); metadata "format" = "dpod-model" tells it apart
// from other network files, and loading anything else fails with a clear message.
#pragma once
#include <Eigen/Core>
#include <string>
#include <vector>

#include "pose/correspondence_table.h"
#include "renderer/correspondence.h"
#include "runtime/network_file.h"

namespace dpod::render {

struct ModelObject {
  int class_id = 0;  // value in the network's mask head (1..N)
  int obj_id = 0;    // BOP object id
  std::string name;  // file stem of the CAD model
  std::string source;  // path of the CAD model it was made from
  double diameter = 0;  // mm
  bool symmetric = false;
  // BOP's symmetries_discrete: model-frame transforms (mm) that leave the object's look unchanged, the
  // identity left out; empty for asymmetric objects and for continuous symmetries only.
  std::vector<Eigen::Matrix4d> symmetries;
  Projection projection = Projection::Spherical;
  pose::CorrespondenceTable table;
};

struct DetectorModel {
  net::Description network;  // layers and weights; metadata holds architecture and training settings
  std::vector<ModelObject> objects;
  const ModelObject* by_class(int class_id) const;
};

// Reads the objects from the description's metadata and blobs. Throws naming `what` on foreign files.
DetectorModel detector_model_from(net::Description d, const std::string& what);
// Puts the objects into the description (metadata "objects", blobs "table/<class>/points|valid").
net::Description detector_description(const DetectorModel& m);

DetectorModel load_detector_model(const std::string& path);
void save_detector_model(const DetectorModel& m, const std::string& path);


}  // namespace dpod::render
