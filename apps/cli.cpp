// The command registry and the argument parser behind apps/cli.h. allow_only() parses with CLI11 (Debian's
// libcli11-dev), which knows from the command's declaration which options are flags, so that a flag
// followed by a positional argument ("dpod import-onnx --bgr MODEL.onnx") no longer takes it as its value.
#include "cli.h"

#include <CLI/CLI.hpp>
#include <algorithm>
#include <set>

namespace dpod::cli {

std::map<std::string, Command>& registry() {
  static std::map<std::string, Command> commands;
  return commands;
}

// Before allow_only() the options are read as "--key value" whenever a value follows; allow_only() then
// parses again knowing the flags.
Args::Args(std::vector<std::string> argv) : raw_(std::move(argv)) {
  for (size_t i = 0; i < raw_.size(); ++i) {
    const std::string& a = raw_[i];
    if (a.rfind("--", 0) == 0 && a.size() > 2) {
      auto eq = a.find('=');
      if (eq != std::string::npos) {
        options_[a.substr(2, eq - 2)] = a.substr(eq + 1);
      } else if (i + 1 < raw_.size() && (raw_[i + 1].rfind("--", 0) != 0 || raw_[i + 1].size() == 2)) {
        options_[a.substr(2)] = raw_[++i];
      } else {
        options_[a.substr(2)] = "";
      }
    } else {
      positional_.push_back(a);
    }
  }
}

bool Args::has(const std::string& key) const { return options_.count(key) > 0; }

std::string Args::str(const std::string& key, const std::string& fallback) const {
  auto it = options_.find(key);
  return it == options_.end() ? fallback : it->second;
}

std::string Args::required(const std::string& key) const {
  auto it = options_.find(key);
  if (it == options_.end() || it->second.empty()) throw UsageError("missing required option --" + key);
  return it->second;
}

long Args::integer(const std::string& key, long fallback) const {
  auto it = options_.find(key);
  if (it == options_.end()) return fallback;
  try {
    size_t used = 0;
    long v = std::stol(it->second, &used);
    if (used != it->second.size()) throw std::invalid_argument("trailing");
    return v;
  } catch (const std::exception&) {
    throw UsageError("--" + key + " expects an integer, got '" + it->second + "'");
  }
}

double Args::number(const std::string& key, double fallback) const {
  auto it = options_.find(key);
  if (it == options_.end()) return fallback;
  try {
    size_t used = 0;
    double v = std::stod(it->second, &used);
    if (used != it->second.size()) throw std::invalid_argument("trailing");
    return v;
  } catch (const std::exception&) {
    throw UsageError("--" + key + " expects a number, got '" + it->second + "'");
  }
}

void Args::allow_only(const std::vector<std::string>& known, const std::vector<std::string>& flags,
                      const std::vector<std::string>& optional_value) const {
  CLI::App app;
  app.set_help_flag();  // main handles --help
  app.allow_extras(true);  // unknown options are reported below, in dpod's words
  const std::set<std::string> flag_set(flags.begin(), flags.end());
  std::map<std::string, std::string> values;
  std::map<std::string, CLI::Option*> given;
  const std::set<std::string> optional(optional_value.begin(), optional_value.end());
  for (const auto& k : known)
    if (!flag_set.count(k)) {
      given[k] = app.add_option("--" + k, values[k])->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);
      if (optional.count(k)) given[k]->expected(0, 1);
    }
  for (const auto& f : flags) given[f] = app.add_flag("--" + f);
  std::vector<std::string> positional;
  app.add_option("positional", positional);
  std::vector<std::string> reversed(raw_.rbegin(), raw_.rend());  // CLI11 takes them last first
  try {
    app.parse(reversed);
  } catch (const CLI::ArgumentMismatch& e) {
    // An option without its value (at the end, or before another option).
    for (const auto& [k, o] : given)
      if (!flag_set.count(k) && std::string(e.what()).find("--" + k) != std::string::npos)
        throw UsageError("--" + k + " expects a value");
    throw UsageError(e.what());
  } catch (const CLI::ParseError& e) {
    throw UsageError(e.what());
  }
  for (const auto& extra : app.remaining()) {
    const std::string name = extra.substr(0, extra.find('='));
    if (name.rfind("-", 0) == 0)
      throw UsageError("unknown option " + name);
    throw UsageError("unexpected argument '" + extra + "'");
  }
  options_.clear();
  for (const auto& [k, o] : given)
    if (o->count() > 0) options_[k] = flag_set.count(k) ? "" : values[k];
  positional_ = positional;
}

}  // namespace dpod::cli
