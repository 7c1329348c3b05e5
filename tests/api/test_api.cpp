// The public C++ API (api/include/dpod/dpod.h), linked as a user links it (libdpod alone): its failures
// are dpod::Error with one line, images are taken by their stride and channel order, the renderer's maps
// are consistent with the poses given, and detection then refinement find rendered demo objects.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "dpod/dpod.h"

namespace fs = std::filesystem;

namespace {

const fs::path kAssets = fs::path(__FILE__).parent_path() / ".." / ".." / "assets";
// LineMOD's camera scaled to the demo model's 160 x 128.
const dpod::Matrix3 kK = {143.1029, 0, 81.3147, 0, 152.9521, 64.5469, 0, 0, 1};
constexpr int kW = 160, kH = 128;

dpod::Device& device() {
  static dpod::Device d;
  return d;
}

// The model seen from a direction (azimuth, elevation in radians) at t (camera frame, mm).
dpod::Pose view(double azimuth, double elevation, dpod::Vector3 t) {
  const double ex = std::cos(elevation) * std::cos(azimuth), ey = std::cos(elevation) * std::sin(azimuth),
               ez = std::sin(elevation);
  const double z[3] = {-ex, -ey, -ez};
  double x[3] = {-(0 * z[2] - 1 * z[1]), -(1 * z[0] - 0 * z[2]), 0};  // cross(-up, z) with up = +z
  const double n = std::hypot(x[0], x[1]);
  x[0] /= n, x[1] /= n;
  const double y[3] = {z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]};
  return {{x[0], x[1], x[2], y[0], y[1], y[2], z[0], z[1], z[2]}, t};
}

// Two demo objects rendered over mid grey with a little texture.
struct Scene {
  std::vector<std::uint8_t> rgb;
  std::vector<dpod::RenderItem> items;
};
Scene render_scene(dpod::Renderer& r) {
  Scene s;
  s.items = {{0, view(0.7, 0.8, {-60, 5, 520})}, {2, view(2.4, 0.6, {70, -10, 540})}};
  const dpod::RenderedMaps maps = r.render(s.items, kK, kW, kH);
  s.rgb = maps.rgb;
  for (size_t i = 0; i < maps.instance_id.size(); ++i)
    if (!maps.instance_id[i])
      for (int c = 0; c < 3; ++c)
        s.rgb[3 * i + size_t(c)] = std::uint8_t(110 + (i * 37 + size_t(c) * 11) % 40);
  return s;
}

dpod::Renderer demo_renderer() {
  dpod::Renderer r(device());
  for (int id = 1; id <= 4; ++id)
    r.load_model((kAssets / "objects" / ("obj_00000" + std::to_string(id) + ".gltf")).string(), id);
  return r;
}

template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const dpod::Error& e) {
    return e.what();
  } catch (...) {
    return "not a dpod::Error";
  }
  return "no error";
}

}  // namespace

TEST(Api, FailuresAreOneLineErrors) {
  if (!fs::exists(kAssets / "demo.dpod"))
    GTEST_SKIP() << "no " << kAssets << " (source tree not beside the test)";
  EXPECT_NE(
      error_of([] { dpod::Detector(device(), "/nonexistent/model.dpod"); }).find("/nonexistent/model.dpod"),
      std::string::npos);
  const fs::path corrupt = fs::temp_directory_path() / "dpod_api_corrupt.dpod";
  std::ofstream(corrupt) << "DPODNET not really";
  EXPECT_NE(error_of([&] { dpod::Detector(device(), corrupt.string()); }).find("dpod_api_corrupt.dpod"),
            std::string::npos);
  dpod::DetectorSettings zoom;  // a whole-image model is no zoom model
  zoom.zoom_model = (kAssets / "demo.dpod").string();
  EXPECT_NE(error_of([&] { dpod::Detector(device(), (kAssets / "demo.dpod").string(), zoom); })
                .find("demo.dpod: not a zoom model"),
            std::string::npos);
  dpod::Detector det(device(), (kAssets / "demo.dpod").string());
  std::vector<std::uint8_t> pixels(size_t(kW) * kH * 3, 0);
  dpod::ImageView image{pixels.data(), kW, kH, 0, dpod::ChannelOrder::RGB};
  EXPECT_EQ(error_of([&] { det.detect({nullptr, kW, kH}, kK); }), "the image has no data (null pointer)");
  EXPECT_NE(error_of([&] {
              det.detect({pixels.data(), kW, kH, kW * 3 - 1}, kK);
            }).find("stride"),
            std::string::npos);
  EXPECT_NE(error_of([&] {
              det.detect({pixels.data(), 0, kH}, kK);
            }).find("image size 0x128"),
            std::string::npos);
  dpod::Matrix3 bad = kK;
  bad[8] = 2;
  EXPECT_NE(error_of([&] { det.detect(image, bad); }).find("last row"), std::string::npos);
  bad = kK, bad[0] = NAN;
  EXPECT_NE(error_of([&] { det.detect(image, bad); }).find("not finite"), std::string::npos);
  dpod::Renderer r(device());
  EXPECT_NE(error_of([&] {
              r.render({{0, {}}}, kK, kW, kH);
            }).find("no model 0 (0 loaded)"),
            std::string::npos);
  EXPECT_NE(error_of([&] { r.load_model("/nonexistent/obj.ply"); }).find("/nonexistent/obj.ply"),
            std::string::npos);
  EXPECT_NE(error_of([&] { r.render({}, kK, 0, 5); }).find("size 0x5"), std::string::npos);
  EXPECT_NE(error_of([] { dpod::Device("no such device name"); }).find("no such device name"),
            std::string::npos);
}

