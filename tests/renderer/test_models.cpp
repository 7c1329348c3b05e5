// Model loading: PLY (ASCII and binary) and glTF, and the errors for broken files.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "renderer/correspondence.h"
#include "renderer/model.h"
#include "support/test_meshes.h"

namespace fs = std::filesystem;

namespace dpod::render {
namespace {

// This process's scratch folder, removed when the test process exits (ctest runs each test in its own).
struct ScratchDir {
  fs::path path = fs::temp_directory_path() / ("dpod_render_tests_" + std::to_string(::getpid()));
  ~ScratchDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

std::string temp_file(const std::string& name, const std::string& content) {
  static ScratchDir dir;
  fs::create_directories(dir.path);
  fs::path p = dir.path / name;
  std::ofstream(p, std::ios::binary) << content;
  return p.string();
}

const std::string kHeader =
    "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
    "property uchar red\nproperty uchar green\nproperty uchar blue\nelement face 2\n"
    "property list uchar int vertex_indices\nend_header\n";
const std::string kVertices = "0 0 0 255 0 0\n10 0 0 0 255 0\n10 10 0 0 0 255\n0 10 0 255 255 255\n";

// Expects a ModelError whose message names the file and contains `problem`.
void expect_error(const std::string& path, const std::string& problem) {
  try {
    load_model(path);
    FAIL() << "no error for " << path;
  } catch (const ModelError& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(problem), std::string::npos) << e.what();
  }
}

TEST(Models, AsciiPly) {
  Mesh m = load_model(temp_file("quad.ply", kHeader + kVertices + "3 0 1 2\n3 0 2 3\n"));
  ASSERT_EQ(m.vertex_count(), 4u);
  ASSERT_EQ(m.triangle_count(), 2u);
  EXPECT_FLOAT_EQ(m.colors[1].y(), 1.f);
  EXPECT_NEAR(std::abs(m.normals[0].z()), 1.f, 1e-6);  // computed from the faces
  EXPECT_NEAR(m.diameter, std::sqrt(200.f), 1e-4);
  EXPECT_EQ(m.centre, Eigen::Vector3f(5, 5, 0));
}

TEST(Models, BinaryPlyWithQuadFace) {
  std::string h =
      "ply\nformat binary_little_endian 1.0\ncomment test\nelement vertex 4\nproperty float x\nproperty "
      "float y\n"
      "property float z\nproperty float nx\nproperty float ny\nproperty float nz\nelement face 1\n"
      "property list uchar uint vertex_indices\nend_header\n";
  std::string body;
  float v[4][6] = {{0, 0, 0, 0, 0, 1}, {1, 0, 0, 0, 0, 1}, {1, 1, 0, 0, 0, 1}, {0, 1, 0, 0, 0, 1}};
  body.append(reinterpret_cast<char*>(v), sizeof v);
  body.push_back(4);
  uint32_t idx[4] = {0, 1, 2, 3};
  body.append(reinterpret_cast<char*>(idx), sizeof idx);
  Mesh m = load_model(temp_file("bin.ply", h + body));
  EXPECT_EQ(m.triangle_count(), 2u);  // fan-triangulated
  EXPECT_EQ(m.colors[0], Eigen::Vector3f(1, 1, 1));
  // Truncated in the middle of the face list.
  expect_error(temp_file("bin_trunc.ply", h + body.substr(0, body.size() - 3)), "truncated in face 0");
}

TEST(Models, BrokenPlyFiles) {
  expect_error(temp_file("empty.ply", ""), "empty");
  expect_error(temp_file("notply.ply", "hello\n"), "not a PLY file");
  expect_error(temp_file("noheader.ply", "ply\nformat ascii 1.0\nelement vertex 4\n"), "end_header");
  expect_error(temp_file("trunc.ply", kHeader + kVertices.substr(0, 20)), "truncated in vertex");
  expect_error(temp_file("range.ply", kHeader + kVertices + "3 0 1 2\n3 0 2 7\n"),
               "face 1 references vertex 7 but there are only 4 vertices");
  expect_error(temp_file("nan.ply", kHeader + "0 0 0 1 1 1\nnan 0 0 1 1 1\n10 10 0 1 1 1\n0 10 0 1 1 1\n" +
                                        "3 0 1 2\n3 0 2 3\n"),
               "vertex 1 has a non-finite coordinate");
  expect_error(temp_file("inf.ply", kHeader + "0 0 0 1 1 1\n1 0 0 1 1 1\n10 inf 0 1 1 1\n0 10 0 1 1 1\n" +
                                        "3 0 1 2\n3 0 2 3\n"),
               "vertex 2 has a non-finite coordinate");
  expect_error(temp_file("garbage.ply", kHeader + "0 0 0 1 1 x\n"), "expected a number in vertex 0");
  // List counts and indices of a float type (fuzzing found a NaN count cast to int: undefined behaviour).
  const std::string float_lists = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                                  "property float z\nelement face 1\nproperty list float float vertex_indices\n"
                                  "end_header\n0 0 0\n1 0 0\n0 1 0\n";
  expect_error(temp_file("nan_count.ply", float_lists + "nan 0 1 2\n"), "face 0 has a bad list size");
  expect_error(temp_file("half_count.ply", float_lists + "2.5 0 1 2\n"), "face 0 has a bad list size");
  expect_error(temp_file("nan_index.ply", float_lists + "3 0 nan 2\n"), "face 0 references vertex nan");
  expect_error(temp_file("noface.ply",
                         "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                         "property float z\nend_header\n0 0 0\n"),
               "no faces");
  expect_error((fs::temp_directory_path() / "dpod_no_such_model.ply").string(), "cannot open");
  expect_error(temp_file("model.obj", "v 0 0 0\n"), "unknown model format");
}

// Headers that claim more elements than the data holds are refused, not read on into the next element or
// allocated: assimp 5.2.5 read the face lines as vertices here, and for 2e9 vertices allocated ~22 GB until
// the OOM killer ended it (docs/RESULTS.md, PLY: our reader or assimp).
TEST(Models, PlyHeaderCountsBeyondTheData) {
  std::string nine = kHeader;
  nine.replace(nine.find("vertex 4"), 8, "vertex 9");
  expect_error(temp_file("claims9.ply", nine + kVertices + "3 0 1 2\n3 0 2 3\n"), "truncated in vertex 5 of 9");
  const std::string h =
      "ply\nformat binary_little_endian 1.0\nelement vertex 2000000000\nproperty float x\nproperty float y\n"
      "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
  std::string body(3 * 3 * sizeof(float), '\0');
  body.push_back(3);
  body.append(3 * sizeof(int32_t), '\0');
  expect_error(temp_file("claims2e9.ply", h + body), "element 'vertex' count exceeds the file size");
}

// A minimal glTF: one triangle, its buffer as a base64 data URI, a node translating by 1 m along x.
std::string gltf(const std::string& node, const std::vector<float>& pos, const std::vector<uint16_t>& idx,
                 int index_count) {
  std::string bin(reinterpret_cast<const char*>(pos.data()), pos.size() * 4);
  bin.append(reinterpret_cast<const char*>(idx.data()), idx.size() * 2);
  static const char* b64 = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string enc;
  for (size_t i = 0; i < bin.size(); i += 3) {
    uint32_t n = uint8_t(bin[i]) << 16;
    if (i + 1 < bin.size()) n |= uint8_t(bin[i + 1]) << 8;
    if (i + 2 < bin.size()) n |= uint8_t(bin[i + 2]);
    enc += b64[(n >> 18) & 63];
    enc += b64[(n >> 12) & 63];
    enc += i + 1 < bin.size() ? b64[(n >> 6) & 63] : '=';
    enc += i + 2 < bin.size() ? b64[n & 63] : '=';
  }
  const size_t pb = pos.size() * 4, ib = idx.size() * 2;
  return R"({"asset":{"version":"2.0"},"scene":0,"scenes":[{"nodes":[0]}],"nodes":[)" + node +
         R"(],"meshes":[{"primitives":[{"attributes":{"POSITION":0},"indices":1}]}],)"
         R"("buffers":[{"byteLength":)" +
         std::to_string(pb + ib) + R"(,"uri":"data:application/octet-stream;base64,)" + enc +
         R"("}],)"
         R"("bufferViews":[{"buffer":0,"byteOffset":0,"byteLength":)" +
         std::to_string(pb) + R"(},{"buffer":0,"byteOffset":)" + std::to_string(pb) + R"(,"byteLength":)" +
         std::to_string(ib) + R"(}],"accessors":[{"bufferView":0,"componentType":5126,"count":)" +
         std::to_string(pos.size() / 3) +
         R"(,"type":"VEC3","max":[1,1,0],"min":[0,0,0]},{"bufferView":1,"componentType":5123,"count":)" +
         std::to_string(index_count) + R"(,"type":"SCALAR"}]})";
}

