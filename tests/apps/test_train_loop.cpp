// The command-line helpers the trainers and evaluations share (apps/train_loop.h): whether the images a
// model is evaluated on are held out from those it trained on, across BOP splits and image ranges.
#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>
#include <utility>

#include "apps/train_loop.h"

using namespace dpod;
namespace fs = std::filesystem;

namespace {

render::BopTrainingSource trained_on(const std::string& dataset, const std::string& split, int images) {
  render::BopTrainingSource s;
  s.dataset = dataset, s.split = split, s.max_images = images;
  return s;
}

}  // namespace

TEST(TrainLoop, HeldOutNoteKnowsSplitsAndRanges) {
  const fs::path dir = fs::temp_directory_path() / ("dpod_held_out_" + std::to_string(::getpid()));
  fs::create_directories(dir / "lmo" / "test");
  const std::string lmo = (dir / "lmo").string(), other = (dir / "other").string();
  const std::string held = ", held out";
  const auto note = [&](const render::BopTrainingSource& t, const std::string& dataset,
                        const std::string& split, int skip, int max) {
    return train_loop::held_out_note(t, dataset, split, "m", skip, max, held);
  };
  const auto test50 = trained_on(lmo, "test", 50);
  EXPECT_EQ(note(test50, lmo, "test", 50, 0), held);  // the images after the training ones
  EXPECT_NE(note(test50, lmo, "test", 0, 0).find("NOT held out"), std::string::npos);
  EXPECT_NE(note(test50, lmo, "test", 49, 1).find("NOT held out"), std::string::npos);
  EXPECT_EQ(note(test50, other, "test", 0, 0), "");                     // another dataset: nothing to say
  EXPECT_EQ(note(render::BopTrainingSource{}, lmo, "test", 0, 0), "");  // synthetic training
  // Trained on all of train_pbr, evaluated on test: held out, and the note says why.
  const auto pbr = trained_on(lmo, "train_pbr", 0);
  EXPECT_EQ(note(pbr, lmo, "test", 0, 0), held + " (it trained on the train_pbr split)");
  EXPECT_NE(note(pbr, lmo, "train_pbr", 0, 0).find("NOT held out"), std::string::npos);
  // An older model (no split recorded) trained on test/.
  EXPECT_EQ(render::BopTrainingSource::from_json({{"dataset", lmo}}).split, "test");
  EXPECT_EQ(render::BopTrainingSource::from_json(pbr.to_json()).split, "train_pbr");
  // Another split with nothing to say for a held-out set (as eval's own call makes it): nothing.
  EXPECT_EQ(train_loop::held_out_note(pbr, lmo, "test", "m", 0, 0), "");
  fs::remove_all(dir);
}

// What the evaluations choose by default: the images after a model's training ones, on the same split of
// the same dataset only.
TEST(TrainLoop, DefaultHeldOutRangeSkipsOnlyTheTrainingImages) {
  const fs::path dir = fs::temp_directory_path() / ("dpod_held_out_range_" + std::to_string(::getpid()));
  fs::create_directories(dir / "lmo" / "test");
  const std::string lmo = (dir / "lmo").string();
  auto range = [&](const render::BopTrainingSource& t, const std::string& dataset, const std::string& split) {
    int skip = -1, max = -1;
    train_loop::default_held_out_range(t, dataset, split, skip, max);
    return std::make_pair(skip, max);
  };
  auto t = trained_on(lmo, "test", 50);
  EXPECT_EQ(range(t, lmo, "test"), std::make_pair(50, 0));
  t.skip_images = 10;  // trained on [10, 60)
  EXPECT_EQ(range(t, lmo, "test"), std::make_pair(60, 0));
  EXPECT_EQ(range(trained_on(lmo, "train_pbr", 50), lmo, "test"), std::make_pair(0, 0));  // another split
  EXPECT_EQ(range(trained_on(lmo, "test", 0), lmo, "test"), std::make_pair(0, 0));  // trained on all: no rest
  EXPECT_EQ(range(t, (dir / "other").string(), "test"), std::make_pair(0, 0));      // another dataset
  EXPECT_EQ(range(render::BopTrainingSource{}, lmo, "test"), std::make_pair(0, 0));  // synthetic
  fs::remove_all(dir);
}
