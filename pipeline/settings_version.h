// The schema version of the training settings a model file records (metadata "training"). A reader accepts
// every version up to its own (keys it does not know are kept and written back), and refuses a newer one
// with one line, rather than training on with settings it would misread. Files from before versioning have
// no "settings_version" and read as version 0.
#pragma once
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

namespace dpod::render {

constexpr int kSettingsVersion = 1;

// Throws std::runtime_error naming `what` when `settings` were written by a newer schema.
inline void check_settings_version(const nlohmann::json& settings, const std::string& what) {
  const auto it = settings.find("settings_version");
  if (it == settings.end()) return;
  if (!it->is_number_integer() || it->get<int>() < 0)
    throw std::runtime_error(what + ": settings_version is not a whole number >= 0");
  if (it->get<int>() > kSettingsVersion)
    throw std::runtime_error(what + ": settings_version " + std::to_string(it->get<int>()) +
                             " is newer than this dpod's (" + std::to_string(kSettingsVersion) +
                             "): a newer dpod wrote this model");
}

inline void write_settings_version(nlohmann::json& settings) { settings["settings_version"] = kSettingsVersion; }

}  // namespace dpod::render