TEST(Models, GltfNodeTransformAndMetres) {
  Mesh m = load_model(temp_file("tri.gltf", gltf(R"({"mesh":0,"translation":[1,0,0]})",
                                                 {0, 0, 0, 0.1f, 0, 0, 0, 0.1f, 0}, {0, 1, 2}, 3)));
  ASSERT_EQ(m.vertex_count(), 3u);
  EXPECT_NEAR(m.positions[0].x(), 1000.f, 1e-3);  // 1 m -> 1000 mm
  EXPECT_NEAR(m.positions[1].x(), 1100.f, 1e-3);
  EXPECT_NEAR(m.positions[2].y(), 100.f, 1e-3);
  EXPECT_NEAR(std::abs(m.normals[0].z()), 1.f, 1e-6);
}

TEST(Models, BrokenGltfFiles) {
  const std::string node = R"({"mesh":0})";
  expect_error(temp_file("empty.gltf", ""), "empty");
  const std::string good = gltf(node, {0, 0, 0, 1, 0, 0, 0, 1, 0}, {0, 1, 2}, 3);
  expect_error(temp_file("trunc.gltf", good.substr(0, good.size() / 2)), "not a valid glTF");
  expect_error(temp_file("range.gltf", gltf(node, {0, 0, 0, 1, 0, 0, 0, 1, 0}, {0, 1, 5}, 3)),
               "references vertex 5 but the primitive has only 3 vertices");
  expect_error(temp_file("nan.gltf", gltf(node, {0, 0, 0, NAN, 0, 0, 0, 1, 0}, {0, 1, 2}, 3)),
               "vertex 1 has a non-finite coordinate");
  // An accessor claiming more indices than its bufferView holds.
  expect_error(temp_file("overrun.gltf", gltf(node, {0, 0, 0, 1, 0, 0, 0, 1, 0}, {0, 1, 2}, 300)),
               "past the end");
  expect_error(temp_file("garbage.glb", "glTF\x02\x00\x00\x00garbage"), "not a valid glTF");
}

