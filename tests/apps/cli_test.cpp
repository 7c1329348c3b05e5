// The command line's argument parser (apps/cli.cpp over CLI11): flags declared as such never take the
// positional argument after them, optional values, negative numbers as values, --key=value, the last of a
// repeated option, and unknown options or missing values as one clear usage error.
#include <gtest/gtest.h>

#include "cli.h"

namespace dpod::cli {
namespace {

std::string usage_error(const Args& a, const std::vector<std::string>& known,
                        const std::vector<std::string>& flags = {}) {
  try {
    a.allow_only(known, flags);
  } catch (const UsageError& e) {
    return e.what();
  }
  return "accepted";
}

TEST(Cli, AFlagDoesNotTakeThePositionalAfterIt) {
  const Args a({"--bgr", "model.onnx", "--out", "net.dpod"});
  a.allow_only({"out", "mean"}, {"bgr"});
  EXPECT_TRUE(a.has("bgr"));
  EXPECT_EQ(a.str("bgr"), "");
  ASSERT_EQ(a.positional().size(), 1u);
  EXPECT_EQ(a.positional()[0], "model.onnx");
  EXPECT_EQ(a.str("out"), "net.dpod");
  EXPECT_FALSE(a.has("mean"));
}

TEST(Cli, ValuesNumbersAndRepeats) {
  const Args a({"--hue", "-0.1", "--size=64x48", "--steps", "3", "--steps", "5", "--resume"});
  a.allow_only({"hue", "size", "steps"}, {"resume"});
  EXPECT_DOUBLE_EQ(a.number("hue", 0), -0.1);
  EXPECT_EQ(a.str("size"), "64x48");
  EXPECT_EQ(a.integer("steps", 0), 5);  // the last one given
  EXPECT_TRUE(a.has("resume"));
  EXPECT_TRUE(a.positional().empty());
  EXPECT_THROW(Args({"--steps", "x"}).integer("steps", 0), UsageError);
}

TEST(Cli, OptionalValue) {
  const Args bare({"--oracle", "--scenes", "3"}), given({"--oracle", "uv"});
  bare.allow_only({"oracle", "scenes"}, {}, {"oracle"});
  given.allow_only({"oracle", "scenes"}, {}, {"oracle"});
  EXPECT_TRUE(bare.has("oracle"));
  EXPECT_EQ(bare.str("oracle"), "");
  EXPECT_EQ(bare.integer("scenes", 0), 3);
  EXPECT_EQ(given.str("oracle"), "uv");
}

TEST(Cli, UnknownOptionsAndMissingValuesAreOneClearLine) {
  EXPECT_EQ(usage_error(Args({"--ransac-iter", "5"}), {"ransac-iters"}), "unknown option --ransac-iter");
  EXPECT_EQ(usage_error(Args({"--bogus=1"}), {"out"}), "unknown option --bogus");
  EXPECT_EQ(usage_error(Args({"--json"}), {"json"}), "--json expects a value");
  EXPECT_EQ(usage_error(Args({"--out", "x", "--json"}), {"json", "out"}), "--json expects a value");
  EXPECT_EQ(usage_error(Args({"--resume", "--out", "x"}), {"out"}, {"resume"}), "accepted");
}

}  // namespace
}  // namespace dpod::cli
