// The dpod command line: a registry of subcommands and a small argument parser.
// Each subcommand lives in its own apps/cmd_*.cpp and registers itself with DPOD_COMMAND, so adding a
// command never touches main. Commands with a space in their name ("bench ops") are sub-subcommands.
#pragma once
#include <cstdio>
#include <functional>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace dpod::cli {

// Parsed arguments: "--key value", "--key=value", "--flag" (no value) and positionals.
class Args {
 public:
  Args(std::vector<std::string> argv);
  bool has(const std::string& key) const;
  std::string str(const std::string& key, const std::string& fallback = "") const;
  std::string required(const std::string& key) const;  // throws UsageError when absent
  long integer(const std::string& key, long fallback) const;
  double number(const std::string& key, double fallback) const;
  const std::vector<std::string>& positional() const { return positional_; }
  // The command's options: `known` take a value, `flags` take none, those of `known` also in
  // `optional_value` may go without one ("--oracle" or "--oracle uv"). Parses the arguments again with CLI11
  // knowing which is which (so a flag never takes the positional argument after it as its value) and
  // throws UsageError naming any --key that is not declared (catches typos such as --ransac-iter).
  void allow_only(const std::vector<std::string>& known, const std::vector<std::string>& flags = {},
                  const std::vector<std::string>& optional_value = {}) const;

 private:
  std::vector<std::string> raw_;
  // Filled by the constructor's first reading, replaced by allow_only()'s (a const call: every command
  // takes its Args by const reference and declares its options first).
  mutable std::map<std::string, std::string> options_;
  mutable std::vector<std::string> positional_;
};

struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// --distance "MIN:MAX" in mm, 0 < MIN < MAX (the synthetic generator's camera-to-object range).
inline std::pair<double, double> parse_distance_range(const std::string& s) {
  double lo = 0, hi = 0;
  if (std::sscanf(s.c_str(), "%lf:%lf", &lo, &hi) != 2 || !(lo > 0) || !(hi > lo))
    throw UsageError("--distance expects MIN:MAX in mm with 0 < MIN < MAX (e.g. 450:1100), got '" + s + "'");
  return {lo, hi};
}

// --NAME on|off, on by default.
inline bool on_off(const Args& a, const std::string& name) {
  const std::string v = a.str(name, "on");
  if (v != "on" && v != "off") throw UsageError("--" + name + " expects on or off, got '" + v + "'");
  return v == "on";
}
// --probe on|off: the refiner's bias probe (pipeline/bias_probe.h).
inline bool refiner_probe(const Args& a) {
  return on_off(a, "probe");
}
// --rot-refit on|off: the rotation re-fit to the detector's correspondences after each refiner iteration
// (pose/rotation_refit.h).
inline bool rotation_refit(const Args& a) {
  return on_off(a, "rot-refit");
}

using CommandFn = std::function<int(const Args&)>;
struct Command {
  std::string name;     // "demo", "bench ops"
  std::string usage;    // one line of options
  std::string summary;  // one sentence
  CommandFn fn;
};

std::map<std::string, Command>& registry();
struct Registrar {
  Registrar(Command c) { registry()[c.name] = std::move(c); }
};

}  // namespace dpod::cli

#define DPOD_CONCAT2(a, b) a##b
#define DPOD_CONCAT(a, b) DPOD_CONCAT2(a, b)
// DPOD_COMMAND("bench ops", "--device D", "Benchmarks the layers", [](const dpod::cli::Args& a) { ...; return 0; });
// Variadic so that a lambda body with commas needs no extra parentheses.
#define DPOD_COMMAND(name, usage, summary, ...)                     \
  static ::dpod::cli::Registrar DPOD_CONCAT(dpod_cmd_, __LINE__)( \
      ::dpod::cli::Command{name, usage, summary, __VA_ARGS__})
