// BOP IO: the result CSV round trip, small hand-written dataset files, and the real LM-O files in
// $DPOD_SHARED/datasets/lmo when that folder exists.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "pose/bop_io.h"
#include "pose/synthetic.h"

using namespace dpod::pose;
namespace fs = std::filesystem;

namespace {

fs::path scratch_dir() {
  const fs::path d = fs::temp_directory_path() / ("dpod_pose_test_" + std::to_string(::getpid()));
  fs::create_directories(d);
  return d;
}

void write_file(const fs::path& p, const std::string& text) {
  std::ofstream(p) << text;
}

// The LM-O folder, or empty when DPOD_SHARED is unset or does not hold it.
fs::path lmo_dir() {
  const char* shared = std::getenv("DPOD_SHARED");
  if (!shared) return {};
  const fs::path d = fs::path(shared) / "datasets" / "lmo";
  return fs::is_directory(d) ? d : fs::path();
}

}  // namespace

TEST(BopCsv, RoundTripIsExact) {
  std::vector<BopResult> in;
  for (int k = 0; k < 5; ++k) {
    BopResult r;
    r.scene_id = 2;
    r.im_id = 3 + k;
    r.obj_id = k + 1;
    r.score = 0.1 * k + 1.0 / 3;
    r.R = random_rotation(k);
    r.t = Eigen::Vector3d(100.0 / 7 * k, -12.345678901234, 987.654321);
    r.time_s = k == 0 ? -1 : 0.0123 * k;
    in.push_back(r);
  }
  const fs::path file = scratch_dir() / "results.csv";
  write_bop_results(file.string(), in);
  std::ifstream f(file);
  std::string header;
  std::getline(f, header);
  EXPECT_EQ(header, "scene_id,im_id,obj_id,score,R,t,time");
  const std::vector<BopResult> out = read_bop_results(file.string());
  ASSERT_EQ(out.size(), in.size());
  for (size_t i = 0; i < in.size(); ++i) {
    EXPECT_EQ(out[i].scene_id, in[i].scene_id);
    EXPECT_EQ(out[i].im_id, in[i].im_id);
    EXPECT_EQ(out[i].obj_id, in[i].obj_id);
    EXPECT_EQ(out[i].score, in[i].score);
    EXPECT_EQ(out[i].R, in[i].R);
    EXPECT_EQ(out[i].t, in[i].t);
    EXPECT_EQ(out[i].time_s, in[i].time_s);
  }
  fs::remove_all(file.parent_path());
}

TEST(BopCsv, ReadsTheChallengeLayoutAndRejectsBrokenLines) {
  // R row-major: the second number is R(0, 1).
  const auto r = parse_bop_results(
      "scene_id,im_id,obj_id,score,R,t,time\r\n"
      "2,3,1,0.5,1 2 3 4 5 6 7 8 9,10.5 -20 800,0.25\r\n");
  ASSERT_EQ(r.size(), 1u);
  EXPECT_EQ(r[0].R(0, 1), 2);
  EXPECT_EQ(r[0].R(2, 0), 7);
  EXPECT_EQ(r[0].t, Eigen::Vector3d(10.5, -20, 800));
  EXPECT_EQ(r[0].time_s, 0.25);
  EXPECT_THROW(parse_bop_results("2,3,1,0.5,1 2 3 4 5 6 7 8,1 2 3,1\n"), std::runtime_error);  // 8 numbers
  EXPECT_THROW(parse_bop_results("2,3,1,0.5,1 2 3 4 5 6 7 8 9,1 2 3\n"), std::runtime_error);  // 6 fields
  EXPECT_THROW(parse_bop_results("2,3,x,0.5,1 2 3 4 5 6 7 8 9,1 2 3,1\n"), std::runtime_error);
  EXPECT_THROW(read_bop_results("/nonexistent/results.csv"), std::runtime_error);
  // Ids are whole numbers in int's range: "1.5" was truncated to 1 and "1e30" converted with undefined
  // behaviour (found by tests/fuzz/fuzz_results_csv under UBSan).
  EXPECT_EQ(parse_bop_results("2,3.0,1,0.5,1 2 3 4 5 6 7 8 9,1 2 3,1\n").at(0).im_id, 3);
  for (const char* id : {"1.5", "1e30", "-1", "2147483648", "nan"}) {
    try {
      parse_bop_results(std::string("2,") + id + ",1,0.5,1 2 3 4 5 6 7 8 9,1 2 3,1\n", "r.csv");
      ADD_FAILURE() << "im_id " << id << " was accepted";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("r.csv:1: im_id"), std::string::npos) << e.what();
    }
  }
}

