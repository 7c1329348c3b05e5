// `import dpod`: the public C++ API (dpod/dpod.h) with NumPy arrays in and out. Images are H x W x 3 uint8
// (RGB, or BGR with bgr=True); K, R are 3 x 3 and t is 3, any float dtype (float64 inside); rendered maps
// come back as arrays. A wrong dtype or shape raises ValueError naming the expected one; every other
// failure raises dpod.Error (a RuntimeError) with the one line the command line prints. The GIL is released
// while the device works.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>

#include "dpod/dpod.h"

namespace py = pybind11;

namespace {

using FloatArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

// A float array of exactly `shape` as float64 (ints and other dtypes are refused, not cast).
FloatArray float_array(const py::handle& obj, const std::vector<py::ssize_t>& shape, const char* what,
                       const char* expected) {
  const py::array a = py::array::ensure(obj);
  if (!a || a.dtype().kind() != 'f') throw py::value_error(std::string(what) + ": expects " + expected);
  if (a.ndim() != py::ssize_t(shape.size()))
    throw py::value_error(std::string(what) + ": expects " + expected);
  for (size_t i = 0; i < shape.size(); ++i)
    if (a.shape(py::ssize_t(i)) != shape[i])
      throw py::value_error(std::string(what) + ": expects " + expected);
  return FloatArray::ensure(a);
}

dpod::Matrix3 matrix3(const py::handle& obj, const char* what) {
  const FloatArray a = float_array(obj, {3, 3}, what, "a 3x3 float array (float64)");
  dpod::Matrix3 m;
  for (int i = 0; i < 9; ++i) m[size_t(i)] = a.data()[i];
  return m;
}

dpod::Vector3 vector3(const py::handle& obj, const char* what) {
  const py::array a = py::array::ensure(obj);
  const FloatArray f = float_array(a && a.ndim() == 2 ? a.attr("reshape")(-1) : obj, {3}, what,
                                   "3 floats (float64), shape (3,) or (3, 1)");
  return {f.data()[0], f.data()[1], f.data()[2]};
}

py::array_t<double> array_of(const dpod::Matrix3& m) {
  py::array_t<double> a({3, 3});
  std::copy(m.begin(), m.end(), a.mutable_data());
  return a;
}
py::array_t<double> array_of(const dpod::Vector3& v) {
  py::array_t<double> a(3);
  std::copy(v.begin(), v.end(), a.mutable_data());
  return a;
}

// The image as a view: H x W x 3 uint8 with rows of contiguous pixels (any row stride, e.g. a crop).
struct HeldImage {
  py::array array;  // keeps the data alive
  dpod::ImageView view;
};
HeldImage image_view(const py::handle& obj, bool bgr) {
  py::array a = py::array::ensure(obj);
  const char* expected = "image: expects an H x W x 3 uint8 array";
  if (!a || a.ndim() != 3 || a.shape(2) != 3 || a.dtype().kind() != 'u' || a.itemsize() != 1)
    throw py::value_error(expected);
  if (a.strides(2) != 1 || a.strides(1) != 3 || a.strides(0) < 3 * a.shape(1))
    a = py::array::ensure(a, py::array::c_style);  // a transposed or strided view: copy
  const auto* data = static_cast<const std::uint8_t*>(a.data());
  return {a,
          {data, int(a.shape(1)), int(a.shape(0)), size_t(a.strides(0)),
           bgr ? dpod::ChannelOrder::BGR : dpod::ChannelOrder::RGB}};
}

template <class T>
py::array_t<T> map_array(const std::vector<T>& values, int h, int w, int channels) {
  std::vector<py::ssize_t> shape = {h, w};
  if (channels > 1) shape.push_back(channels);
  py::array_t<T> a(shape);
  std::copy(values.begin(), values.end(), a.mutable_data());
  return a;
}

std::vector<dpod::Point3> points_of(const py::handle& obj) {
  const py::array a = py::array::ensure(obj);
  if (!a || a.ndim() != 2 || a.shape(1) != 3 || a.dtype().kind() != 'f')
    throw py::value_error("points: expects an N x 3 float array");
  const auto f = py::array_t<float, py::array::c_style | py::array::forcecast>::ensure(a);
  std::vector<dpod::Point3> out(size_t(f.shape(0)));
  for (size_t i = 0; i < out.size(); ++i)
    out[i] = {f.data()[3 * i], f.data()[3 * i + 1], f.data()[3 * i + 2]};
  return out;
}

template <size_t N>
py::array_t<float> point_array(const std::vector<std::array<float, N>>& points) {
  py::array_t<float> a({py::ssize_t(points.size()), py::ssize_t(N)});
  for (size_t i = 0; i < points.size(); ++i)
    std::copy(points[i].begin(), points[i].end(), a.mutable_data() + N * i);
  return a;
}

dpod::Pose pose_of(const py::handle& R, const py::handle& t) {
  return {matrix3(R, "R"), vector3(t, "t")};
}

py::dict stage_times(const dpod::StageTimes& s) {
  py::dict d;
  d["upload"] = s.upload, d["network"] = s.network, d["decode"] = s.decode, d["pnp"] = s.pnp;
  d["refine"] = s.refine, d["total"] = s.total();
  return d;
}

py::list object_list(const std::vector<dpod::ObjectInfo>& objects) {
  py::list out;
  for (const auto& o : objects) {
    py::dict d;
    d["object_id"] = o.object_id, d["name"] = o.name, d["diameter_mm"] = o.diameter_mm;
    d["symmetric"] = o.symmetric;
    out.append(d);
  }
  return out;
}

void bind_detection(py::module_& m) {
  py::class_<dpod::Detection>(m, "Detection",
                              "One detected object instance and its pose (model to camera, mm)")
      .def(py::init<>())
      .def_readwrite("object_id", &dpod::Detection::object_id)
      .def_readwrite("name", &dpod::Detection::name)
      .def_readwrite("confidence", &dpod::Detection::confidence)
      .def_readwrite("inliers", &dpod::Detection::inliers)
      .def_readwrite("point_spacing_px", &dpod::Detection::point_spacing_px)
      .def_property(
          "R", [](const dpod::Detection& d) { return array_of(d.pose.R); },
          [](dpod::Detection& d, const py::handle& R) { d.pose.R = matrix3(R, "R"); })
      .def_property(
          "t", [](const dpod::Detection& d) { return array_of(d.pose.t); },
          [](dpod::Detection& d, const py::handle& t) { d.pose.t = vector3(t, "t"); })
      .def_property_readonly("box",
                             [](const dpod::Detection& d) {
                               return py::make_tuple(d.box.x, d.box.y, d.box.width, d.box.height);
                             })
      .def_property_readonly("correspondences",
                             [](const dpod::Detection& d) { return d.image_points.size(); })
      .def_property_readonly("image_points",
                             [](const dpod::Detection& d) { return point_array(d.image_points); })
      .def_property_readonly("model_points",
                             [](const dpod::Detection& d) { return point_array(d.model_points); })
      .def("__repr__", [](const dpod::Detection& d) {
        return "<dpod.Detection object " + std::to_string(d.object_id) + " (" + d.name + ") confidence " +
               std::to_string(d.confidence) + ">";
      });
}

void bind_detector_refiner(py::module_& m) {
  py::class_<dpod::Detector>(m, "Detector", "A trained dpod model: detect(image, K) -> [Detection]")
      .def(py::init([](const dpod::Device& dev, const std::string& path, int ransac_iterations,
                       double threshold_px, int min_region_px, const std::string& zoom) {
             dpod::DetectorSettings s;
             s.ransac_iterations = ransac_iterations, s.threshold_px = threshold_px;
             s.min_region_px = min_region_px, s.zoom_model = zoom;
             py::gil_scoped_release release;
             return dpod::Detector(dev, path, s);
           }),
           py::arg("device"), py::arg("model"), py::arg("ransac_iterations") = 150,
           py::arg("threshold_px") = 0.0, py::arg("min_region_px") = 50, py::arg("zoom") = std::string(),
           py::keep_alive<1, 2>())
      .def(
          "detect",
          [](dpod::Detector& d, const py::handle& image, const py::handle& K, bool bgr) {
            const HeldImage img = image_view(image, bgr);
            const dpod::Matrix3 k = matrix3(K, "K");
            py::gil_scoped_release release;
            return d.detect(img.view, k);
          },
          py::arg("image"), py::arg("K"), py::arg("bgr") = false)
      .def_property_readonly("objects", [](const dpod::Detector& d) { return object_list(d.objects()); })
      .def_property_readonly(
          "input_size",
          [](const dpod::Detector& d) { return py::make_tuple(d.input_width(), d.input_height()); })
      .def_property_readonly("last_times",
                             [](const dpod::Detector& d) { return stage_times(d.last_times()); });

  py::class_<dpod::Refiner>(m, "Refiner", "The render-and-compare refiner: refine(image, K, detections)")
      .def(py::init([](const dpod::Device& dev, const std::string& path, const std::string& models) {
             py::gil_scoped_release release;
             return dpod::Refiner(dev, path, models);
           }),
           py::arg("device"), py::arg("model"), py::arg("models") = "", py::keep_alive<1, 2>())
      .def(
          "refine",
          [](dpod::Refiner& r, const py::handle& image, const py::handle& K, const py::list& detections,
             int iterations, bool bgr) {
            const HeldImage img = image_view(image, bgr);
            const dpod::Matrix3 k = matrix3(K, "K");
            std::vector<dpod::Detection> dets;
            for (const auto& d : detections) dets.push_back(d.cast<dpod::Detection>());
            int refined = 0;
            {
              py::gil_scoped_release release;
              refined = r.refine(img.view, k, dets, iterations);
            }
            for (size_t i = 0; i < dets.size(); ++i)
              detections[i].cast<dpod::Detection&>().pose = dets[i].pose;
            return refined;
          },
          py::arg("image"), py::arg("K"), py::arg("detections"), py::arg("iterations") = 2,
          py::arg("bgr") = false, "Refines the detections' poses in place; returns how many it refined")
      .def_property_readonly("objects", [](const dpod::Refiner& r) { return object_list(r.objects()); })
      .def_property_readonly("last_times",
                             [](const dpod::Refiner& r) { return stage_times(r.last_times()); });
}

void bind_renderer(py::module_& m) {
  py::class_<dpod::Renderer>(m, "Renderer",
                             "Headless rendering of CAD models: RGB, depth, masks, (u, v), xyz")
      .def(py::init([](const dpod::Device& dev) {
             py::gil_scoped_release release;
             return dpod::Renderer(dev);
           }),
           py::arg("device"), py::keep_alive<1, 2>())
      .def(
          "load_model",
          [](dpod::Renderer& r, const std::string& path, int object_id) {
            py::gil_scoped_release release;
            return r.load_model(path, object_id);
          },
          py::arg("path"), py::arg("object_id") = 0)
      .def("model_points",
           [](const dpod::Renderer& r, int model) { return point_array(r.model_points(model)); })
      .def("model_diameter", &dpod::Renderer::model_diameter)
      .def(
          "render",
          [](dpod::Renderer& r, const py::list& items, const py::handle& K, int width, int height) {
            std::vector<dpod::RenderItem> list;
            for (const auto& it : items) {
              const py::tuple t = py::reinterpret_borrow<py::object>(it);
              if (!py::isinstance<py::tuple>(it) || t.size() != 3)
                throw py::value_error("render: items expects (model, R, t) tuples");
              list.push_back({t[0].cast<int>(), pose_of(t[1], t[2])});
            }
            const dpod::Matrix3 k = matrix3(K, "K");
            dpod::RenderedMaps maps;
            {
              py::gil_scoped_release release;
              maps = r.render(list, k, width, height);
            }
            const int h = maps.height, w = maps.width;
            py::dict d;
            d["rgb"] = map_array(maps.rgb, h, w, 3), d["depth"] = map_array(maps.depth, h, w, 1);
            d["object_id"] = map_array(maps.object_id, h, w, 1);
            d["instance_id"] = map_array(maps.instance_id, h, w, 1);
            d["uv"] = map_array(maps.uv, h, w, 2), d["xyz"] = map_array(maps.xyz, h, w, 3);
            return d;
          },
          py::arg("items"), py::arg("K"), py::arg("width"), py::arg("height"),
          "items: [(model, R, t)]; returns a dict of H x W arrays: rgb, depth, object_id, instance_id, uv, "
          "xyz");
}

void bind_metrics(py::module_& m) {
  m.def(
      "add",
      [](const py::handle& R, const py::handle& t, const py::handle& R_gt, const py::handle& t_gt,
         const py::handle& points) {
        return dpod::metrics::add(pose_of(R, t), pose_of(R_gt, t_gt), points_of(points));
      },
      py::arg("R"), py::arg("t"), py::arg("R_gt"), py::arg("t_gt"), py::arg("points"),
      "ADD: the mean distance (mm) of the model points under the two poses");
  m.def(
      "adds",
      [](const py::handle& R, const py::handle& t, const py::handle& R_gt, const py::handle& t_gt,
         const py::handle& points) {
        return dpod::metrics::adds(pose_of(R, t), pose_of(R_gt, t_gt), points_of(points));
      },
      py::arg("R"), py::arg("t"), py::arg("R_gt"), py::arg("t_gt"), py::arg("points"),
      "ADD-S: the mean distance (mm) to the nearest point, for symmetric objects");
  m.def(
      "projection_error_px",
      [](const py::handle& R, const py::handle& t, const py::handle& R_gt, const py::handle& t_gt,
         const py::handle& K, const py::handle& points) {
        return dpod::metrics::projection_error_px(pose_of(R, t), pose_of(R_gt, t_gt), matrix3(K, "K"),
                                                  points_of(points));
      },
      py::arg("R"), py::arg("t"), py::arg("R_gt"), py::arg("t_gt"), py::arg("K"), py::arg("points"));
  m.def(
      "rotation_error_deg",
      [](const py::handle& R, const py::handle& R_gt) {
        return dpod::metrics::rotation_error_deg(matrix3(R, "R"), matrix3(R_gt, "R_gt"));
      },
      py::arg("R"), py::arg("R_gt"));
  m.def(
      "translation_error_mm",
      [](const py::handle& t, const py::handle& t_gt) {
        return dpod::metrics::translation_error_mm(vector3(t, "t"), vector3(t_gt, "t_gt"));
      },
      py::arg("t"), py::arg("t_gt"));
  m.def("correct", &dpod::metrics::correct, py::arg("error_mm"), py::arg("diameter_mm"),
        py::arg("fraction") = 0.1, "The LineMOD criterion: error below fraction x diameter");
}

}  // namespace

PYBIND11_MODULE(dpod, m) {
  m.doc() = "dpod: 6D object poses from RGB images on any Vulkan device (DPOD detector and refiner)";
  py::register_exception<dpod::Error>(m, "Error", PyExc_RuntimeError);
  py::class_<dpod::Device>(m, "Device", "The Vulkan device: Device(selector='') picks a GPU, else lavapipe")
      .def(py::init([](const std::string& selector) {
             py::gil_scoped_release release;
             return std::make_unique<dpod::Device>(selector);
           }),
           py::arg("selector") = "")
      .def_property_readonly("name", &dpod::Device::name)
      .def_static("list", &dpod::Device::list);
  bind_detection(m);
  bind_detector_refiner(m);
  bind_renderer(m);
  bind_metrics(m);
  m.attr("__version__") = dpod::version();
}
