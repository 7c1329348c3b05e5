#include "pose/bop_io.h"

#include <charconv>
#include <climits>
#include <cstdint>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

namespace dpod::pose {
namespace {

using json = nlohmann::json;

json load(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw std::runtime_error("cannot open " + path);
  try {
    return json::parse(f);
  } catch (const json::exception& e) {
    throw std::runtime_error(path + ": " + e.what());
  }
}

// A key as JSON writes it, quoted and with control characters escaped, so a refusal naming it stays one line
// (fuzzing found a key with a newline).
std::string quoted(const std::string& key) {
  return json(key).dump(-1, ' ', false, json::error_handler_t::replace);
}

// An integer field: a JSON integer, or a float holding a whole number that fits an int. nlohmann's get<int>()
// casts any float, and a float past int's range is undefined behaviour (fuzzing found 2e56 in a bbox).
int int_of(const json& j) {
  if (j.is_number_integer() || j.is_number_unsigned()) {
    const auto v = j.get<int64_t>();
    if (v >= INT32_MIN && v <= INT32_MAX) return int(v);
  } else if (j.is_number_float()) {
    const double v = j.get<double>();
    if (v >= INT32_MIN && v <= INT32_MAX && v == std::floor(v)) return int(v);
  }
  throw std::runtime_error("expected an integer, got " + j.dump(-1, ' ', false, json::error_handler_t::replace));
}

// Runs `fn` and re-throws JSON type / key errors with the file and the entry they came from.
template <typename Fn>
auto in_entry(const std::string& path, const std::string& key, Fn&& fn) {
  try {
    return fn();
  } catch (const json::exception& e) {
    throw std::runtime_error(path + ", entry " + quoted(key) + ": " + e.what());
  } catch (const std::runtime_error& e) {  // int_of, vec, and the checks of the entry's values
    throw std::runtime_error(path + ", entry " + quoted(key) + ": " + e.what());
  }
}

int to_id(const std::string& path, const std::string& key) {
  int v = 0;
  const auto [end, ec] = std::from_chars(key.data(), key.data() + key.size(), v);
  if (ec != std::errc() || end != key.data() + key.size())
    throw std::runtime_error(path + ": key " + quoted(key) + " is not an integer id");
  return v;
}

template <int N>
Eigen::Matrix<double, N, 1> vec(const json& j) {
  if (!j.is_array() || j.size() != N)
    throw std::runtime_error("expected " + std::to_string(N) + " numbers, got " + j.dump());
  Eigen::Matrix<double, N, 1> v;
  for (int i = 0; i < N; ++i) v[i] = j[i].get<double>();
  return v;
}

Eigen::Matrix3d mat3_rowmajor(const json& j) {
  const Eigen::Matrix<double, 9, 1> v = vec<9>(j);
  Eigen::Matrix3d M;
  M << v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8];
  return M;
}

void put(std::string& out, double v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);  // shortest round-trip form
  out.append(buf, r.ptr);
}

double parse_double(const std::string& s, const std::string& where) {
  double v = 0;
  const char* b = s.data();
  const char* e = s.data() + s.size();
  while (b < e && *b == ' ') ++b;
  while (e > b && (e[-1] == ' ' || e[-1] == '\r')) --e;
  const auto [end, ec] = std::from_chars(b, e, v);
  if (ec != std::errc() || end != e) throw std::runtime_error(where + ": \"" + s + "\" is not a number");
  return v;
}

// A scene, image or object id: a whole number from 0 to INT_MAX ("12", "12.0"); "1.5" or "1e30" is refused
// rather than truncated (found by tests/fuzz/fuzz_results_csv: the conversion to int was undefined).
int parse_id(const std::string& s, const char* what, const std::string& where) {
  const double v = parse_double(s, where);
  if (!(v >= 0 && v <= 2147483647.0) || v != std::floor(v))
    throw std::runtime_error(where + ": " + what + " \"" + s + "\" is not a whole number from 0 to 2^31 - 1");
  return static_cast<int>(v);
}