TEST(BopJson, ModelsInfoSymmetriesAndSceneFiles) {
  const fs::path d = scratch_dir();
  write_file(d / "models_info.json", R"({
    "1": {"diameter": 102.5, "min_x": -1, "min_y": -2, "min_z": -3, "size_x": 2, "size_y": 4, "size_z": 6},
    "10": {"diameter": 164.6, "symmetries_discrete": [[-1, 0, 0, 0.5, 0, -1, 0, 0.7, 0, 0, 1, 0, 0, 0, 0, 1]]},
    "11": {"diameter": 50, "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}})");
  const auto info = read_models_info((d / "models_info.json").string());
  ASSERT_EQ(info.size(), 3u);
  EXPECT_FALSE(info.at(1).symmetric());
  EXPECT_DOUBLE_EQ(info.at(1).diameter, 102.5);
  EXPECT_EQ(info.at(1).size, Eigen::Vector3d(2, 4, 6));
  EXPECT_TRUE(info.at(10).symmetric());
  ASSERT_EQ(info.at(10).symmetries_discrete.size(), 1u);
  EXPECT_EQ(info.at(10).symmetries_discrete[0](0, 3), 0.5);  // row-major: translation in the last column
  EXPECT_EQ(info.at(10).symmetries_discrete[0](1, 1), -1);
  EXPECT_TRUE(info.at(11).symmetric());
  EXPECT_EQ(info.at(11).symmetries_continuous[0].axis, Eigen::Vector3d(0, 0, 1));

  write_file(d / "scene_gt.json", R"({"3": [{"cam_R_m2c": [1, 0, 0, 0, 0, -1, 0, 1, 0],
    "cam_t_m2c": [1, 2, 800], "obj_id": 5}]})");
  const auto gt = read_scene_gt((d / "scene_gt.json").string());
  ASSERT_EQ(gt.at(3).size(), 1u);
  EXPECT_EQ(gt.at(3)[0].obj_id, 5);
  EXPECT_EQ(gt.at(3)[0].R(1, 2), -1);
  EXPECT_EQ(gt.at(3)[0].t, Eigen::Vector3d(1, 2, 800));

  write_file(d / "bad_gt.json",
             R"({"3": [{"cam_R_m2c": [1, 0, 0], "cam_t_m2c": [1, 2, 800], "obj_id": 5}]})");
  EXPECT_THROW(read_scene_gt((d / "bad_gt.json").string()), std::runtime_error);
  write_file(d / "bad_key.json", R"({"three": []})");
  EXPECT_THROW(read_scene_gt((d / "bad_key.json").string()), std::runtime_error);
  // An integer field holding a float past int's range is refused, not cast (fuzzing: undefined behaviour).
  write_file(d / "huge_bbox.json", R"({"0": [{"bbox_obj": [1, 2, 3, 4], "bbox_visib": [1, 2, 2.04e56, 4]}]})");
  try {
    read_scene_gt_info((d / "huge_bbox.json").string());
    ADD_FAILURE() << "a bbox of 2.04e56 was read";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("expected an integer, got 2.04e+56"), std::string::npos) << e.what();
  }
  // A key with a line break is named escaped: the refusal stays one line (fuzzing found two).
  write_file(d / "newline_key.json", R"({"3\n4": []})");
  try {
    read_scene_gt((d / "newline_key.json").string());
    ADD_FAILURE() << "a key with a line break was read as an id";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_EQ(what.find('\n'), std::string::npos) << what;
    EXPECT_NE(what.find("key \"3\\n4\" is not an integer id"), std::string::npos) << what;
  }
  EXPECT_THROW(read_models_info((d / "missing.json").string()), std::runtime_error);
  fs::remove_all(d);
}

