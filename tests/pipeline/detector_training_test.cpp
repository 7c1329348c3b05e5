// The detector's training as a library: the typed settings (defaults in one place, every key written and
// read back, unknown keys kept, ranges refused with the flag's name) and a DetectorTraining session whose
// step k depends on k only, so that a resumed run trains on the batches an unbroken run would have.
#include <gtest/gtest.h>

#include "pipeline/detector_training.h"
#include "pipeline/settings_version.h"
#include "two_objects.h"

namespace dpod::render {
namespace {

using test::device;

TEST(DetectorTrainingSettings, RoundTripKeepsEveryKeyAndUnknownOnes) {
  DetectorTrainingSettings s;
  s.seed = 7, s.batch = 3, s.width = 160, s.height = 112, s.preset = "paper", s.encoder = "enc.dpod";
  s.projection = "cylindrical", s.backgrounds = "bg", s.occluders = "occ";
  s.min_distance = 500, s.max_distance = 1450, s.lr = 6e-4, s.uv_sigma = 2, s.head_lr_scale = 3;
  s.uv_pixels = 999, s.objects_per_image = 5, s.distractors = 8, s.max_occluders = 2;
  s.scale_jitter = 0.2, s.hue = 0.05, s.blur = 0.3, s.motion_blur = 0.25, s.view_scale = 2;
  s.bop.dataset = "lmo", s.real_fraction = 0.25, s.step = 12, s.steps = 40;
  s.json = {{"lr_changes", {{{"step", 3}, {"from", 1e-4}, {"to", 6e-4}}}}, {"custom", "kept"}};
  const nlohmann::json j = s.to_json();
  const DetectorTrainingSettings r = DetectorTrainingSettings::from_json(j);
  EXPECT_EQ(r.to_json(), j);
  EXPECT_EQ(r.seed, 7u);
  EXPECT_EQ(r.width, 160);
  EXPECT_EQ(r.height, 112);
  EXPECT_EQ(r.preset, "paper");
  EXPECT_EQ(r.encoder, "enc.dpod");
  EXPECT_DOUBLE_EQ(r.max_distance, 1450);
  EXPECT_DOUBLE_EQ(r.lr, 6e-4);
  EXPECT_EQ(r.uv_pixels, 999);
  EXPECT_EQ(r.objects_per_image, 5);
  EXPECT_DOUBLE_EQ(r.motion_blur, 0.25);
  EXPECT_DOUBLE_EQ(r.view_scale, 2);
  EXPECT_EQ(r.bop.dataset, "lmo");
  EXPECT_DOUBLE_EQ(r.real_fraction, 0.25);
  EXPECT_EQ(r.steps, 40);
  EXPECT_EQ(j["custom"], "kept");
  EXPECT_EQ(j["lr_changes"][0]["step"], 3);
}

// A model from before a setting existed reads as the setting's default; an empty record is the defaults.
TEST(DetectorTrainingSettings, AbsentKeysAreTheDefaults) {
  const DetectorTrainingSettings d = DetectorTrainingSettings::from_json({{"size", {96, 64}}});
  EXPECT_EQ(d.width, 96);
  EXPECT_EQ(d.batch, 4);
  EXPECT_DOUBLE_EQ(d.lr, 3e-4);
  EXPECT_DOUBLE_EQ(d.min_distance, 450);
  EXPECT_DOUBLE_EQ(d.max_distance, 1100);
  EXPECT_EQ(d.objects_per_image, 4);
  EXPECT_DOUBLE_EQ(d.view_scale, 1);
  EXPECT_FALSE(d.bop.enabled());
  const SynthConfig sc = d.synth_config(2);
  EXPECT_EQ(sc.max_objects, 2);  // capped at the object count
  EXPECT_EQ(sc.max_occluders, 0);  // no occluder folder
  EXPECT_FALSE(sc.K.has_value());
  EXPECT_THROW(DetectorTrainingSettings::from_json(nlohmann::json::array()), std::runtime_error);
}

// The settings carry their schema version: a model from a newer dpod is refused with one line naming the
// versions, one from before versioning (no key) reads, and what this dpod writes reads back.
TEST(DetectorTrainingSettings, SchemaVersionIsWrittenAndANewerOneRefused) {
  const nlohmann::json j = DetectorTrainingSettings{}.to_json();
  EXPECT_EQ(j.at("settings_version"), kSettingsVersion);
  EXPECT_NO_THROW(DetectorTrainingSettings::from_json(j));
  nlohmann::json older = j;
  older.erase("settings_version");
  EXPECT_NO_THROW(DetectorTrainingSettings::from_json(older));
  nlohmann::json newer = j;
  newer["settings_version"] = kSettingsVersion + 1;
  try {
    DetectorTrainingSettings::from_json(newer);
    FAIL() << "a newer schema was read";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("settings_version " + std::to_string(kSettingsVersion + 1) +
                                         " is newer"),
              std::string::npos)
        << e.what();
  }
  newer["settings_version"] = "one";
  EXPECT_THROW(DetectorTrainingSettings::from_json(newer), std::runtime_error);
}

TEST(DetectorTrainingSettings, ResolveRefusesOutOfRangeNamingTheFlag) {
  auto refused = [](auto change) {
    DetectorTrainingSettings s;
    change(s);
    try {
      s.resolve();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_NE(refused([](auto& s) { s.uv_sigma = 65; }).find("--uv-sigma"), std::string::npos);
  EXPECT_NE(refused([](auto& s) { s.distractors = 65; }).find("--distractors"), std::string::npos);
  EXPECT_NE(refused([](auto& s) { s.head_lr_scale = 0; }).find("--head-lr-scale"), std::string::npos);
  EXPECT_NE(refused([](auto& s) { s.view_scale = 1.3; }).find("--view-scale"), std::string::npos);
  EXPECT_NE(refused([](auto& s) { s.min_distance = 900, s.max_distance = 800; }).find("--distance"),
            std::string::npos);
  EXPECT_NE(refused([](auto& s) { s.view_scale = 2, s.bop.dataset = "lmo"; }).find("--dataset"),
            std::string::npos);
  EXPECT_EQ(refused([](auto& s) { s.view_scale = 2; }), "accepted");
  DetectorTrainingSettings s;  // uv_pixels -1: half the batch's head pixels
  s.batch = 2, s.width = 64, s.height = 32;
  s.resolve();
  EXPECT_EQ(s.uv_pixels, 2 * 16 * 32 / 2);
}

// Step k's batch depends on (seed, k) only: fresh sessions on the same model give the same loss at the
// same step and another at another step (the weights being the same, only the batch differs).
TEST(DetectorTraining, StepDataDependsOnTheStepOnly) {
  test::TwoObjects fx({{test::sphere(40.f, 3), 1, "sphere", 80}, {test::ellipsoid(55, 30, 25), 2, "ellipsoid", 110}},
                      64, 48);
  fx.model.network.metadata["training"]["batch"] = 2;
  fx.model.network.metadata["training"]["distance"] = {250, 400};
  auto loss_at = [&](int64_t step) {
    DetectorTraining t(device(), fx.renderer, fx.model, fx.cms, false);
    EXPECT_EQ(t.settings().uv_pixels, 2 * 24 * 32 / 2);  // resolved
    return t.run_step(step).loss.total;
  };
  const float a5 = loss_at(5), b5 = loss_at(5), c6 = loss_at(6);
  EXPECT_EQ(a5, b5);
  EXPECT_NE(a5, c6);
  DetectorTraining a(device(), fx.renderer, fx.model, fx.cms, false);
  a.run_step(0);
  const DetectorModel snap = a.snapshot(6, false);
  EXPECT_EQ(snap.network.metadata["training"]["step"], 6);
  EXPECT_EQ(snap.objects.size(), 2u);
}

}  // namespace
}  // namespace dpod::render