std::vector<double> parse_numbers(const std::string& s, size_t n, const std::string& where) {
  std::vector<double> v;
  std::istringstream in(s);
  std::string tok;
  while (in >> tok) v.push_back(parse_double(tok, where));
  if (v.size() != n)
    throw std::runtime_error(where + ": expected " + std::to_string(n) + " numbers, got " +
                             std::to_string(v.size()));
  return v;
}

}  // namespace

std::map<int, ModelInfo> read_models_info(const std::string& path) {
  std::map<int, ModelInfo> out;
  // The document must outlive the loop: items() of a temporary would dangle (before C++23).
  const json doc = load(path);
  for (const auto& [key, j] : doc.items()) {
    ModelInfo m = in_entry(path, key, [&, &key = key, &j = j] {
      ModelInfo m;
      m.obj_id = to_id(path, key);
      m.diameter = j.at("diameter").get<double>();
      m.min = {j.value("min_x", 0.0), j.value("min_y", 0.0), j.value("min_z", 0.0)};
      m.size = {j.value("size_x", 0.0), j.value("size_y", 0.0), j.value("size_z", 0.0)};
      if (j.contains("symmetries_discrete"))
        for (const auto& s : j["symmetries_discrete"]) {
          const Eigen::Matrix<double, 16, 1> v = vec<16>(s);
          m.symmetries_discrete.push_back(
              Eigen::Map<const Eigen::Matrix<double, 4, 4, Eigen::RowMajor>>(v.data()));
        }
      if (j.contains("symmetries_continuous"))
        for (const auto& s : j["symmetries_continuous"])
          m.symmetries_continuous.push_back({vec<3>(s.at("axis")), vec<3>(s.at("offset"))});
      return m;
    });
    out[m.obj_id] = std::move(m);
  }
  return out;
}

std::map<int, std::vector<GtPose>> read_scene_gt(const std::string& path) {
  std::map<int, std::vector<GtPose>> out;
  const json doc = load(path);
  for (const auto& [key, list] : doc.items()) {
    auto& poses = out[to_id(path, key)];
    in_entry(path, key, [&, &list = list] {
      for (const auto& j : list)
        poses.push_back(
            {int_of(j.at("obj_id")), mat3_rowmajor(j.at("cam_R_m2c")), vec<3>(j.at("cam_t_m2c"))});
      return 0;
    });
  }
  return out;
}

std::map<int, std::vector<GtInfo>> read_scene_gt_info(const std::string& path) {
  std::map<int, std::vector<GtInfo>> out;
  const json doc = load(path);
  for (const auto& [key, list] : doc.items()) {
    auto& infos = out[to_id(path, key)];
    in_entry(path, key, [&, &list = list] {
      for (const auto& j : list) {
        GtInfo g;
        for (int i = 0; i < 4; ++i) {
          g.bbox_obj[i] = int_of(j.at("bbox_obj").at(i));
          g.bbox_visib[i] = int_of(j.at("bbox_visib").at(i));
        }
        g.px_count_all = j.contains("px_count_all") ? int_of(j.at("px_count_all")) : 0;
        g.px_count_valid = j.contains("px_count_valid") ? int_of(j.at("px_count_valid")) : 0;
        g.px_count_visib = j.contains("px_count_visib") ? int_of(j.at("px_count_visib")) : 0;
        g.visib_fract = j.value("visib_fract", 0.0);
        infos.push_back(g);
      }
      return 0;
    });
  }
  return out;
}

std::map<int, SceneCamera> read_scene_camera(const std::string& path) {
  std::map<int, SceneCamera> out;
  const json doc = load(path);
  for (const auto& [key, j] : doc.items())
    out[to_id(path, key)] = in_entry(path, key, [&j = j] {
      return SceneCamera{mat3_rowmajor(j.at("cam_K")), j.value("depth_scale", 1.0)};
    });
  return out;
}