// Broken and odd glTF samples from Debian's assimp-testmodels package, when installed.
TEST(Models, AssimpGltfSamples) {
  const fs::path dir = "/usr/share/assimp/models/glTF2";
  if (!fs::is_directory(dir)) GTEST_SKIP() << "apt-get install assimp-testmodels for the glTF sample files";
  expect_error((dir / "IndexOutOfRange/IndexOutOfRange.gltf").string(), "references vertex 255");
  expect_error((dir / "BoxWithInfinites-glTF-Binary/BoxWithInfinites.glb").string(), "non-finite coordinate");
  expect_error((dir / "RecursiveNodes/RecursiveNodes.gltf").string(), "a cycle?");
  expect_error((dir / "MissingBin/BoxTextured.gltf").string(), "not found");
  expect_error("/usr/share/assimp/models/glTF/TwoBoxes/TwoBoxes.gltf", "glTF 2.0 only");
  Mesh box = load_model((dir / "BoxTextured-glTF-Binary/BoxTextured.glb").string());
  EXPECT_EQ(box.triangle_count(), 12u);
  ASSERT_EQ(box.textures.size(), 1u);
  EXPECT_NEAR(box.diameter, 1000.f * std::sqrt(3.f), 0.1f);  // a 1 m cube, in mm
  // Every sample either loads or fails with a ModelError; nothing else escapes.
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    const std::string ext = e.path().extension().string();
    if (ext != ".gltf" && ext != ".glb") continue;
    try {
      load_model(e.path().string());
    } catch (const ModelError&) {
    }
  }
}

TEST(Models, CorrespondenceGltfRoundTrip) {
  CorrespondenceModel cm = make_correspondence_model(test::sphere(50.f, 2), Projection::Spherical);
  const std::string path = temp_file("corr.gltf", "");
  write_correspondence_gltf(cm, path);
  Mesh back = load_model(path);
  ASSERT_EQ(back.vertex_count(), cm.mesh.vertex_count());
  for (size_t i = 0; i < back.vertex_count(); ++i)
    ASSERT_LT((back.positions[i] - cm.mesh.positions[i]).norm(), 1e-3);
  ASSERT_EQ(back.textures.size(), 1u);
  EXPECT_EQ(back.textures[0].cols, 256);
  // The (u, v) code texture reads back in RGBA order, R = u and G = v (the PNG is decoded by OpenCV, which
  // gives BGR: gltf_reader's decode_image converts).
  ASSERT_EQ(back.textures[0].type(), CV_8UC4);
  for (int v : {0, 17, 255})
    for (int u : {0, 3, 200})
      EXPECT_EQ(back.textures[0].at<cv::Vec4b>(v, u), cv::Vec4b(u, v, 0, 255)) << u << "," << v;
}

}  // namespace
}  // namespace dpod::render