// --camera takes BOP's camera.json; anything else (e.g. a scene_camera.json entry) is named as such.
TEST(BopJson, CameraFileIsCheckedAndNamesWhatIsMissing) {
  const fs::path d = scratch_dir();
  write_file(d / "camera.json", R"({"cx": 325.3, "cy": 242.0, "depth_scale": 0.1, "fx": 572.4, "fy": 573.6,
    "height": 480, "width": 640})");
  const CameraInfo c = read_camera((d / "camera.json").string());
  EXPECT_EQ(c.K(0, 0), 572.4);
  EXPECT_EQ(c.K(1, 1), 573.6);
  EXPECT_EQ(c.K(0, 2), 325.3);
  EXPECT_EQ(c.K(1, 2), 242.0);
  EXPECT_EQ(c.K(0, 1), 0.0);
  EXPECT_EQ(c.K(2, 2), 1.0);
  EXPECT_EQ(c.width, 640);
  EXPECT_EQ(c.height, 480);
  EXPECT_EQ(c.depth_scale, 0.1);

  auto message = [&](const std::string& name, const std::string& text) {
    write_file(d / name, text);
    try {
      read_camera((d / name).string());
    } catch (const std::runtime_error& e) {
      return std::string(e.what());
    }
    return std::string("(no exception)");
  };
  const std::string cam_k = message("scene_camera.json", R"({"cam_K": [572, 0, 325, 0, 573, 242, 0, 0, 1]})");
  EXPECT_NE(cam_k.find("scene_camera.json: not a BOP camera.json"), std::string::npos) << cam_k;
  EXPECT_NE(cam_k.find("\"fx\" is missing"), std::string::npos) << cam_k;
  const std::string text = message("text_fy.json", R"({"fx": 1, "fy": "2", "cx": 0, "cy": 0, "width": 4,
    "height": 4})");
  EXPECT_NE(text.find("\"fy\" is missing or not a number"), std::string::npos) << text;
  const std::string neg = message("negative.json", R"({"fx": -1, "fy": 2, "cx": 0, "cy": 0, "width": 4,
    "height": 4})");
  EXPECT_NE(neg.find("must be positive"), std::string::npos) << neg;
  EXPECT_NE(message("list.json", "[1, 2]").find("not a BOP camera.json"), std::string::npos);
  fs::remove_all(d);
}

TEST(BopLmo, ReadsTheSharedDataset) {
  const fs::path lmo = lmo_dir();
  if (lmo.empty()) GTEST_SKIP() << "DPOD_SHARED unset or without datasets/lmo: no LM-O files to read";
  const auto info = read_models_info((lmo / "models" / "models_info.json").string());
  ASSERT_EQ(info.size(), 8u);
  for (int id : {1, 5, 6, 8, 9, 10, 11, 12}) ASSERT_TRUE(info.count(id)) << id;
  EXPECT_NEAR(info.at(1).diameter, 102.099, 1e-9);
  EXPECT_FALSE(info.at(1).symmetric());
  EXPECT_TRUE(info.at(10).symmetric());  // eggbox
  EXPECT_TRUE(info.at(11).symmetric());  // glue
  int symmetric = 0;
  for (const auto& [id, m] : info) symmetric += m.symmetric();
  EXPECT_EQ(symmetric, 2);

  const CameraInfo cam = read_camera((lmo / "camera.json").string());
  EXPECT_EQ(cam.width, 640);
  EXPECT_EQ(cam.height, 480);
  EXPECT_NEAR(cam.K(0, 0), 572.4114, 1e-9);
  EXPECT_NEAR(cam.K(1, 2), 242.04899, 1e-9);

  const fs::path scene = lmo / "test" / "000002";
  const auto gt = read_scene_gt((scene / "scene_gt.json").string());
  const auto gt_info = read_scene_gt_info((scene / "scene_gt_info.json").string());
  const auto cams = read_scene_camera((scene / "scene_camera.json").string());
  EXPECT_EQ(gt.size(), 100u);
  EXPECT_EQ(cams.size(), 100u);
  size_t instances = 0;
  for (const auto& [im, poses] : gt) {
    instances += poses.size();
    ASSERT_EQ(gt_info.at(im).size(), poses.size()) << "im " << im;
    EXPECT_EQ(cams.at(im).K, cam.K);
    for (const auto& p : poses) {
      // LM-O's ground-truth rotations are orthonormal only to ~3e-3 (as published), hence the tolerance.
      EXPECT_NEAR((p.R.transpose() * p.R - Eigen::Matrix3d::Identity()).norm(), 0, 1e-2);
      EXPECT_GT(p.t.z(), 300);  // BOP: objects 346-1500 mm away
    }
  }
  EXPECT_EQ(instances, 778u);  // as SOURCE.md states
  const GtPose& first = gt.at(3).front();
  EXPECT_EQ(first.obj_id, 1);
  EXPECT_NEAR(first.t.x(), 161.68945982, 1e-9);
  EXPECT_NEAR(first.R(0, 1), 0.47867615, 1e-12);

  const auto targets = read_test_targets((lmo / "test_targets_bop19.json").string());
  EXPECT_EQ(targets.size(), 737u);
  EXPECT_EQ(targets.front().scene_id, 2);
  EXPECT_EQ(targets.front().im_id, 3);
  for (const auto& t : targets) EXPECT_TRUE(info.count(t.obj_id)) << t.obj_id;
}