CameraInfo read_camera(const std::string& path) {
  const json j = load(path);
  const char* keys[] = {"fx", "fy", "cx", "cy", "width", "height"};
  for (const char* k : keys)
    if (!j.is_object() || !j.contains(k) || !j.at(k).is_number())
      throw std::runtime_error(path +
                               ": not a BOP camera.json (it needs the numbers fx, fy, cx, cy, width and " +
                               "height; \"" + k + "\" is missing or not a number)");
  return in_entry(path, "camera", [&] {
    CameraInfo c;
    c.K << j.at("fx").get<double>(), 0, j.at("cx").get<double>(), 0, j.at("fy").get<double>(),
        j.at("cy").get<double>(), 0, 0, 1;
    c.width = int_of(j.at("width"));
    c.height = int_of(j.at("height"));
    c.depth_scale = j.value("depth_scale", 1.0);
    if (!(c.K(0, 0) > 0) || !(c.K(1, 1) > 0) || c.width <= 0 || c.height <= 0)
      throw std::runtime_error("fx, fy, width and height must be positive");
    return c;
  });
}

std::vector<TestTarget> read_test_targets(const std::string& path) {
  const json j = load(path);
  if (!j.is_array()) throw std::runtime_error(path + ": expected a list of targets");
  std::vector<TestTarget> out;
  for (size_t i = 0; i < j.size(); ++i)
    out.push_back(in_entry(path, std::to_string(i), [&] {
      return TestTarget{int_of(j[i].at("scene_id")), int_of(j[i].at("im_id")),
                        int_of(j[i].at("obj_id")), int_of(j[i].at("inst_count"))};
    }));
  return out;
}

std::string format_bop_results(const std::vector<BopResult>& results) {
  std::string out = "scene_id,im_id,obj_id,score,R,t,time\n";
  for (const auto& r : results) {
    out += std::to_string(r.scene_id) + "," + std::to_string(r.im_id) + "," + std::to_string(r.obj_id) + ",";
    put(out, r.score);
    out += ",";
    for (int i = 0; i < 9; ++i) {
      if (i) out += " ";
      put(out, r.R(i / 3, i % 3));
    }
    out += ",";
    for (int i = 0; i < 3; ++i) {
      if (i) out += " ";
      put(out, r.t[i]);
    }
    out += ",";
    put(out, r.time_s);
    out += "\n";
  }
  return out;
}

std::vector<BopResult> parse_bop_results(const std::string& csv, const std::string& name) {
  std::istringstream in(csv);
  std::string line;
  std::vector<BopResult> out;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    if (line_no == 1 && line.rfind("scene_id", 0) == 0) continue;  // the header
    const std::string where = name + ":" + std::to_string(line_no);
    std::vector<std::string> f;
    std::stringstream ls(line);
    std::string field;
    while (std::getline(ls, field, ',')) f.push_back(field);
    if (f.size() != 7) throw std::runtime_error(where + ": expected 7 comma-separated fields");
    BopResult r;
    r.scene_id = parse_id(f[0], "scene_id", where);
    r.im_id = parse_id(f[1], "im_id", where);
    r.obj_id = parse_id(f[2], "obj_id", where);
    r.score = parse_double(f[3], where);
    const auto R = parse_numbers(f[4], 9, where);
    const auto t = parse_numbers(f[5], 3, where);
    for (int i = 0; i < 9; ++i) r.R(i / 3, i % 3) = R[i];
    r.t = Eigen::Vector3d(t[0], t[1], t[2]);
    r.time_s = parse_double(f[6], where);
    out.push_back(r);
  }
  return out;
}

void write_bop_results(const std::string& path, const std::vector<BopResult>& results) {
  std::ofstream f(path, std::ios::binary);
  if (!f) throw std::runtime_error("cannot write " + path);
  f << format_bop_results(results);
  if (!f) throw std::runtime_error("writing " + path + " failed");
}

std::vector<BopResult> read_bop_results(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw std::runtime_error("cannot open " + path);
  std::stringstream ss;
  ss << f.rdbuf();
  return parse_bop_results(ss.str(), path);
}

}  // namespace dpod::pose
