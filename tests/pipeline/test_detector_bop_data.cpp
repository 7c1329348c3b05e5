// The detector's real-image training data (pipeline/detector_bop_data.h) on the small BOP dataset of
// plane_dataset.h: the images resized to the network's input as inference resizes them, the ID mask where
// the GT pose projects at the scaled intrinsics (checked against cv::projectPoints of the plane's corners),
// (u, v) only on the object, the batch slices it writes (and no other), occlusion by GT objects the
// detector does not know, and the split of the images as dpod eval makes it.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <map>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <set>

#include "plane_dataset.h"
#include "renderer/correspondence.h"
#include "pipeline/detector_bop_data.h"

using namespace dpod;
using namespace dpod::render;
namespace fs = std::filesystem;
using test::PlaneDataset;
using test::small_camera;

namespace {

constexpr int kNetW = 80, kNetH = 60;  // half the dataset's 160 x 120
constexpr uint16_t kClass = 2;

// obj 4's model: a 30 mm square, written where the dataset's models go.
void write_obj4_model(const PlaneDataset& d) {
  fs::create_directories(d.dir / "models");
  std::ofstream(d.dir / "models" / "obj_000004.ply")
      << "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
         "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
         "-15 -15 0\n15 -15 0\n15 15 0\n-15 15 0\n3 0 1 2\n3 0 2 3\n";
}

// Moves every image's obj 4 to `t` (identity rotation).
void move_obj4(const PlaneDataset& d, const Eigen::Vector3d& t) {
  const fs::path path = d.dir / "test" / "000001" / "scene_gt.json";
  nlohmann::json gt = nlohmann::json::parse(std::ifstream(path));
  for (auto& [key, list] : gt.items())
    for (auto& g : list)
      if (g["obj_id"] == 4)
        g["cam_R_m2c"] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, g["cam_t_m2c"] = {t.x(), t.y(), t.z()};
  std::ofstream(path) << gt.dump();
}

struct Batch {
  vk::Tensor image, mask, u, v;
  explicit Batch(vk::Device& dev, int B)
      : image(dev, {B, 3, kNetH, kNetW}),
        mask(dev, {B, 1, kNetH, kNetW}),
        u(dev, {B, 1, kNetH, kNetW}),
        v(dev, {B, 1, kNetH, kNetW}) {
    for (vk::Tensor* t : {&image, &mask, &u, &v}) t->upload(std::vector<float>(t->numel(), -1.f));
  }
};

// The message of the error a fill() of one image throws ("" when it throws none).
std::string fill_error(vk::Device& dev, BopDetectorData& data) {
  Batch b(dev, 1);
  std::mt19937_64 rng(1);
  try {
    data.fill(1, 0, b.image, b.mask, b.u, b.v, rng);
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

BopDetectorData plane_data(PlaneDataset& d, BopTrainingSource source) {
  const CorrespondenceModel cm = make_correspondence_model(d.mesh, CorrespondenceOptions{});
  return BopDetectorData(d.renderer, source, {make_synth_object(d.renderer, cm, kClass)}, {3}, kNetW, kNetH);
}

// Image `i`'s plane corners projected with the dataset's K, then mapped to the input size as cv::resize
// maps pixel centres (x' = (x + 0.5) s - 0.5).
cv::Rect2d projected_box(const PlaneDataset& d, int i) {
  std::vector<cv::Point3f> corners = {{-40, -40, 0}, {40, -40, 0}, {40, 40, 0}, {-40, 40, 0}};
  cv::Mat K, R, rvec, tvec;
  cv::eigen2cv(small_camera().K(), K);
  cv::eigen2cv(d.poses[size_t(i)].R, R);
  cv::Rodrigues(R, rvec);
  cv::eigen2cv(d.poses[size_t(i)].t, tvec);
  std::vector<cv::Point2f> px;
  cv::projectPoints(corners, rvec, tvec, K, cv::noArray(), px);
  double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
  for (const auto& p : px) {
    const double x = (p.x + 0.5) * kNetW / test::kW - 0.5, y = (p.y + 0.5) * kNetH / test::kH - 0.5;
    x0 = std::min(x0, x), y0 = std::min(y0, y), x1 = std::max(x1, x), y1 = std::max(y1, y);
  }
  return {x0, y0, x1 - x0, y1 - y0};
}

}  // namespace

TEST(DetectorBopData, TargetsAreTheGtRenderAtTheNetworksInputSize) {
  PlaneDataset d;
  write_obj4_model(d);  // obj 4 (unknown to the detector) lies behind, at 800 mm
  BopDetectorData data = plane_data(d, d.source());
  EXPECT_EQ(data.images().size(), 5u);
  EXPECT_EQ(data.instance_count(), 5u);  // the detector keeps barely visible instances too
  Batch b(d.dev, 8);
  std::mt19937_64 rng(5);
  const std::vector<size_t> drawn = data.fill(6, 1, b.image, b.mask, b.u, b.v, rng);
  ASSERT_EQ(drawn.size(), 6u);
  const auto rgb = b.image.download(), mask = b.mask.download(), u = b.u.download(), v = b.v.download();
  const size_t P = size_t(kNetW) * kNetH;
  for (size_t k = 0; k < P; ++k) {  // slices 0 and 7 are not the data's
    for (size_t s : {size_t(0), size_t(7)}) {
      ASSERT_EQ(mask[s * P + k], -1.f);
      ASSERT_EQ(rgb[s * 3 * P + k], -1.f);
    }
  }
  std::set<size_t> images(drawn.begin(), drawn.end());
  EXPECT_GE(images.size(), 3u);
  for (size_t n = 0; n < drawn.size(); ++n) {
    const size_t slice = n + 1, i = drawn[n];
    ASSERT_EQ(data.images()[i].im_id, 10 + 7 * int(i));  // in im_id order, as the fixture wrote them
    cv::Mat small;
    cv::resize(d.bgr[i], small, cv::Size(kNetW, kNetH), 0, 0, cv::INTER_AREA);
    int on = 0, x0 = kNetW, y0 = kNetH, x1 = -1, y1 = -1;
    std::set<float> us;
    for (int y = 0; y < kNetH; ++y)
      for (int x = 0; x < kNetW; ++x) {
        const size_t k = size_t(y) * kNetW + x;
        for (int c = 0; c < 3; ++c)  // RGB planes of the BGR image, as inference feeds them
          ASSERT_FLOAT_EQ(rgb[(slice * 3 + c) * P + k], small.at<cv::Vec3b>(y, x)[2 - c] / 255.f);
        const float m = mask[slice * P + k];
        ASSERT_TRUE(m == 0.f || m == float(kClass)) << m;
        if (m == 0.f) {
          ASSERT_EQ(u[slice * P + k], 0.f);
          ASSERT_EQ(v[slice * P + k], 0.f);
          continue;
        }
        ++on, us.insert(u[slice * P + k]);
        ASSERT_GE(v[slice * P + k], 0.f);
        ASSERT_LE(v[slice * P + k], 255.f);
        x0 = std::min(x0, x), y0 = std::min(y0, y), x1 = std::max(x1, x), y1 = std::max(y1, y);
      }
    ASSERT_GT(on, 200) << "image " << i;
    EXPECT_GT(us.size(), 10u) << "image " << i;  // classes across the plane, not one value
    const cv::Rect2d box = projected_box(d, int(i));
    EXPECT_NEAR(x0, box.x, 1.0) << "image " << i;
    EXPECT_NEAR(y0, box.y, 1.0) << "image " << i;
    EXPECT_NEAR(x1, box.x + box.width, 1.0) << "image " << i;
    EXPECT_NEAR(y1, box.y + box.height, 1.0) << "image " << i;
  }
}

TEST(DetectorBopData, UnknownGtObjectsOccludeAsBackground) {
  PlaneDataset d;
  move_obj4(d, {0, 0, 300});  // in front of every plane, over the image centre
  {
    BopDetectorData data = plane_data(d, d.source());
    const std::string e = fill_error(d.dev, data);
    EXPECT_NE(e.find("obj_000004"), std::string::npos) << "no error for obj 4's missing model: " << e;
  }
  write_obj4_model(d);
  BopDetectorData data = plane_data(d, d.source());
  Batch b(d.dev, 5);
  std::mt19937_64 rng(2);
  const std::vector<size_t> drawn = data.fill(5, 0, b.image, b.mask, b.u, b.v, rng);
  const auto mask = b.mask.download();
  // obj 4's centre (the optical axis) at the input size; 30 mm at 300 mm is about 14 px across there.
  const Camera cam = small_camera();
  const int cx = int(std::lround((cam.cx + 0.5) / 2 - 0.5)), cy = int(std::lround((cam.cy + 0.5) / 2 - 0.5));
  for (size_t n = 0; n < drawn.size(); ++n) {
    const size_t P = size_t(kNetW) * kNetH, base = n * P;
    for (int y = cy - 5; y <= cy + 5; ++y)
      for (int x = cx - 5; x <= cx + 5; ++x)
        ASSERT_EQ(mask[base + size_t(y) * kNetW + x], 0.f)
            << "image " << drawn[n] << " at " << x << ", " << y;
    int plane = 0;
    for (size_t k = 0; k < P; ++k) plane += mask[base + k] == float(kClass);
    EXPECT_GT(plane, 50) << "image " << drawn[n];  // the plane around it stays labelled
  }
}

TEST(DetectorBopData, SplitsTheImagesAsEvalDoes) {
  PlaneDataset d;
  write_obj4_model(d);
  BopTrainingSource s = d.source();
  s.max_images = 3;
  EXPECT_EQ(plane_data(d, s).images().size(), 3u);
  s.max_images = 0, s.skip_images = 3;
  const BopDetectorData rest = plane_data(d, s);
  ASSERT_EQ(rest.images().size(), 2u);
  EXPECT_EQ(rest.images()[0].im_id, 10 + 7 * 3);
  const CorrespondenceModel cm = make_correspondence_model(d.mesh, CorrespondenceOptions{});
  try {  // a detector of objects the dataset does not show
    BopDetectorData none(d.renderer, d.source(), {make_synth_object(d.renderer, cm, kClass)}, {9}, kNetW,
                         kNetH);
    FAIL() << "no error without images of the detector's objects";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("no selected image"), std::string::npos) << e.what();
  }
}

// BOP's mask_visib files (SCENE/mask_visib/IM_GT.png) say what of an instance is visible: pixels the GT
// render gives the object but its mask marks hidden (by an occluder nobody annotated) become background.
// The plane is GT 1 in the odd images, so the masks must be found by GT index, not by object.
TEST(DetectorBopData, MaskVisibCutsWhatItsMaskHides) {
  PlaneDataset d;
  for (const char* file : {"scene_gt.json", "scene_gt_info.json"}) {  // obj 4 first in images 17 and 31
    const fs::path path = d.scene / file;
    nlohmann::json j = nlohmann::json::parse(std::ifstream(path));
    for (const char* key : {"17", "31"}) std::swap(j[key][0], j[key][1]);
    std::ofstream(path) << j.dump();
  }
  write_obj4_model(d);
  const size_t P = size_t(kNetW) * kNetH;
  // Each image's mask target, as a fill draws it.
  auto masks = [&](BopDetectorData& data, uint64_t seed) {
    Batch b(d.dev, 8);
    std::mt19937_64 rng(seed);
    const std::vector<size_t> drawn = data.fill(8, 0, b.image, b.mask, b.u, b.v, rng);
    const auto m = b.mask.download();
    std::map<size_t, std::vector<float>> out;
    for (size_t n = 0; n < drawn.size(); ++n)
      out[drawn[n]].assign(m.begin() + n * P, m.begin() + (n + 1) * P);
    return out;
  };
  BopDetectorData plain = plane_data(d, d.source());
  const auto before = masks(plain, 3);
  int left = 0;  // object pixels in the half the masks will hide: the cut must have something to cut
  for (const auto& [i, m] : before)
    for (int y = 0; y < kNetH; ++y)
      for (int x = 0; x < kNetW / 2; ++x) left += m[size_t(y) * kNetW + x] == float(kClass);
  ASSERT_GT(left, 100);
  ASSERT_TRUE(before.count(1) || before.count(3)) << "no image with the plane at GT 1 drawn";

  // The plane visible in the right half of the image only; obj 4's file is not an image, and the detector
  // does not know obj 4, so it must not be read. Nor is obj 4's model needed now: the masks stand for it.
  fs::create_directories(d.scene / "mask_visib");
  cv::Mat visib(test::kH, test::kW, CV_8U, cv::Scalar(255));
  visib.colRange(0, test::kW / 2).setTo(0);
  auto mask_name = [](int i, int gt) {
    char name[32];
    std::snprintf(name, sizeof name, "%06d_%06d.png", 10 + 7 * i, gt);
    return std::string(name);
  };
  for (int i = 0; i < 5; ++i) {
    const int plane_gt = i % 2;
    cv::imwrite((d.scene / "mask_visib" / mask_name(i, plane_gt)).string(), visib);
    std::ofstream(d.scene / "mask_visib" / mask_name(i, 1 - plane_gt)) << "not a png";
  }
  fs::remove(d.dir / "models" / "obj_000004.ply");
  BopDetectorData cut = plane_data(d, d.source());
  const auto after = masks(cut, 3);  // the same draws
  ASSERT_EQ(after.size(), before.size());
  for (const auto& [i, m] : after) {
    const std::vector<float>& was = before.at(i);
    for (int y = 0; y < kNetH; ++y)
      for (int x = 0; x < kNetW; ++x) {
        const size_t k = size_t(y) * kNetW + x;
        ASSERT_EQ(m[k], x < kNetW / 2 ? 0.f : was[k]) << "image " << i << " at " << x << ", " << y;
      }
  }

  // A scene with masks needs the mask of every known instance: a missing one is named.
  for (int i = 0; i < 5; ++i) fs::remove(d.scene / "mask_visib" / mask_name(i, i % 2));
  BopDetectorData missing = plane_data(d, d.source());
  std::string e = fill_error(d.dev, missing);
  EXPECT_NE(e.find("mask_visib"), std::string::npos) << "no error for a missing mask: " << e;
  EXPECT_NE(e.find("is missing"), std::string::npos) << e;
  // A mask of another size than its image is an error naming the file, not a silently shifted cut.
  cv::Mat small;
  cv::resize(visib, small, cv::Size(kNetW, kNetH), 0, 0, cv::INTER_NEAREST);
  for (int i = 0; i < 5; ++i) cv::imwrite((d.scene / "mask_visib" / mask_name(i, i % 2)).string(), small);
  BopDetectorData wrong = plane_data(d, d.source());
  e = fill_error(d.dev, wrong);
  EXPECT_NE(e.find("mask_visib"), std::string::npos) << "no error for a mask of the wrong size: " << e;
  EXPECT_NE(e.find("is 80x60"), std::string::npos) << e;
}

// Other BOP splits than test/ (--split): PBR renders come as train_pbr/SCENE/rgb/IM.jpg.
// A symmetric object's targets (SynthObject::symmetries given) are rendered at the canonical pose of its GT
// pose, as the synthetic images draw it: the plane (symmetric under a half turn about its normal) turned
// by that half turn gives the unturned plane's (u, v), where without the symmetry they differ.
TEST(DetectorBopData, SymmetricObjectsTargetsAtTheirCanonicalPoses) {
  PlaneDataset d;
  write_obj4_model(d);  // the unknown object behind
  const CorrespondenceModel cm = make_correspondence_model(d.mesh, CorrespondenceOptions{});
  Eigen::Matrix4d half_turn = Eigen::Matrix4d::Identity();
  half_turn(0, 0) = half_turn(1, 1) = -1;
  auto targets = [&](bool symmetric) {
    SynthObject o = make_synth_object(d.renderer, cm, kClass);
    if (symmetric) o.symmetries = {half_turn};
    BopDetectorData data(d.renderer, d.source(), {o}, {3}, kNetW, kNetH);
    Batch b(d.dev, 3);
    std::mt19937_64 rng(9);
    data.fill(3, 0, b.image, b.mask, b.u, b.v, rng);
    std::vector<float> uv = b.u.download(), v = b.v.download(), mask = b.mask.download();
    uv.insert(uv.end(), v.begin(), v.end());
    return std::make_pair(mask, uv);
  };
  const auto [mask0, uv0] = targets(false);  // the fixture's poses: tilts of a few tenths of a radian
  const fs::path path = d.dir / "test" / "000001" / "scene_gt.json";
  nlohmann::json gt = nlohmann::json::parse(std::ifstream(path));
  for (auto& [key, list] : gt.items())
    for (auto& g : list)
      if (g["obj_id"] == 3)
        for (int r = 0; r < 3; ++r)  // R -> R * Rz(pi): the first two columns negated
          for (int c = 0; c < 2; ++c) g["cam_R_m2c"][3 * r + c] = -g["cam_R_m2c"][3 * r + c].get<double>();
  std::ofstream(path) << gt.dump();
  const auto [mask_turned, uv_turned] = targets(false);
  const auto [mask_canonical, uv_canonical] = targets(true);
  EXPECT_EQ(mask_turned, mask0);  // the plane looks the same turned
  EXPECT_EQ(mask_canonical, mask0);
  size_t on = 0, turned_differs = 0, canonical_differs = 0;
  for (size_t k = 0; k < uv0.size(); ++k) {
    on += uv0[k] != 0;
    turned_differs += std::abs(uv_turned[k] - uv0[k]) > 1;
    canonical_differs += std::abs(uv_canonical[k] - uv0[k]) > 1;
  }
  ASSERT_GT(on, 500u);
  EXPECT_GT(turned_differs, on / 4);        // the half turn moves the (u, v) of the plane's points
  EXPECT_LT(canonical_differs, on / 100);   // the canonical pose takes them back (edge pixels aside)
}

TEST(DetectorBopData, ReadsOtherSplitsAndJpegImages) {
  PlaneDataset d("train_pbr", ".jpg");
  write_obj4_model(d);
  BopTrainingSource s = d.source();
  try {  // the default split is test/, which this dataset does not have
    plane_data(d, s);
    FAIL() << "no error for the missing test/ split";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("no test/ folder"), std::string::npos) << e.what();
  }
  s.split = "train_pbr";
  BopDetectorData data = plane_data(d, s);
  ASSERT_EQ(data.images().size(), 5u);
  const std::string path = data.images()[0].rgb_path;
  EXPECT_EQ(path.substr(path.size() - 4), ".jpg") << path;
  Batch b(d.dev, 3);
  std::mt19937_64 rng(4);
  const std::vector<size_t> drawn = data.fill(3, 0, b.image, b.mask, b.u, b.v, rng);
  const auto rgb = b.image.download();
  const size_t P = size_t(kNetW) * kNetH;
  for (size_t n = 0; n < drawn.size(); ++n) {
    cv::Mat small;
    cv::resize(d.bgr[drawn[n]], small, cv::Size(kNetW, kNetH), 0, 0, cv::INTER_AREA);
    double err = 0;
    for (int y = 0; y < kNetH; ++y)
      for (int x = 0; x < kNetW; ++x)
        for (int c = 0; c < 3; ++c)
          err += std::abs(rgb[(n * 3 + c) * P + size_t(y) * kNetW + x] -
                          small.at<cv::Vec3b>(y, x)[2 - c] / 255.0);
    EXPECT_LT(err / (3.0 * P), 0.02) << "image " << drawn[n];  // JPEG's loss, not another image
  }
  s.split = "../train_pbr";  // not a folder of the dataset
  EXPECT_THROW(plane_data(d, s), std::invalid_argument);
  EvalSelection sel;  // the bop19 targets list test images only
  sel.split = "train_pbr", sel.targets = EvalTargets::Bop19;
  EXPECT_THROW(load_eval_images(d.dir.string(), 1, sel), std::invalid_argument);
}