TEST(Api, RenderedMapsHoldThePosesGiven) {
  if (!fs::exists(kAssets / "objects")) GTEST_SKIP() << "no " << kAssets;
  dpod::Renderer r = demo_renderer();
  const Scene s = render_scene(r);
  const dpod::RenderedMaps maps = r.render(s.items, kK, kW, kH);
  ASSERT_EQ(maps.rgb.size(), size_t(kW) * kH * 3);
  size_t seen[3] = {0, 0, 0};
  double worst = 0;
  for (size_t i = 0; i < maps.instance_id.size(); ++i) {
    const int inst = maps.instance_id[i];
    ASSERT_LE(inst, 2);
    ++seen[inst];
    if (!inst) continue;
    ASSERT_EQ(maps.object_id[i], inst == 1 ? 1 : 3);  // items 0 and 2 were loaded with ids 1 and 3
    // The xyz point, posed, projects to this pixel at this depth.
    const dpod::Pose& p = s.items[size_t(inst - 1)].pose;
    const float* X = &maps.xyz[3 * i];
    double c[3];
    for (int k = 0; k < 3; ++k)
      c[k] = p.R[size_t(3 * k)] * X[0] + p.R[size_t(3 * k + 1)] * X[1] + p.R[size_t(3 * k + 2)] * X[2] +
             p.t[size_t(k)];
    const double u = kK[0] * c[0] / c[2] + kK[2], v = kK[4] * c[1] / c[2] + kK[5];
    worst = std::max({worst, std::abs(u - double(i % kW)), std::abs(v - double(i / kW))});
    ASSERT_NEAR(c[2], maps.depth[i], 0.5);
  }
  EXPECT_GT(seen[1], 300u);
  EXPECT_GT(seen[2], 300u);
  EXPECT_LT(worst, 1.0);
}

TEST(Api, DetectsAndRefinesRenderedObjectsWhateverTheStrideAndChannelOrder) {
  if (!fs::exists(kAssets / "demo.dpod")) GTEST_SKIP() << "no " << kAssets;
  dpod::Renderer r = demo_renderer();
  const Scene s = render_scene(r);
  dpod::Detector det(device(), (kAssets / "demo.dpod").string());
  std::vector<dpod::Detection> found = det.detect({s.rgb.data(), kW, kH}, kK);
  // The same pixels as BGR rows padded to 512 bytes give the same detections.
  std::vector<std::uint8_t> padded(512 * kH, 0);
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x)
      for (int c = 0; c < 3; ++c)
        padded[size_t(y) * 512 + 3 * x + c] = s.rgb[3 * (size_t(y) * kW + x) + 2 - c];
  const auto again = det.detect({padded.data(), kW, kH, 512, dpod::ChannelOrder::BGR}, kK);
  ASSERT_EQ(found.size(), again.size());
  for (size_t i = 0; i < found.size(); ++i) EXPECT_EQ(found[i].pose.t, again[i].pose.t);
  EXPECT_GT(det.last_times().network, 0);

  dpod::Refiner ref(device(), (kAssets / "demo-refiner.dpod").string());
  EXPECT_EQ(ref.refine({s.rgb.data(), kW, kH}, kK, found, 10), int(found.size()));
  int correct = 0;
  for (const auto& item : s.items) {
    const int obj_id = item.model + 1;
    for (const auto& d : found)
      if (d.object_id == obj_id) {
        correct += dpod::metrics::correct(dpod::metrics::add(d.pose, item.pose, r.model_points(item.model)),
                                          r.model_diameter(item.model));
        break;  // the most confident
      }
  }
  EXPECT_EQ(correct, 2) << found.size() << " detections";
}
