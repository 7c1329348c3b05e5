// The procedural demo objects: deterministic, within the demo's size and triangle budget, closed up to the
// junctions between parts, wound and shaded outwards, distinct from each other; save_gltf -> load_model
// round trips; rendered they are textured and varied; the shipped assets/objects match the generator.
#include <gtest/gtest.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <filesystem>
#include <map>
#include <set>
#include <tuple>

#include "pose/bop_io.h"
#include "renderer/model.h"
#include "renderer/procedural_objects.h"
#include "renderer/renderer.h"
#include "support/test_meshes.h"

namespace dpod::render {
namespace {

namespace fs = std::filesystem;

const std::vector<NamedMesh>& objects() {
  static const std::vector<NamedMesh> o = build_demo_objects();
  return o;
}

struct TempDir {
  fs::path path = fs::temp_directory_path() / ("dpod_procedural_" + std::to_string(::getpid()));
  TempDir() { fs::create_directories(path); }
  ~TempDir() { fs::remove_all(path); }
};

// Albedo at a vertex: the texture sampled (nearest) at its texture coordinates, times its colour.
Eigen::Vector3f albedo(const Mesh& m, size_t v) {
  const cv::Mat& t = m.textures[0];
  const int x = std::clamp(int(m.texcoords[v].x() * t.cols), 0, t.cols - 1);
  const int y = std::clamp(int(m.texcoords[v].y() * t.rows), 0, t.rows - 1);
  const cv::Vec4b c = t.at<cv::Vec4b>(y, x);
  return Eigen::Vector3f(c[0], c[1], c[2]).cwiseProduct(m.colors[v]) / 255.f;
}

TEST(ProceduralObjects, AreDeterministic) {
  const auto again = build_demo_objects();
  ASSERT_EQ(again.size(), objects().size());
  for (size_t i = 0; i < again.size(); ++i) {
    const Mesh &a = objects()[i].mesh, &b = again[i].mesh;
    EXPECT_EQ(objects()[i].name, again[i].name);
    EXPECT_TRUE(a.positions == b.positions) << a.name;
    EXPECT_TRUE(a.normals == b.normals) << a.name;
    EXPECT_TRUE(a.texcoords == b.texcoords) << a.name;
    EXPECT_EQ(a.indices, b.indices) << a.name;
    ASSERT_EQ(a.textures.size(), b.textures.size());
    EXPECT_EQ(cv::norm(a.textures[0], b.textures[0], cv::NORM_INF), 0) << a.name;
  }
}

TEST(ProceduralObjects, FitTheDemoBudget) {
  ASSERT_EQ(objects().size(), 4u);
  for (const auto& o : objects()) {
    const Mesh& m = o.mesh;
    SCOPED_TRACE(o.name);
    EXPECT_NO_THROW(m.validate(o.name));
    EXPECT_GE(m.triangle_count(), 1000u);
    EXPECT_LE(m.triangle_count(), 6000u);
    EXPECT_GE(m.diameter, 120.f);
    EXPECT_LE(m.diameter, 220.f);
    EXPECT_LT(m.centre.norm(), 1e-3f);  // model frame at the bounding-box centre
    ASSERT_EQ(m.parts.size(), 1u);
    EXPECT_EQ(m.parts[0].texture, 0);
    ASSERT_EQ(m.textures.size(), 1u);
    EXPECT_EQ(m.texcoords.size(), m.vertex_count());
    for (const auto& uv : m.texcoords) ASSERT_TRUE(uv.minCoeff() >= 0 && uv.maxCoeff() <= 1);
  }
}

TEST(ProceduralObjects, AreClosedAndFaceOutwards) {
  for (const auto& o : objects()) {
    const Mesh& m = o.mesh;
    SCOPED_TRACE(o.name);
    // Weld by position (patch borders duplicate vertices for their own texture coordinates).
    std::map<std::tuple<long, long, long>, uint32_t> weld;
    std::vector<uint32_t> id(m.vertex_count());
    for (size_t v = 0; v < m.vertex_count(); ++v) {
      const Eigen::Vector3f& p = m.positions[v];
      const auto key =
          std::make_tuple(std::lround(p.x() * 100), std::lround(p.y() * 100), std::lround(p.z() * 100));
      id[v] = weld.emplace(key, uint32_t(weld.size())).first->second;
    }
    std::map<std::pair<uint32_t, uint32_t>, int> edges;
    double volume = 0, outward = 0;
    size_t agree = 0;
    for (size_t t = 0; t < m.indices.size(); t += 3) {
      const uint32_t a = m.indices[t], b = m.indices[t + 1], c = m.indices[t + 2];
      for (auto [x, y] : {std::pair{a, b}, std::pair{b, c}, std::pair{c, a}})
        ++edges[std::minmax(id[x], id[y])];
      const Eigen::Vector3f &pa = m.positions[a], &pb = m.positions[b], &pc = m.positions[c];
      const Eigen::Vector3f cr = (pb - pa).cross(pc - pa);
      ASSERT_GT(cr.norm(), 1e-6f) << "degenerate triangle " << t / 3;
      volume += double(pa.dot(pb.cross(pc))) / 6;  // signed: positive when wound outwards
      agree += cr.dot(m.normals[a] + m.normals[b] + m.normals[c]) > 0;
      for (uint32_t v : {a, b, c}) outward += m.normals[v].dot(m.positions[v] - m.centre);
    }
    size_t open = 0;
    for (const auto& [e, n] : edges) open += n == 1;
    // Open edges only where parts meet (dropped buried triangles): a small share of all edges.
    EXPECT_LT(double(open) / edges.size(), 0.06) << open << " of " << edges.size();
    EXPECT_EQ(agree, m.triangle_count()) << "winding and normals disagree";
    EXPECT_GT(outward, 0);
    // Positive and comparable to the bounding box (not a thin shell turned inside out).
    const Eigen::Vector3f size = m.bbox_max - m.bbox_min;
    EXPECT_GT(volume, 0.1 * size.prod());
    EXPECT_LT(volume, size.prod());
  }
}

TEST(ProceduralObjects, DifferInShapeAndColour) {
  std::vector<Eigen::Vector3f> mean_colour, extent;
  for (const auto& o : objects()) {
    Eigen::Vector3f sum = Eigen::Vector3f::Zero();
    for (size_t v = 0; v < o.mesh.vertex_count(); ++v) sum += albedo(o.mesh, v);
    mean_colour.push_back(sum / float(o.mesh.vertex_count()));
    Eigen::Vector3f e = o.mesh.bbox_max - o.mesh.bbox_min;
    std::sort(e.data(), e.data() + 3);  // orientation-free
    extent.push_back(e);
  }
  for (size_t i = 0; i < objects().size(); ++i)
    for (size_t j = i + 1; j < objects().size(); ++j) {
      SCOPED_TRACE(objects()[i].name + " vs " + objects()[j].name);
      EXPECT_GT((mean_colour[i] - mean_colour[j]).norm(), 0.1f);
      EXPECT_GT((extent[i] - extent[j]).cwiseAbs().maxCoeff(), 10.f);
    }
}

TEST(ProceduralObjects, GltfRoundTrip) {
  TempDir dir;
  for (const char* ext : {".gltf", ".glb"})
    for (const auto& o : objects()) {
      if (std::string(ext) == ".glb" && &o != &objects()[0]) continue;  // one binary file is enough
      const Mesh& m = o.mesh;
      SCOPED_TRACE(o.name + ext);
      const fs::path file = dir.path / (o.name + ext);
      save_gltf(m, file.string());
      EXPECT_FALSE(fs::exists(file.string() + ".tmp"));
      const Mesh r = load_model(file.string());
      ASSERT_EQ(r.vertex_count(), m.vertex_count());
      EXPECT_EQ(r.indices, m.indices);
      float dp = 0, dn = 0, dt = 0, dc = 0;
      for (size_t v = 0; v < m.vertex_count(); ++v) {
        dp = std::max(dp, (r.positions[v] - m.positions[v]).norm());
        dn = std::max(dn, (r.normals[v] - m.normals[v]).norm());
        dt = std::max(dt, (r.texcoords[v] - m.texcoords[v]).norm());
        dc = std::max(dc, (r.colors[v] - m.colors[v]).norm());
      }
      EXPECT_LT(dp, 1e-3f);  // mm, after mm -> m -> mm in float
      EXPECT_LT(dn, 1e-6f);
      EXPECT_LT(dt, 1e-7f);
      EXPECT_EQ(dc, 0.f);
      ASSERT_EQ(r.parts.size(), 1u);
      EXPECT_EQ(r.parts[0].texture, 0);
      ASSERT_EQ(r.textures.size(), 1u);
      EXPECT_EQ(cv::norm(r.textures[0], m.textures[0], cv::NORM_INF), 0);  // PNG is lossless
      EXPECT_NEAR(r.diameter, m.diameter, 1e-3f);
    }
  // A coloured, untextured mesh keeps its colours (COLOR_0) too.
  Mesh s = test::sphere(50, 2);
  for (size_t v = 0; v < s.vertex_count(); ++v) s.colors[v] = Eigen::Vector3f(0.25f, float(v % 7) / 7, 1);
  save_gltf(s, (dir.path / "sphere.gltf").string());
  const Mesh r = load_model((dir.path / "sphere.gltf").string());
  ASSERT_EQ(r.vertex_count(), s.vertex_count());
  for (size_t v = 0; v < s.vertex_count(); ++v) ASSERT_LT((r.colors[v] - s.colors[v]).norm(), 1e-6f);
  EXPECT_TRUE(r.texcoords.empty());
}

TEST(ProceduralObjects, RenderTexturedAndVaried) {
  Renderer renderer(test::device());
  for (const auto& o : objects()) {
    SCOPED_TRACE(o.name);
    auto gpu = renderer.upload(o.mesh);
    Camera cam;  // LineMOD's camera at 640x480
    const Eigen::Vector3d dirs[3] = {{0, -1, 0.6}, {1, 0.3, 0.4}, {-0.5, 0.8, 0.9}};
    for (const auto& d : dirs) {
      const Pose p = look_at(600 * d.normalized(), Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitZ());
      // Unlit: the colours counted below come from the texture alone, not from shading.
      RenderOptions opt;
      opt.shading.unlit = true;
      const Frame f = renderer.render(cam, {Object{gpu, p.R, p.t, 1, 1}}, opt);
      std::set<uint32_t> colours;
      size_t pixels = 0;
      for (int y = 0; y < f.rgb.rows; ++y)
        for (int x = 0; x < f.rgb.cols; ++x)
          if (f.instance_id.at<uint16_t>(y, x)) {
            const cv::Vec3b c = f.rgb.at<cv::Vec3b>(y, x);
            colours.insert(uint32_t(c[0] >> 3) << 10 | uint32_t(c[1] >> 3) << 5 | uint32_t(c[2] >> 3));
            ++pixels;
          }
      EXPECT_GT(pixels, 5000u);
      // Distinct albedos at 5 bits per channel: a handful of flat colours would give a handful.
      EXPECT_GE(colours.size(), 150u);
    }
  }
}

// The committed assets/objects must be what `dpod make-objects` writes today (with float tolerance, in case
// another libm rounds a sine differently), with a models_info.json that train reads.
TEST(ProceduralObjects, ShippedAssetsMatchTheGenerator) {
  const fs::path dir = fs::path(__FILE__).parent_path() / ".." / ".." / "assets" / "objects";
  if (!fs::exists(dir / "models_info.json"))
    GTEST_SKIP() << "no " << dir << " (source tree not beside the test)";
  const auto sources = list_model_sources(dir.string());
  const auto info = pose::read_models_info((dir / "models_info.json").string());
  ASSERT_EQ(sources.size(), objects().size());
  for (size_t i = 0; i < sources.size(); ++i) {
    const Mesh& m = objects()[i].mesh;
    SCOPED_TRACE(sources[i].path);
    EXPECT_EQ(sources[i].obj_id, int(i + 1));
    const Mesh r = load_model(sources[i].path);
    // Rebuilt bit for bit where the arithmetic is the same (renderer/CMakeLists.txt turns off FMA
    // contraction for the generator); another libm may still move a vertex by an ulp and flip whether a
    // triangle on a junction counts as buried, so allow a few triangles and compare vertices when aligned.
    EXPECT_NEAR(double(r.triangle_count()), double(m.triangle_count()), 0.01 * m.triangle_count());
    EXPECT_NEAR(r.diameter, m.diameter, 0.05f);
    if (r.vertex_count() == m.vertex_count()) {
      float dp = 0;
      for (size_t v = 0; v < m.vertex_count(); ++v)
        dp = std::max(dp, (r.positions[v] - m.positions[v]).norm());
      EXPECT_LT(dp, 1e-2f);
    }
    ASSERT_EQ(r.textures.size(), 1u);
    ASSERT_EQ(r.textures[0].size(), m.textures[0].size());
    cv::Mat diff;
    cv::absdiff(r.textures[0], m.textures[0], diff);
    EXPECT_LT(cv::mean(diff)[0], 0.5);
    ASSERT_TRUE(info.count(int(i + 1)));
    const pose::ModelInfo& mi = info.at(int(i + 1));
    EXPECT_NEAR(mi.diameter, m.diameter, 0.01);
    EXPECT_FALSE(mi.symmetric());
    for (int k = 0; k < 3; ++k) {
      EXPECT_NEAR(mi.min[k], m.bbox_min[k], 0.01);
      EXPECT_NEAR(mi.size[k], m.bbox_max[k] - m.bbox_min[k], 0.01);
    }
  }
}

}  // namespace
}  // namespace dpod::render

// The distractors of synthetic training data: deterministic per seed, different across seeds, closed
// shapes of the documented size with their own texture.
TEST(ProceduralObjects, DistractorsAreDeterministicShapesOfTheirSize) {
  using dpod::render::build_distractors;
  const std::vector<dpod::render::Mesh> a = build_distractors(8, 3), b = build_distractors(8, 3),
                                        c = build_distractors(8, 4);
  ASSERT_EQ(a.size(), 8u);
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].positions.size(), b[i].positions.size());
    for (size_t k = 0; k < a[i].positions.size(); ++k) ASSERT_EQ(a[i].positions[k], b[i].positions[k]);
    EXPECT_GE(a[i].diameter, 40.f) << i;
    EXPECT_LE(a[i].diameter, 600.f) << i;
    EXPECT_GT(a[i].indices.size(), 3u * 50) << i;
    EXPECT_EQ(a[i].textures.size(), 1u) << i;
  }
  bool differ = false;
  for (size_t i = 0; i < a.size(); ++i) differ |= a[i].positions.size() != c[i].positions.size();
  EXPECT_TRUE(differ);
}
